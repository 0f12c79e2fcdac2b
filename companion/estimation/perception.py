"""The fault-tolerant perception pipeline (SPEC §7): two Kalman branches, the dynamic model, the
weighted-average voter, fault detection/isolation/identification and recovery, wired.

Data flow per call of :meth:`Perception.step` (samples from the link, SI, NED/FRD):

* each sensor sample goes to the branch that uses it: IMU1, GPS1, MAG1, LIDAR1 → B1 = KF1;
  IMU2, GPS2, MAG2, LIDAR2 → B2 = KF2 (a hardware recovery Sol1 re-routes one sensor kind
  of the faulty branch to its twin); motor PWM goes to the dynamic model (B3 = DM), whose
  motors are weighted by the motor FDI's effectiveness estimates
  (:meth:`Perception.set_motor_effectiveness`, given by the caller that owns the FDI);
* at ``cycle_hz`` (default 50 Hz) a perception cycle runs: the DM predicts one step from the
  *previous voted* pose (which is why a fault pulls the DM along until it is detected), the
  voter votes B1, B2, DM, the detector gets the agreements and the redundant-sensor residuals
  of Table 6.3 (sensor1 − sensor2: GPS horizontal NED position d, magnetometer heading ψ, lidar
  height z, accelerometer ẍ, ÿ and gyro φ̇, θ̇ — see :meth:`Perception._residuals`), and each
  ``identified`` / ``dm_reset`` event is answered by the configured recovery, executed here;
  the detector's residual path also gets each sensor's deviation from its reference (GPS
  and compass: the DM's pose; lidar, accelerometer, gyro: a :class:`HeldReference` per kind,
  propagated by the GNSS climb rate (0 over MAVLink), the DM's specific force and its angular
  acceleration —
  :meth:`Perception._held_deviations`) and its stale path, per silent sensor, how long its
  twin has reported meanwhile (:meth:`Perception._track_silence`);
* a hardware recovery of a sensor with an absolute reference (GPS, lidar, compass) is taken
  back (``restored``, not in the thesis: ``recovery.restore_after_s`` > 0) once the sensor
  agrees with its twin *and* with the DM's prediction within half its Table 6.3 threshold for
  ``restore_after_s`` without a break: its branch votes its own KF on its own sensors again
  (a KF that fused the faulty sensor meanwhile restarts from the other branch's navigation
  state, its own IMU's gyro bias kept: a 5 m jump takes it ~10 s to unlearn by itself),
  and the detector may identify the sensor again. IMU faults are never taken back in flight
  (a frozen gyro agrees with its twin in a quiet hover).

The software faults of the thesis (forcing a covariance term, SPEC §7) are applied with
:meth:`Perception.force_covariance`. Nothing here reads the clock: times are the samples'.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from companion.estimation.branch_filter import BranchFilter, BranchState
from companion.estimation.branches import BRANCHES, branch_of, filter_of
from companion.estimation.detector import FaultDetector
from companion.estimation.dynamic_model import DynamicModel
from companion.estimation.filter_config import FilterConfig
from companion.estimation.held_reference import HeldReference
from companion.estimation.perception_config import PerceptionConfig
from companion.estimation.recovery import (DropBranch, Recovery, RecoveryAction, ReinitialiseFilter,
                                           ReplaceSensor, ResetDynamicModel, SwapBackupCore,
                                           VirtualBranch)
from companion.estimation.voter import Agreement, Voter, VoterInputs, mean_pose
from companion.events import Event
from companion.model.frames import quat_from_euler, rotate_body_to_ned, wrap_pi
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import VehicleParams
from companion.samples import (GpsSample, ImuSample, MagSample, MotorPwmSample, RangeSample,
                               Sample, finite)

#: sensor kinds a branch is fed, with the sample type of each
_KINDS: Mapping[type, str] = {ImuSample: "imu", GpsSample: "gps", MagSample: "mag",
                              RangeSample: "lidar"}
RESIDUAL_FRESH_S = 0.5   # a residual is formed only from samples at most this old
#: sensor kinds whose hardware recovery is taken back once healthy (an absolute reference the
#: DM can check), with the unit of their residual
_RESTORABLE = ("gps", "lidar", "mag")
_UNIT = {"gps": "m", "lidar": "m", "mag": "rad"}


def _twin_branch(branch: str) -> str:
    return BRANCHES[1 - BRANCHES.index(branch)]


@dataclass
class PerceptionOutput:
    """One perception cycle: the voted pose and everything that led to it (SI, rad)."""

    t: float
    pose: np.ndarray                          # voted [x, y, z, φ, θ, ψ]
    branch_poses: dict[str, np.ndarray]       # "B1", "B2", "DM" as fed to the voter
    agreements: Mapping[str, Agreement]
    residuals: dict[str, float]               # magnitude of each residual this cycle
    alarm: bool                               # Σw = 0 on some quantity: last trusted value kept
    events: list[Event] = field(default_factory=list)


class Perception:
    """SPEC §7's perception for one vehicle (see the module docstring)."""

    def __init__(self, vehicle: VehicleParams, config: PerceptionConfig, filters: FilterConfig,
                 origin: GeodeticOrigin, declination_rad: float, *,
                 pose: Sequence[float] = (0.0,) * 6,
                 pwm_us: Sequence[float] | None = None, cycle_hz: float = 50.0,
                 settle_s: float = 5.0) -> None:
        """``origin``: home, the NED origin; ``declination_rad``: the magnetic declination
        there (rad, positive east of true north); ``settle_s``: seconds after the first cycle
        during which the branches converge from their initial state and the detector is not run
        (the vote is)."""
        if not cycle_hz > 0 or not settle_s >= 0:
            raise ValueError(f"cycle_hz {cycle_hz} must be > 0 and settle_s {settle_s} ≥ 0")
        self.settle_s = settle_s
        #: whether the detector runs (after ``settle_s``); the flight loop keeps it off on the
        #: ground, where the rangefinders are below their minimum range
        self.monitoring = True
        self._started: float | None = None
        self.origin = origin
        self.declination_rad = declination_rad
        self._filter_config = filters
        self._pose0 = np.asarray(pose, dtype=float)
        self.filters = {b: self._new_filter() for b in BRANCHES}
        self._backups = ({b: self._new_filter() for b in BRANCHES}
                         if config.recovery.software == "sol3" else {})
        self.dm = DynamicModel(vehicle, filters.dynamic_model, pose, pwm_us)
        self.voter = Voter(config.voter)
        self.detector = FaultDetector(config.detector)
        self.recovery = Recovery(config.recovery)
        self.period_s = 1.0 / cycle_hz
        self.events: list[Event] = []
        self.rejected = 0                             # samples with non-finite fields, dropped
        self._route = {(b, kind): i for i, b in enumerate(BRANCHES) for kind in _KINDS.values()}
        self._virtual: dict[str, str] = {}          # faulty branch → healthy branch (Sol3)
        #: sensor recovered from (hardware) → (the action, since when it looks healthy)
        self._restorable: dict[str, tuple[RecoveryAction, float | None]] = {}
        self._restore_after_s = config.recovery.restore_after_s
        self._active = {"B1": True, "B2": True, "DM": True}
        self._latest: dict[tuple[str, int], Sample] = {}
        self._previous: dict[tuple[str, int], Sample] = {}   # the sample before the latest
        #: per sensor of B1/B2, the first and latest arrival (s, the caller's clock) of its
        #: twin's samples since its own latest sample (the stale path; see _track_silence)
        self._twin_since: dict[tuple[str, int], tuple[float, float]] = {}
        self._stale_after_s = config.detector.stale_after_s
        self._ned_of: dict[int, tuple[GpsSample, np.ndarray]] = {}   # see _ned
        self._readings: dict[str, _Frozen] = {}
        self._frozen_lsb = config.detector.frozen_lsb
        detector = config.detector
        self._held = {kind: HeldReference(detector.residual_thresholds[kind],
                                          detector.residual_tau_s[kind], detector.hold_fraction,
                                          limit, detector.residual_rms)
                      for kind, limit in detector.max_hold_s.items()}
        self._dm_force_xy: np.ndarray | None = None   # the DM's previous body x-y specific force
        self._pwm = None if pwm_us is None else tuple(pwm_us)
        self._voted = self._pose0.copy()
        self._next_cycle: float | None = None

    def _new_filter(self, start: BranchState | None = None) -> BranchFilter:
        """A new instance of the branch filter: at the initial pose, or re-initialised from the
        snapshot ``start`` (:meth:`BranchFilter.reset_from`: navigation state, its covariance
        and clock from ``start``; gyro bias zero with the configured initial variance). A new
        instance carries no other instance's defect (:meth:`force_covariance`)."""
        p = self._pose0
        new = BranchFilter(self._filter_config, self.origin, self.declination_rad,
                           position_ned=p[:3], euler=p[3:])
        if start is not None:
            new.reset_from(start)
        return new

    # --- inputs -----------------------------------------------------------------------------
    def force_covariance(self, kf: str, term: str, value: float) -> BranchFilter:
        """Software fault (SPEC §7, thesis §6.7.4–5): a defect in the filter instance now
        running ``kf`` ("kf1"/"kf2"), which forces covariance ``term`` to ``value`` after each
        of its predicts and updates. Returns that instance: the defect is its own, as a bug in
        its code would be, so a software recovery that replaces it (Sol1's new filter, Sol3's
        backup) leaves the defect behind with it."""
        instance = self.filters[branch_of(kf)]
        instance.force_covariance(term, value)
        return instance

    def set_motor_effectiveness(self, effectiveness: Sequence[float]) -> None:
        """The motor FDI's per-motor effectiveness l_i ∈ [0, 1] (1 healthy, 0 failed; the
        vehicle's motor order, :attr:`MotorFdi.effectiveness`): the DM's motors produce
        ``l_i`` of their thrust and torque from the next cycle on (eq 1.1). ValueError for a
        wrong count or a value outside [0, 1]."""
        self.dm.set_effectiveness(effectiveness)

    def step(self, samples: Sequence[Sample], t: float) -> list[PerceptionOutput]:
        """Take ``samples`` (in arrival order) and run the cycles due up to ``t`` (s)."""
        for sample in samples:
            self._take(sample, t)
        outputs = []
        if self._next_cycle is None:
            self._next_cycle = self._started = t
        while t + 1e-9 >= self._next_cycle:
            outputs.append(self._cycle(self._next_cycle))
            self._next_cycle += self.period_s
        return outputs

    def _take(self, sample: Sample, t: float) -> None:
        """Route one sample (arrived by ``t``, s)."""
        if not finite(sample):
            self.rejected += 1   # the link rejects these; a pipeline fed otherwise is guarded too
            return
        kind = _KINDS.get(type(sample))
        if kind is None:
            if isinstance(sample, MotorPwmSample):
                self._pwm = sample.pwm_us
            return
        instance = sample.instance
        key = (kind, instance)
        previous = self._latest.get(key)
        if previous is not None:
            self._previous[key] = previous
        self._latest[key] = sample
        self._track_silence(kind, instance, t)
        self._track_frozen(sample)
        route = self._route
        for branch in BRANCHES:
            if route[(branch, kind)] == instance:
                self._feed(self.filters[branch], kind, sample)
                if branch in self._backups:
                    self._feed(self._backups[branch], kind, sample)

    @staticmethod
    def _feed(branch: BranchFilter, kind: str, sample: Sample) -> None:
        if kind == "imu":
            branch.predict_imu(sample)
        elif kind == "gps":
            branch.update_gps(sample)
        elif kind == "mag":
            branch.update_mag(sample)
        else:
            branch.update_lidar(sample)

    # --- one cycle --------------------------------------------------------------------------
    def _cycle(self, t: float) -> PerceptionOutput:
        dm_pose = self.dm.predict(self._voted, self._pwm or self.dm_idle_pwm(), self.period_s)
        poses = {b: self.filters[b].pose() for b in BRANCHES}
        for faulty, healthy in self._virtual.items():
            poses[faulty] = mean_pose([poses[healthy], dm_pose])
        poses["DM"] = dm_pose
        vote = self.voter.step(VoterInputs(poses["B1"], poses["B2"], poses["DM"],
                                           (self._active["B1"], self._active["B2"], True)))
        self._voted = np.asarray(vote.pose, dtype=float)
        residuals = self._residuals(t)
        settled = (self.monitoring and self._started is not None
                   and t - self._started >= self.settle_s)
        if not settled:
            self._readings.clear()   # a frozen streak counts only while the detector runs
        deviations = {**self._deviations(t, dm_pose), **self._held_deviations(t),
                      **self._innovations(t, poses)}
        defects = {b: self.filters[b].covariance_defect() for b in BRANCHES
                   if b not in self._virtual and self._active[b]}
        silence = {f"{kind}{instance + 1}": last - first
                   for (kind, instance), (first, last) in self._twin_since.items()}
        events = (self.detector.step(t, vote.agreements, residuals, deviations, defects,
                                     self._frozen_durations(), silence)
                  if settled else [])
        for event in list(events):
            response = self.recovery.respond(event)
            if response is not None:
                action, recovered = response
                self._execute(action)
                events.append(recovered)
                if (event.fault == "hardware" and event.sensor is not None
                        and event.sensor[:-1] in _RESTORABLE and self._restore_after_s > 0):
                    self._restorable[event.sensor] = (action, None)
        if settled and self._restorable:
            events += self._restore(t, residuals, deviations)
        self.events.extend(events)
        return PerceptionOutput(t, self._voted.copy(), poses, vote.agreements,
                                {k: float(np.linalg.norm(v)) for k, v in residuals.items()},
                                vote.alarm, events)

    def velocity_ned(self) -> np.ndarray:
        """Mean NED velocity (m/s) of the Kalman branches still trusted (active, not replaced
        by a virtual branch); the voter votes poses only, the controllers need a velocity."""
        trusted = self.trusted_branches or BRANCHES
        return np.mean([self.filters[b].velocity() for b in trusted], axis=0)

    def rates_body(self) -> np.ndarray:
        """Body rates (rad/s, FRD) of the latest gyro sample of the first trusted branch's
        IMU (zeros before one arrives)."""
        branch = (self.trusted_branches or BRANCHES)[0]
        sample = self._latest.get(("imu", self._route[(branch, "imu")]))
        return np.zeros(3) if sample is None else np.asarray(sample.gyro, dtype=float)

    @property
    def voted_pose(self) -> np.ndarray:
        """The latest voted [x, y, z, φ, θ, ψ] (m, rad; NED)."""
        return self._voted.copy()

    @property
    def trusted_branches(self) -> tuple[str, ...]:
        """The Kalman branches neither dropped nor replaced by a virtual branch."""
        return tuple(b for b in BRANCHES if self._active[b] and b not in self._virtual)

    def _track_frozen(self, sample: Sample) -> None:
        """Note when each checked reading last changed by one LSB of its wire encoding or more,
        and what its twin read meanwhile (frozen path of the detector, detector.py)."""
        if isinstance(sample, ImuSample):
            readings = (("gyro", sample.gyro), ("accel", sample.accel))
        elif isinstance(sample, RangeSample) and sample.min_m < sample.distance_m < sample.max_m:
            readings = (("lidar", (sample.distance_m,)),)
        else:
            return
        instance = sample.instance
        for kind, value in readings:
            lsb = self._frozen_lsb.get(kind)
            if lsb is None:
                continue   # not checked
            key = f"{kind}{instance + 1}"
            # scalar per axis (1–3 values at IMU rate; numpy's per-call overhead dominated):
            # round() rounds half to even as np.rint does, and the codes are exact integers
            try:
                code = tuple([round(v / lsb) for v in value])
            except OverflowError:   # a finite reading beyond float range in LSBs: ±inf codes
                code = tuple([round(c) if math.isfinite(c) else c
                              for c in (v / lsb for v in value)])
            own = self._readings.get(key)
            if own is None or own.code != code:   # same lengths
                self._readings[key] = _Frozen(code, lsb, sample.t, sample.t)
            else:
                own.repeat(sample.t)
            twin = self._readings.get(f"{kind}{2 - instance}")
            if twin is not None:
                twin.witness(code)

    def _track_silence(self, kind: str, instance: int, t: float) -> None:
        """A sample of (``kind``, ``instance``) arrived by ``t`` (s): that sensor is not silent,
        and its twin, if it has reported before, has been silent while this one reported. The
        span is measured in the twin's arrivals, on the caller's clock — not in the samples'
        stamps (each stream its own clock: a real log's GNSS fixes run seconds ahead of its
        IMUs) nor in cycle time; and a gap of this sensor's own beyond the kind's limit starts
        the span again (after a 3 s gap of a whole log, RAW_IMU came back one poll before
        SCALED_IMU2: both were silent, neither is faulty)."""
        limit = self._stale_after_s.get(kind)
        if instance not in (0, 1) or limit is None:
            return
        self._twin_since.pop((kind, instance), None)
        twin = (kind, 1 - instance)
        if twin in self._latest:
            first, last = self._twin_since.get(twin, (t, t))
            if t - last > limit:
                first = t   # this sensor was silent as long: the link's gap, not the twin's
            self._twin_since[twin] = (first, t)

    def _frozen_durations(self) -> dict[str, tuple[float, float]]:
        """Per checked sensor: seconds between its first and latest readings on one code, and
        how much its twin's readings spread meanwhile, net of one LSB per axis (SI)."""
        return {key: (r.last - r.since, r.twin_span()) for key, r in self._readings.items()}

    def dm_idle_pwm(self) -> tuple[float, ...]:
        """Motor PWM before any SERVO_OUTPUT_RAW arrived: motors stopped."""
        vehicle = self.dm.vehicle
        return (vehicle.rotor.pwm_min_us,) * vehicle.n_motors

    def _fresh(self, kind: str, t: float) -> tuple[Sample, Sample] | None:
        a, b = self._latest.get((kind, 0)), self._latest.get((kind, 1))
        if a is None or b is None or t - min(a.t, b.t) > RESIDUAL_FRESH_S:
            return None
        return a, b

    def _simultaneous(self, kind: str, t: float) -> tuple[Sample, Sample] | None:
        """Like :meth:`_fresh`, but of the latest two samples of each instance the pair
        nearest in time: two streams of the same rate arrive in either order (RAW_IMU and
        SCALED_IMU2 of one instant, 0.5 ms apart on a real ArduCopter), and the latest of each
        may be a period apart, a difference of motion (angular acceleration × 20 ms), not of
        the sensors."""
        pair = self._fresh(kind, t)
        if pair is None:
            return None
        a, b = pair
        candidates = [(a, b)]
        if (a_prev := self._previous.get((kind, 0))) is not None:
            candidates.append((a_prev, b))
        if (b_prev := self._previous.get((kind, 1))) is not None:
            candidates.append((a, b_prev))
        return min(candidates, key=lambda ab: abs(ab[0].t - ab[1].t))

    def _residuals(self, t: float) -> dict[str, np.ndarray | float]:
        """sensor1 − sensor2 per kind of the detector's RESIDUAL_UNITS (SI, angles wrapped),
        each the measured state of Table 6.3: the GPS horizontal NED position (d; altitude is
        the lidar's), the accelerometers' x and y (ẍ, ÿ) and the gyros' x and y (φ̇, θ̇), on the
        sensors' own FRD axes — the thesis's small-angle model (SPEC §2: (φ̇, θ̇, ψ̇) ≈ (p, q, r)),
        and a difference of two sensors that does not depend on the attitude being diagnosed."""
        out: dict[str, np.ndarray | float] = {}
        roll, pitch = self._voted[3], self._voted[4]
        if (pair := self._fresh("gps", t)) is not None:
            out["gps"] = (self._ned(pair[0]) - self._ned(pair[1]))[:2]    # Table 6.3: d
        if (pair := self._simultaneous("imu", t)) is not None:
            out["accel"] = np.subtract(pair[0].accel[:2], pair[1].accel[:2])   # Table 6.3: ẍ, ÿ
            out["gyro"] = np.subtract(pair[0].gyro[:2], pair[1].gyro[:2])      # Table 6.3: φ̇, θ̇
        if (pair := self._fresh("mag", t)) is not None:
            out["mag"] = wrap_pi(_heading(pair[0].field, roll, pitch)
                                 - _heading(pair[1].field, roll, pitch))
        if (pair := self._fresh("lidar", t)) is not None:
            cos_tilt = math.cos(roll) * math.cos(pitch)
            out["lidar"] = (pair[0].distance_m - pair[1].distance_m) * cos_tilt
        return out

    def _deviations(self, t: float, dm_pose: np.ndarray) -> dict[str, float]:
        """Each fresh GPS's and compass's distance to the DM's prediction (the detector's
        residual path): horizontal position (m), heading (rad, true)."""
        out: dict[str, float] = {}
        roll, pitch = dm_pose[3], dm_pose[4]
        for (kind, instance), sample in self._latest.items():
            if t - sample.t > RESIDUAL_FRESH_S:
                continue
            name = f"{kind}{instance + 1}"
            if kind == "gps":
                out[name] = float(np.linalg.norm(self._ned(sample)[:2] - dm_pose[:2]))
            elif kind == "mag":
                heading = _heading(sample.field, roll, pitch) + self.declination_rad
                out[name] = abs(wrap_pi(heading - dm_pose[5]))
        return out

    def _held_deviations(self, t: float) -> dict[str, float]:
        """Each lidar's, accelerometer's and gyro's deviation from its kind's held reference
        (held_reference.py; the detector's residual path), keyed ``lidar1``, ``accel2``,
        ``gyro1`` …: heights (m) propagated by the mean GNSS vertical velocity (0 from
        GPS_RAW_INT / GPS2_RAW, which carry none: the height is then held), accelerometer
        x, y (m/s², Table 6.3's ẍ, ÿ) by the change of the DM's specific force, gyro x, y
        (rad/s, φ̇, θ̇) by the DM's angular acceleration (eq 2.24 under the motor commands)."""
        out: dict[str, float] = {}
        force_xy = self.dm.specific_force()[:2]
        last_force, self._dm_force_xy = self._dm_force_xy, force_xy
        readings: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        if (pair := self._simultaneous("imu", t)) is not None:
            force_change = np.zeros(2) if last_force is None else force_xy - last_force
            readings["accel"] = (np.asarray(pair[0].accel[:2]), np.asarray(pair[1].accel[:2]),
                                 force_change)
            readings["gyro"] = (np.asarray(pair[0].gyro[:2]), np.asarray(pair[1].gyro[:2]),
                                self.dm.angular_acceleration()[:2] * self.period_s)
        if (pair := self._fresh("lidar", t)) is not None:
            cos_tilt = math.cos(self._voted[3]) * math.cos(self._voted[4])
            fixes = self._fresh("gps", t)
            climb = 0.0 if fixes is None else -(fixes[0].vel_ned[2] + fixes[1].vel_ned[2]) / 2.0
            readings["lidar"] = (np.array([pair[0].distance_m * cos_tilt]),
                                 np.array([pair[1].distance_m * cos_tilt]),
                                 np.array([climb * self.period_s]))
        for kind, (first, second, change) in readings.items():
            if kind in self._held:
                out[f"{kind}1"], out[f"{kind}2"] = self._held[kind].update(t, first, second,
                                                                          change)
        return out

    def _innovations(self, t: float, poses: Mapping[str, np.ndarray]) -> dict[str, float]:
        """Each branch's distance, per quantity, to the mean of its fresh redundant sensors
        (GPS horizontal and per axis, lidar height, compass heading), keyed "B1:horizontal"."""
        out: dict[str, float] = {}
        branches = {b: poses[b] for b in BRANCHES if b not in self._virtual}
        if (pair := self._fresh("gps", t)) is not None:
            mean = (self._ned(pair[0]) + self._ned(pair[1])) / 2.0
            for b, pose in branches.items():
                out[f"{b}:horizontal"] = float(np.linalg.norm(pose[:2] - mean[:2]))
                out[f"{b}:x"], out[f"{b}:y"] = abs(pose[0] - mean[0]), abs(pose[1] - mean[1])
        if (pair := self._fresh("lidar", t)) is not None:
            for b, pose in branches.items():
                cos_tilt = math.cos(pose[3]) * math.cos(pose[4])
                height = (pair[0].distance_m + pair[1].distance_m) / 2.0 * cos_tilt
                out[f"{b}:z"] = abs(pose[2] + height)
        return out

    def _ned(self, gps: GpsSample) -> np.ndarray:
        """``gps``'s NED position about the origin (read-only; converted once per fix: each
        cycle's residuals, deviations and innovations reuse the latest fixes)."""
        cached = self._ned_of.get(gps.instance)
        if cached is not None and cached[0] is gps:
            return cached[1]
        ned = np.array(self.origin.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m))
        ned.flags.writeable = False
        self._ned_of[gps.instance] = (gps, ned)
        return ned

    def _restore(self, t: float, residuals: Mapping[str, np.ndarray | float],
                 deviations: Mapping[str, float]) -> list[Event]:
        """Take back each hardware recovery whose sensor has been healthy long enough (module
        docstring): ``restored`` events."""
        events = []
        thresholds = self.detector.config.residual_thresholds
        for sensor, (action, since) in list(self._restorable.items()):
            kind = sensor[:-1]
            residual = residuals.get(kind)
            deviation = deviations.get(sensor, math.nan)
            limit = 0.5 * thresholds[kind]
            # a sensor still on one code for its frozen limit is not healthy, however close
            # that code is to its twin (a stuck lidar while the vehicle hovers at its height)
            reading = self._readings.get(sensor)
            frozen_s = self.detector.config.frozen_after_s.get(kind, math.inf)
            healthy = (residual is not None and float(np.linalg.norm(residual)) <= limit
                       and deviation <= limit
                       and not (reading is not None and reading.last - reading.since >= frozen_s))
            if not healthy:
                self._restorable[sensor] = (action, None)
                continue
            since = t if since is None else since
            self._restorable[sensor] = (action, since)
            if t - since < self._restore_after_s:
                continue
            del self._restorable[sensor]
            branch = action.branch
            if isinstance(action, (VirtualBranch, DropBranch)):
                # its KF fused the faulty sensor all along (and converges back in seconds):
                # its navigation state restarts from the other branch's, its IMU's bias kept
                self.filters[branch].reset_from(self.filters[_twin_branch(branch)].copy_state())
                self._virtual.pop(branch, None)
                self._active[branch] = True
            elif isinstance(action, ReplaceSensor):
                self._route[(branch, action.kind)] = BRANCHES.index(branch)
            self.detector.condemned.discard(sensor)
            events.append(Event(t, "restored", branch=branch, fault="hardware", sensor=sensor,
                                detail=f"{sensor} within {limit:.3g} {_UNIT[kind]} of its twin "
                                f"and of the DM for {self._restore_after_s:g} s: {branch} "
                                f"votes its own {filter_of(branch).upper()} again"))
        return events

    def _execute(self, action: RecoveryAction) -> None:
        if isinstance(action, VirtualBranch):
            self._virtual[action.branch] = action.healthy
        elif isinstance(action, DropBranch):
            self._active[action.branch] = False
        elif isinstance(action, ReplaceSensor):
            self._route[(action.branch, action.kind)] = int(action.twin[-1]) - 1
        elif isinstance(action, ReinitialiseFilter):
            # Sol1: a new instance of the filter code started from the healthy KF's state; the
            # faulty instance, and its defect, are discarded
            self.filters[action.branch] = self._new_filter(self.filters[action.source].copy_state())
        elif isinstance(action, SwapBackupCore):
            # Sol3: the hot standby takes over; a new standby starts from its state, so that
            # a later software fault of this branch has a backup too
            core = self.filters[action.branch] = self._backups[action.branch]
            self._backups[action.branch] = self._new_filter(core.copy_state())
        elif isinstance(action, ResetDynamicModel):
            self.dm.reset(action.pose(self.filters["B1"].pose(), self.filters["B2"].pose()))


@dataclass
class _Frozen:
    """A checked sensor's latest reading as codes (multiples of ``lsb``, its wire encoding's
    LSB; one integer per axis), since when it has been the same, when it was last seen, and the
    per-axis code range of its twin's readings over that time (None until the twin reports). A
    twin reading counts once this sensor has repeated itself after it (:meth:`repeat`): a twin
    that moves just before this sensor's next sample is no evidence against it yet. Per-axis
    tuples of ints, not arrays: this runs per IMU sample on 1–3 values."""

    code: tuple[int, ...]
    lsb: float
    since: float
    last: float
    lo: tuple[int, ...] | None = None
    hi: tuple[int, ...] | None = None
    pending: tuple[tuple[int, ...], tuple[int, ...]] | None = None   # twin's range since ``last``

    def witness(self, code: tuple[int, ...]) -> None:
        """The twin read ``code`` after this sensor's latest reading."""
        self.pending = (code, code) if self.pending is None else (
            tuple(map(min, self.pending[0], code)), tuple(map(max, self.pending[1], code)))

    def repeat(self, t: float) -> None:
        """This sensor read the same code again at ``t``: the twin's pending readings count."""
        self.last = t
        if self.pending is not None:
            lo, hi = self.pending
            self.lo = lo if self.lo is None else tuple(map(min, self.lo, lo))
            self.hi = hi if self.hi is None else tuple(map(max, self.hi, hi))
            self.pending = None

    def twin_span(self) -> float:
        """Norm of the twin's per-axis spread less one LSB (0 for a twin that only flickers
        between two adjacent codes), SI."""
        if self.lo is None or self.hi is None:
            return 0.0
        # integer spreads (codes): their sum of squares is exact (spreads of a 16-bit wire
        # encoding, far below 2**26), so this equals np.linalg.norm of them bit for bit
        spread = [max(h - lo - 1, 0) for lo, h in zip(self.lo, self.hi)]
        return math.sqrt(sum(d * d for d in spread)) * self.lsb


def _heading(field_body: Sequence[float], roll: float, pitch: float) -> float:
    """Magnetic heading (rad) of a body-frame field, tilt-compensated with roll and pitch."""
    level = rotate_body_to_ned(quat_from_euler(roll, pitch, 0.0), field_body)
    return math.atan2(-level[1], level[0])
