"""Fault detection, isolation and hardware/software identification (SPEC §7 steps 1–4).

This module owns the FDI state machine of thesis §6.5 / Algorithm 1 and the fault events it
emits (:class:`~companion.events.Event` s, the ``events`` entries of ``summary.json``):

1. detection: ``s12 = 0`` on a voted quantity → ``detected``;
2. isolation by the DM: ``|s13 − s23| > ε`` → the branch with the smaller agreement with the
   DM is faulty → ``isolated``; otherwise the fault is reported undetermined (in the
   ``detected`` event) and the condition is checked again on later cycles;
3. identification, in the same cycle as the isolation: a residual between the redundant
   sensors of B1 and B2 above its threshold (Table 6.3) → hardware fault on that sensor of
   the faulty branch; none → software fault of the faulty branch's KF → ``identified``;
4. ``s13 = s23 = 0`` while ``s12 = 1`` → the DM is wrong → ``dm_reset`` (reset it to the mean
   of KF1 and KF2; :mod:`.recovery` turns that into an action).

Residual path (beyond the thesis, ``residual_detection`` in the config): a residual between
redundant sensors that stays above its threshold is itself a detection. Which of the two
sensors is faulty is decided against a reference — the sensor farther from it, when it is
farther than the residual's threshold and at least twice as far as its twin (``deviations``,
given by the caller per residual kind and instance: ``gps1``, ``lidar2``, ``accel1``,
``gyro2`` ...). The reference of the GPS positions and the compass headings is the DM's
prediction; that of the lidar heights, the accelerometers and the gyros is a reference held
from the moment the two sensors disagree (:mod:`.held_reference`: the one-step DM sits on the
vote, between two branches that drift apart, and leans toward the one that moves). The events
are the same (``detected``, ``isolated``, ``identified`` hardware) in one cycle, with the
voter's detections of the quantities that sensor explains disarmed for the episode; the path
also settles an episode the voter opened and could not yet isolate, and while a residual that
explains the voter's quantity is confirmed and its reference can still judge (finite
deviations), the DM's |s13 − s23| test waits for it. The same path isolates a KF (software)
fault: when the voter has detected s12 = 0 and the redundant sensors agree, the branch whose
estimate is farther than the threshold from them (and twice as far as the other's,
``deviations`` keyed ``"B1:horizontal"`` ...) is the faulty one, before the DM test.

Stale path (beyond the thesis, ``stale_after_s``): the caller passes, per sensor silent since
its latest sample, for how long its twin has kept reporting meanwhile; beyond its kind's limit
the silent sensor has a hardware fault — ``detected``, ``isolated``, ``identified`` in one
cycle (its branch's KF no longer moves with the vehicle). One episode per sensor until it
reports again; both twins silent is the link's failure, not a sensor's (no twin reports).

Integrity path (beyond the thesis, ``covariance_check``): the caller passes, per branch, why its
KF's covariance is not a valid covariance (or None). A defect that holds ``confirm_cycles`` is a
software fault of that KF — ``detected``, ``isolated``, ``identified`` software in one cycle —
without waiting for the estimate to drift away (a lidar keeps the altitude right under a
corrupted P_zz, so the voter may never see it). One episode per branch until the defect clears.

Frozen path (beyond the thesis, ``frozen_after_s``): the caller passes, per sensor (``lidar1``,
``gyro2``, ``accel1`` ...), how long its readings have stayed on the same code of their wire
encoding, and how much its twin's readings spread meanwhile; beyond the kind's limit the sensor
is stuck, provided that spread is at least ``frozen_twin_span`` (a reading that repeats while
its twin shows only jitter is a quiet vehicle — ArduPilot SITL's IMUs on the ground are
noise-free to the LSB — not a stuck sensor) — ``detected``, ``isolated`` to its branch,
``identified`` hardware (``lidar1``, or ``imu1`` for its gyro/accelerometer) in one cycle. One
episode per sensor until its readings change again. The rule the caller
(:class:`~companion.estimation.perception.Perception`) applies, so that quantisation is
evidence neither way:

* a streak is counted only while the detector runs (a gyro on the ground repeats 0 for as long
  as the vehicle sits there; the streak starts again when the detector is armed);
* readings are compared as codes (reading / LSB, rounded; ``frozen_lsb``: cm, mrad/s, mG):
  on the wire two readings differ by 0 or by whole LSBs, and a sub-LSB wobble of a value that
  did not come through the wire does not end a streak;
* the twin's spread is taken per axis less one LSB (a true signal that moves by s makes a
  quantised reading span at most s + 1 LSB, so a twin flickering between two adjacent codes
  has shown no motion a healthy sensor must have seen; one that spans k ≥ 2 LSB has moved by
  at least k − 1 LSB, which a healthy sensor on the same airframe cannot miss);
* a twin reading counts only once the sensor has repeated itself after it (a twin that moves
  just before the sensor's next sample — both gyros at take-off — is not a frozen sensor).

Where Algorithm 1's nesting disagrees with the §6.5 text (it tests the residuals before the
branch, repeats the ε test, and its final ``else`` is attached to the residual tests), the
text's order is followed: detect, then isolate, then diagnose.

Robustness additions (not in the thesis): every condition — s12 = 0, the isolation verdict,
a residual above threshold, the DM mismatch — must hold ``confirm_cycles`` consecutive
cycles before it counts, so a single noisy cycle raises nothing; the conditions are tracked
on every cycle, so a condition that was already established when s12 reaches 0 (a GPS
residual, typically) lets detection, isolation and identification happen in the same cycle,
as in the thesis (GPS1 detected and identified at 7.5 s). Each residual can be low-pass
filtered first (Table 6.3's IMU thresholds are below MEMS noise). After an episode, a
quantity whose s12 is still 0 is not detected again until s12 has been > 0 for
``confirm_cycles`` (recovery takes effect on later cycles); likewise for the DM mismatch.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from enum import Enum

import numpy as np

from companion.estimation.branches import BRANCHES, filter_of
from companion.estimation.perception_config import QUANTITIES, RESIDUAL_UNITS, DetectorConfig
from companion.estimation.voter import Agreement
from companion.events import Event
from companion.model.filters import LowPass

#: Residual kinds whose sensors can explain a fault seen on each quantity (thesis §6.7:
#: position faults are checked on GPS and accelerometers, "since they are also used to predict
#: the positions estimates in the Kalman filter", altitude on the lidar only; the same reason
#: puts the accelerometers beside the gyros for roll and pitch).
QUANTITY_SENSORS: Mapping[str, tuple[str, ...]] = {
    "horizontal": ("gps", "accel"),
    "x": ("gps", "accel"),
    "y": ("gps", "accel"),
    "z": ("lidar",),
    # the attitude: the gyros integrate it, the accelerometers level it (BranchFilter's
    # accelerometer tilt), so an accelerometer bias tilts its branch — issue 13 item 4
    "roll": ("gyro", "accel"),
    "pitch": ("gyro", "accel"),
    "yaw": ("mag",),
}
#: Sensor name of each residual kind in B1 and B2 (the vocabulary of companion.faults).
SENSOR_NAMES: Mapping[str, tuple[str, str]] = {
    "gps": ("gps1", "gps2"),
    "mag": ("mag1", "mag2"),
    "lidar": ("lidar1", "lidar2"),
    "accel": ("imu1", "imu2"),
    "gyro": ("imu1", "imu2"),
}
#: Quantities each residual kind explains, and the residual kinds the residual path may use.
_EXPLAINS: Mapping[str, tuple[str, ...]] = {
    kind: tuple(q for q, kinds in QUANTITY_SENSORS.items() if kind in kinds)
    for kind in ("gps", "lidar", "mag", "accel", "gyro")}
#: residual kinds of each sensor kind of the stale path (an IMU carries accelerometer and gyro)
_STALE_EXPLAINS: Mapping[str, tuple[str, ...]] = {
    "imu": ("accel", "gyro"), "gps": ("gps",), "lidar": ("lidar",), "mag": ("mag",)}
_DEVIATION_RATIO = 2.0   # the faulty sensor is at least this many times farther from the DM
#: Order in which quantities are examined when several reach s12 = 0 in the same cycle:
#: the horizontal distance first (it is the one horizontal faults are judged on, Fig 6.13).
_PRIORITY = ("horizontal",) + tuple(q for q in QUANTITIES if q != "horizontal")
_SI_UNITS = {"gps": "m", "mag": "rad", "lidar": "m", "accel": "m/s²", "gyro": "rad/s"}


class DetectionPhase(Enum):
    """Where the detector is in a fault episode (SPEC §7) — not the flight's phase, which is
    :class:`companion.app.core.Phase`."""

    MONITORING = "monitoring"
    UNDETERMINED = "undetermined"  # detected, faulty branch not yet isolated


class _Streak:
    """How many consecutive cycles the same verdict has been given."""

    def __init__(self) -> None:
        self.verdict: Hashable = None
        self.count = 0

    def update(self, verdict: Hashable) -> None:
        self.count = self.count + 1 if verdict == self.verdict else 1
        self.verdict = verdict

    def holds(self, verdict: Hashable, cycles: int) -> bool:
        return self.verdict == verdict and self.count >= cycles


class ResidualFilter:
    """The statistic a residual's threshold is tested on (Table 6.3 with ``residual_tau_s``):
    the norm of the low-passed signed residual, or with ``rms`` the root of the low-passed
    squared norm — which a zero-mean noise fault raises as an offset does, where the mean
    averages it away; both are |r| for τ = 0 (SI, the residual's unit)."""

    def __init__(self, tau_s: float, rms: bool) -> None:
        self._filter = LowPass(tau_s)
        self._rms = rms

    @property
    def value(self) -> float:
        """The latest statistic; NaN before the first sample."""
        v = self._filter.value
        if v is None:
            return math.nan
        return math.sqrt(float(v[0])) if self._rms else float(np.linalg.norm(v))

    def update(self, t: float, residual: float | Sequence[float] | np.ndarray) -> float:
        """Take the residual (scalar or vector, SI) at ``t`` (s); return the statistic."""
        r = np.atleast_1d(np.asarray(residual, dtype=float))
        self._filter.update(t, np.array([float(r @ r)]) if self._rms else r)
        return self.value


class FaultDetector:
    """The FDI state machine; one :meth:`step` per perception cycle."""

    def __init__(self, config: DetectorConfig) -> None:
        self._config = config
        self._n = config.confirm_cycles
        self._filters = {kind: ResidualFilter(config.residual_tau_s[kind], config.residual_rms)
                         for kind in RESIDUAL_UNITS}
        self._residual = {kind: _Streak() for kind in RESIDUAL_UNITS}
        self._disagree = {q: _Streak() for q in QUANTITIES}  # verdict: s12 == 0
        self._isolate = {q: _Streak() for q in QUANTITIES}   # verdict: "B1", "B2" or None
        self._dm_wrong = {q: _Streak() for q in QUANTITIES}  # verdict: s13 = s23 = 0, s12 = 1
        self._armed = {q: True for q in QUANTITIES}
        self._dm_armed = {q: True for q in QUANTITIES}
        self._residual_armed = {kind: True for kind in _EXPLAINS}
        self._innovation = {q: _Streak() for q in QUANTITIES}   # verdict: "B1", "B2" or None
        self._defect = {b: _Streak() for b in BRANCHES}          # verdict: P has a defect
        self._defect_armed = {b: True for b in BRANCHES}
        self._frozen_armed: dict[str, bool] = {}
        self._stale_armed: dict[str, bool] = {}
        #: sensors already identified as faulty by the residual or frozen path: a known fault
        #: is not reported again (its branch has been recovered)
        self.condemned: set[str] = set()
        self.phase = DetectionPhase.MONITORING
        self._episode: str | None = None  # quantity of the undetermined detection
        self._latest_deviations: Mapping[str, float] = {}   # this cycle's, for _pending

    @property
    def config(self) -> DetectorConfig:
        return self._config

    @property
    def filtered_residuals(self) -> dict[str, float]:
        """Magnitude of each (filtered) residual, SI; NaN before its first sample."""
        return {kind: f.value for kind, f in self._filters.items()}

    def step(
        self,
        t: float,
        agreements: Mapping[str, Agreement],
        residuals: Mapping[str, float | Sequence[float]],
        deviations: Mapping[str, float] | None = None,
        defects: Mapping[str, str | None] | None = None,
        frozen_s: Mapping[str, tuple[float, float]] | None = None,
        silence: Mapping[str, float] | None = None,
    ) -> list[Event]:
        """Advance one cycle at time ``t`` (s) and return the events of this cycle.

        ``agreements``: the voter's indicators per quantity (``VoterOutput.agreements``).
        ``residuals``: per kind of :data:`RESIDUAL_UNITS`, the *signed* difference
        sensor1 − sensor2 (scalar or vector, SI; angles wrapped by the caller), so that the
        low-pass averages noise out; its norm is compared with the threshold. A kind absent
        this cycle keeps its previous value and verdict. ``deviations``: per sensor name
        (gps1, lidar2, mag1, ...), its distance to the DM's prediction (m, or rad for the
        compass), for the residual path. ``defects``: per branch, the KF covariance's defect or
        None, for the integrity path. ``frozen_s``: per sensor (kind + instance number, e.g.
        ``lidar1``, ``gyro2``), seconds its readings have stayed on one code and the spread of its
        twin's readings meanwhile, net of one LSB per axis (SI), for the frozen path.
        ``silence``: per sensor of the fault vocabulary (``imu1``, ``gps2``, ``lidar1``,
        ``mag2``) silent since its latest sample, for how long (s) its twin has kept reporting
        meanwhile (first to latest of the twin's arrivals), for the stale path.
        """
        self._update_conditions(t, agreements, residuals, deviations or {})
        events = (self._integrity_path(t, defects)
                  if self._config.covariance_check and defects else [])
        if self._config.frozen_after_s and frozen_s:
            events = events or self._frozen_path(t, frozen_s)
        if self._config.stale_after_s and silence:
            events = events or self._stale_path(t, silence)
        self._latest_deviations = deviations or {}
        if events:
            pass   # a KF reported its own defect: that is this cycle's episode
        elif self._config.residual_detection and deviations and (
                events := self._residual_path(t, deviations)):
            # it settles an undetermined episode of the voter's too
            self.phase, self._episode = DetectionPhase.MONITORING, None
        elif self.phase is DetectionPhase.MONITORING:
            events = self._monitor(t, agreements)
        else:
            assert self._episode is not None
            if self._disagree[self._episode].holds(False, self._n):
                # s12 came back before the branch could be isolated: nothing to recover.
                self.phase, self._episode = DetectionPhase.MONITORING, None
            else:
                events += self._isolate_and_identify(t, self._episode, agreements[self._episode])
        for q in QUANTITIES:
            self._armed[q] = self._armed[q] or self._disagree[q].holds(False, self._n)
            self._dm_armed[q] = self._dm_armed[q] or self._dm_wrong[q].holds(False, self._n)
        for kind in _EXPLAINS:
            self._residual_armed[kind] = (self._residual_armed[kind]
                                          or self._residual[kind].holds(False, self._n))
        return events

    def _monitor(self, t: float, agreements: Mapping[str, Agreement]) -> list[Event]:
        """SPEC §7 steps 1 and 4 while no episode is open."""
        quantity = next((q for q in _PRIORITY if self._armed[q]
                         and self._disagree[q].holds(True, self._n)), None)
        if quantity is not None:
            return self._detect(t, quantity, agreements[quantity])
        return self._check_dm(t)

    def _residual_path(self, t: float, deviations: Mapping[str, float]) -> list[Event]:
        """A confirmed residual, the faulty sensor chosen by its distance to the DM."""
        for kind, quantities in _EXPLAINS.items():
            if not (self._residual_armed[kind] and self._residual[kind].holds(True, self._n)):
                continue
            names = SENSOR_NAMES[kind]
            d = [deviations.get(f"{kind}{i}", math.nan) for i in (1, 2)]
            if not all(math.isfinite(x) for x in d):
                continue
            far = 0 if d[0] > d[1] else 1
            threshold = self._config.residual_thresholds[kind]
            if d[far] <= threshold or d[far] < _DEVIATION_RATIO * d[1 - far]:
                continue   # the DM cannot tell them apart (yet), or both are near it
            self._residual_armed[kind] = False
            if names[far] in self.condemned:
                continue   # already identified and recovered
            if names[1 - far] in self.condemned:
                continue   # the pair's disagreement is its identified twin's fault, not evidence
            self.condemned.add(names[far])
            for q in quantities:
                self._armed[q] = False   # the voter's view of the same fault: one episode
            residual = self.filtered_residuals[kind]
            unit = _SI_UNITS[kind]
            branch = BRANCHES[far]
            return [
                Event(t, "detected", detail=f"residual {kind} {residual:.3g} > "
                           f"{self._config.residual_thresholds[kind]:.3g} {unit} for {self._n} cycles"),
                Event(t, "isolated", branch=branch,
                           detail=f"{kind}{far + 1} {d[far]:.3g} {unit} from the "
                                  f"{'DM' if kind in ('gps', 'mag') else 'held reference'}, "
                                  f"{kind}{2 - far} {d[1 - far]:.3g} {unit}"),
                Event(t, "identified", branch=branch, fault="hardware", sensor=names[far],
                           detail=f"residual {kind} {residual:.3g} {unit}"),
            ]
        return []

    def _frozen_path(self, t: float,
                     frozen_s: Mapping[str, tuple[float, float]]) -> list[Event]:
        """A sensor whose readings have not changed for longer than its kind's limit while
        its twin's spread by at least the kind's ``frozen_twin_span``."""
        limits = self._config.frozen_after_s
        spans = self._config.frozen_twin_span
        found = []
        for name, (seconds, twin_span) in frozen_s.items():
            kind, index = name[:-1], int(name[-1]) - 1
            limit = limits.get(kind)
            if limit is None or index not in (0, 1):
                continue   # not checked, or not a sensor of B1/B2 (a third IMU)
            if seconds < limit or twin_span < spans.get(kind, math.inf):
                self._frozen_armed[name] = True
            elif self._frozen_armed.get(name, True):
                found.append((seconds / limit, name, kind, index))
        if not found:
            return []
        _, name, kind, index = max(found)
        self._frozen_armed[name] = False
        sensor = SENSOR_NAMES[kind][index]
        if sensor in self.condemned:
            return []
        self.condemned.add(sensor)
        branch = BRANCHES[index]
        seconds, twin_span = frozen_s[name]
        held = (f"{name} reading unchanged for {seconds:.2f} s (limit {limits[kind]:g} s) while "
                f"its twin's spread {twin_span:.3g}")
        return _sensor_fault(t, branch, sensor, held, f"{name} stuck: {held}")

    def _stale_path(self, t: float, silence: Mapping[str, float]) -> list[Event]:
        """A sensor that has sent nothing while its twin kept reporting for longer than its
        kind's limit: its branch votes a pose its own sensor no longer moves."""
        limits = self._config.stale_after_s
        for name, span in silence.items():
            kind, index = name[:-1], int(name[-1]) - 1
            limit = limits.get(kind)
            if limit is None or index not in (0, 1):
                continue
            if span <= limit:
                self._stale_armed[name] = True
                continue
            if not self._stale_armed.get(name, True):
                continue   # this episode is known
            self._stale_armed[name] = False
            if name in self.condemned:
                continue
            self.condemned.add(name)
            for q in {q for k in _STALE_EXPLAINS[kind] for q in _EXPLAINS[k]}:
                self._armed[q] = False   # the voter's view of the same fault: one episode
            branch = BRANCHES[index]
            silent = (f"{name}: no sample while {kind}{2 - index} reported for {span:.2f} s "
                      f"(limit {limit:g} s)")
            return _sensor_fault(t, branch, name, silent, f"{name} silent: {silent}")
        return []

    def _integrity_path(self, t: float, defects: Mapping[str, str | None]) -> list[Event]:
        """A KF whose covariance stays invalid for confirm_cycles: its software fault."""
        for branch in BRANCHES:
            defect = defects.get(branch)
            streak = self._defect[branch]
            streak.update(defect is not None)
            if defect is None:
                self._defect_armed[branch] = self._defect_armed[branch] or streak.count >= self._n
                continue
            if not self._defect_armed[branch] or streak.count < self._n:
                continue
            self._defect_armed[branch] = False
            sensor = filter_of(branch)
            return [Event(t, "detected", detail=f"{sensor}: {defect} for {self._n} cycles"),
                    Event(t, "isolated", branch=branch, detail=f"{sensor}: {defect}"),
                    Event(t, "identified", branch=branch, fault="software", sensor=sensor,
                               detail=f"{sensor} covariance integrity: {defect}")]
        return []

    def _update_conditions(
        self, t: float, agreements: Mapping[str, Agreement],
        residuals: Mapping[str, float | Sequence[float]], deviations: Mapping[str, float],
    ) -> None:
        eps = self._config.isolation_epsilon
        for q in QUANTITIES:
            a = agreements[q]
            self._disagree[q].update(a.s12 == 0.0)
            isolated = None
            if abs(a.s13 - a.s23) > eps:
                isolated = "B1" if a.s13 < a.s23 else "B2"
            self._isolate[q].update(isolated)
            self._dm_wrong[q].update(a.s12 == 1.0 and a.s13 == 0.0 and a.s23 == 0.0)
        for kind, value in residuals.items():
            above = self._filters[kind].update(t, value) > self._config.residual_thresholds[kind]
            self._residual[kind].update(above)
        for q in QUANTITIES:
            self._innovation[q].update(self._innovation_verdict(q, deviations))

    def _innovation_verdict(self, quantity: str, deviations: Mapping[str, float]) -> str | None:
        """The branch whose estimate of ``quantity`` is far from its (agreeing) redundant
        sensors while the other's is not — the residual path's isolation of a KF fault."""
        kind = next((k for k, qs in _EXPLAINS.items() if quantity in qs), None)
        if kind is None or self._residual[kind].verdict is not False:
            return None   # no absolute sensor for it, or the sensors themselves disagree
        d = [deviations.get(f"{b}:{quantity}", math.nan) for b in BRANCHES]
        if not all(math.isfinite(x) for x in d):
            return None
        far = 0 if d[0] > d[1] else 1
        threshold = self._config.residual_thresholds[kind]
        if d[far] <= threshold or d[far] < _DEVIATION_RATIO * d[1 - far]:
            return None
        return BRANCHES[far]

    def _detect(self, t: float, quantity: str, a: Agreement) -> list[Event]:
        """SPEC §7 step 1, then step 2 at once when the isolation is already established."""
        self.phase, self._episode = DetectionPhase.UNDETERMINED, quantity
        detail = f"s12=0 on {quantity} for {self._n} cycles"
        followed = self._isolate_and_identify(t, quantity, a)
        if not followed:
            detail += (f"; faulty branch undetermined (|s13-s23|={abs(a.s13 - a.s23):.3f}, "
                       f"eps={self._config.isolation_epsilon}), checking on later cycles")
        return [Event(t, "detected", detail=detail), *followed]

    def _isolate_and_identify(self, t: float, quantity: str, a: Agreement) -> list[Event]:
        """SPEC §7 steps 2–3; nothing while the isolation is not confirmed. With the residual
        path on, agreeing sensors that one branch has left isolate it first (the DM, which
        follows the vote, can be pulled toward a slowly drifting faulty branch)."""
        innovation = self._innovation[quantity]
        streak = self._isolate[quantity]
        if (self._config.residual_detection and innovation.verdict is not None
                and innovation.count >= self._n):
            branch = str(innovation.verdict)
            detail = f"{quantity}: {branch}'s estimate left its agreeing redundant sensors"
        elif self._pending(quantity):
            return []   # a confirmed residual the residual path is still deciding
        elif streak.verdict is not None and streak.count >= self._n:
            branch = str(streak.verdict)
            detail = (f"{quantity}: s13={a.s13:.3f}, s23={a.s23:.3f}, |s13-s23| > "
                      f"eps={self._config.isolation_epsilon}")
        else:
            return []
        isolated = Event(t, "isolated", branch=branch, detail=detail)
        self.phase, self._episode = DetectionPhase.MONITORING, None
        self._disarm(self._disagree, self._armed)
        return [isolated, self._identify(t, quantity, branch)]

    def _pending(self, quantity: str) -> bool:
        """Whether a residual that explains ``quantity`` is confirmed above its threshold and
        has a reference to be judged against (its two sensors' deviations are finite): its
        residual path, not the DM — which follows the vote toward the branch that moves —
        isolates the faulty sensor (module docstring)."""
        if not self._config.residual_detection:
            return False
        return any(self._residual_armed[kind] and self._residual[kind].holds(True, self._n)
                   and all(math.isfinite(self._latest_deviations.get(f"{kind}{i}", math.nan))
                           for i in (1, 2))
                   for kind in QUANTITY_SENSORS[quantity] if kind in _EXPLAINS)

    def _identify(self, t: float, quantity: str, branch: str) -> Event:
        """SPEC §7 step 3: hardware on the most exceeded sensor, else software of the KF."""
        index = BRANCHES.index(branch)
        thresholds = self._config.residual_thresholds
        residual = self.filtered_residuals
        above = [k for k in QUANTITY_SENSORS[quantity] if self._residual[k].holds(True, self._n)]
        if not above:
            checked = ", ".join(
                f"{k} {residual[k]:.3g} <= {thresholds[k]:.3g} {_SI_UNITS[k]}"
                for k in QUANTITY_SENSORS[quantity]
            )
            return Event(t, "identified", branch=branch, fault="software",
                              sensor=filter_of(branch), detail=f"{quantity}: residuals {checked}")
        kind = max(above, key=lambda k: residual[k] / thresholds[k])
        exceeded = ", ".join(f"{k} {residual[k]:.3g} > {thresholds[k]:.3g} {_SI_UNITS[k]}"
                             for k in above)
        return Event(t, "identified", branch=branch, fault="hardware",
                          sensor=SENSOR_NAMES[kind][index], detail=f"{quantity}: residual {exceeded}")

    def _check_dm(self, t: float) -> list[Event]:
        """SPEC §7 step 4: s13 = s23 = 0 with s12 = 1 → request a DM reset."""
        quantity = next((q for q in _PRIORITY if self._dm_armed[q]
                         and self._dm_wrong[q].holds(True, self._n)), None)
        if quantity is None:
            return []
        self._disarm(self._dm_wrong, self._dm_armed)
        return [Event(t, "dm_reset", branch="DM",
                           detail=f"{quantity}: s13=s23=0 with s12=1 for {self._n} cycles; "
                                  "reset DM to mean(KF1, KF2)")]

    def _disarm(self, streaks: Mapping[str, _Streak], armed: dict[str, bool]) -> None:
        """Ignore, until they clear, the conditions that currently hold (one episode each)."""
        for q, streak in streaks.items():
            if streak.verdict is True:
                armed[q] = False


def _sensor_fault(t: float, branch: str, sensor: str, why: str, identified: str) -> list[Event]:
    """A sensor's hardware fault found by one path at once: detected and isolated to
    ``branch`` for ``why``, identified on ``sensor`` with the detail ``identified``."""
    return [Event(t, "detected", detail=why),
            Event(t, "isolated", branch=branch, detail=why),
            Event(t, "identified", branch=branch, fault="hardware", sensor=sensor,
                  detail=identified)]
