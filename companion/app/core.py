"""The companion's core: ``Companion.step(samples, t, autopilot) -> commands`` (DESIGN.md).

This module owns the flight sequence and what happens each step, on the caller's clock
(simulated time in lockstep, a monotonic clock live; never the wall clock):

1. **wait** for the autopilot's HEARTBEAT, the NED origin, a GPS1 fix and a compass sample,
   then start :class:`~companion.estimation.perception.Perception` and let it settle;
2. for our attitude set-points, **GUID_OPTIONS bit 3** (thrust is thrust) read, set with
   PARAM_SET and verified in the PARAM_VALUE echo; then **GUIDED, arm, take off** (SetMode / Arm / Takeoff, re-sent each ``retry_s`` until the
   HEARTBEAT shows them, as a GCS does); climb to the scenario's altitude and settle;
3. **mission**: scenario time τ = t − t0 starts; the trajectory, about the take-off point
   (:attr:`Companion.anchor_ned`: ArduPilot's LOCAL_POSITION_NED when it armed), gives the reference; the
   scenario's controller flies it — ``ardupilot``: position targets for ArduCopter's own
   position controller; ``ardupilot_ff``: the same with the wind observer's acceleration
   feed-forward (:class:`~companion.app.position_pilot.PositionPilot`); ``obs_sta``, ``sta``,
   ``adaptive_sta``, ``pid``: our laws on the voted state, their output shaped by
   :class:`~companion.control.limits.SetpointLimits` and sent as attitude + normalised thrust
   (the pilot's ``attitude_setpoints``: only then is GUID_OPTIONS bit 3 set); setpoints go out
   at ``setpoint_hz``;
4. **land** (mode LAND) when τ reaches the scenario's duration.

Fault detection runs from the end of the climb (SETTLE) on: on the ground the rangefinders are
below their minimum range and both branches' altitudes rest on GPS alone, whose vertical
errors (≈ 1 m) make the two KFs disagree by more than the voter's 2a = 1 m — not a fault of
either. The vote runs from the start.

Recovery on the autopilot (:class:`~companion.app.autopilot_recovery.AutopilotRecovery`,
``configs/recovery/default.toml``; not in monitor mode): each step's identifications become
actions through ArduPilot's own mechanisms — a faulty GPS receiver: GPS_AUTO_SWITCH /
GPS_PRIMARY onto the healthy one, or the position targets corrected by ArduPilot's estimate
(LOCAL_POSITION_NED) where that switch is refused; a faulty IMU: INS_USE(2) = 0 — with their
``recovered`` / ``restored`` / ``refused`` events; while it corrects targets, a stale
LOCAL_POSITION_NED or an implausible correction is flying blind (``fallback`` naming ``nav1``).
Whether LOCAL_POSITION_NED is fresh — for arming, the take-off point, the climb and the
corrected targets — is the link watchdog's ``nav1`` (its freshness limit,
``configs/link/default.toml``). The parameters the core reads from the wire (COMPASS_DEC,
GUID_OPTIONS: :data:`PARAM_LIMITS`) are used only when finite and in range; a hostile value is a
``refused`` event, counted in ``summary.json`` ``link.params_refused``, and treated as no answer.

Faults: the scenario's companion-side faults act from τ = their start — sensor faults on the
received samples (:class:`~companion.faults.reception.ReceptionFaults`), covariance faults
forced on KF1/KF2. Safety:

* **lost link** — the autopilot's HEARTBEAT older than ``link_timeout_s``, or the connection
  ended (``link_closed``: EOF, reset, broken pipe): the core records ``link_lost``, sends the
  ``fallback_mode`` once (the uplink may still work) and nothing after it (the vehicle's own
  failsafe takes over);
* **flying blind** — in TAKEOFF, SETTLE and MISSION, a stream the flight depends on
  (``Freshness.required``, by default perception's: IMUs, GPSs, compasses, rangefinders) past
  its freshness limit (the link's :class:`~companion.link.validate.Watchdog`: no *accepted*
  sample, so all-rejected values count; a rangefinder not yet read is excused during the
  climb, it reads nothing below its minimum range), or the voted pose non-finite: the core
  stops sending set-points, commands the ``fallback_mode`` and records ``fallback`` naming the
  stream (``sensor``), in the step the limit is passed;
* **perception unusable** — every trusted Kalman branch lost, or the vote in alarm for
  ``unusable_after_s``: the same, ``fallback`` without a sensor;
* **the vehicle taken away** — in TAKEOFF, SETTLE and MISSION, a HEARTBEAT that shows the
  vehicle disarmed or out of GUIDED (the pilot, or one of ArduPilot's failsafes): the core
  records ``vehicle_disarmed`` or ``pilot_takeover``, commands nothing more (ABORTED) and the
  run ends (:attr:`~companion.app.session.FlightSession.over`).

Nor does it arm while a stream the flight depends on (the rangefinders excepted: they read
below their minimum range on the ground) is past its freshness limit. Until it starts
perception the core stays in WAIT, and until the inputs are fresh in ARM;
:attr:`Companion.waiting_for` says for what (an origin the link refused is never used: its reason is the link's). The motor FDI runs
on every step (:class:`~companion.app.motor_guard.MotorGuard`):
its ``motor_failure`` events, and near the vehicle's fault-tolerance limit the response policy's
mode (``configs/fdi/motor.toml``), entered like a perception fallback. Every event is a ``summary.json`` event (DESIGN.md "Contracts"), stamped with
the run time ``t`` (the scenario's τ = 0 is :attr:`Companion.t0`).

**Monitor mode** (``monitor=True``, for ``ftc console``): after WAIT the core enters MONITOR
(τ = 0 there) and never commands anything, not even on a lost link — the operator flies. The
detector runs while the autopilot is armed and the voted altitude is at least
``monitor_altitude_m`` (the rangefinders read); companion-side faults come live from the
operator through :meth:`Companion.add_fault` / :meth:`Companion.remove_fault`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from companion.app.autopilot_recovery import (AutopilotRecovery, AutopilotRecoveryConfig,
                                              load_named_recovery_config)
from companion.app.motor_guard import MotorGuard
from companion.app.scenario import Scenario
from companion.control.reference import Reference

from companion.estimation.branch_filter import BranchFilter
from companion.estimation.branches import FILTERS
from companion.estimation.filter_config import (FilterConfig, load_named_filter_config,
                                                load_named_link_filter_config)
from companion.estimation.motor_fdi_config import MotorFdiConfig, load_named_motor_fdi_config
from companion.estimation.perception import Perception, PerceptionOutput
from companion.estimation.perception_config import (PerceptionConfig,
                                                    load_named_perception_config)
from companion.events import Event
from companion.faults import Fault, FaultSchedule
from companion.faults.reception import ReceptionFaults
from companion.link.ardupilot import AutopilotState
from companion.link.commands import (
    COPTER_MODES, Arm, Command, ParamRead, ParamSet, PositionTarget, SetMode, Takeoff,
)
from companion.link.validate import NAV_STREAM, Watchdog, param_refusal
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import VehicleParams
from companion.samples import GpsSample, MagSample, NavSample, Sample


#: GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust field is thrust, not a climb rate
GUID_OPTION_THRUST = 1 << 3
#: the parameters the core reads from the autopilot → (lowest, highest, integer-valued): a
#: PARAM_VALUE is any float32 on the wire (NaN, 1e30); a value outside is refused
#: (:meth:`Companion._param`). COMPASS_DEC is radians (AP_Compass: ±π); GUID_OPTIONS a bitmask.
PARAM_LIMITS = {"COMPASS_DEC": (-math.pi, math.pi, False),
                "GUID_OPTIONS": (0.0, 65535.0, True)}
#: the targets of covariance (software) faults
_ESTIMATORS = FILTERS
#: streams excused while they have never been read during the climb: rangefinders read nothing
#: below their minimum range
_CLIMB_EXCUSED = ("lidar1", "lidar2")


class Phase(Enum):
    WAIT = "wait"              # autopilot, origin, first fixes, perception settling
    PARAMS = "params"          # GUID_OPTIONS bit 3 (thrust is thrust), for attitude set-points
    GUIDED = "guided"
    ARM = "arm"
    TAKEOFF = "takeoff"
    SETTLE = "settle"
    MISSION = "mission"
    LAND = "land"
    FALLBACK = "fallback"      # perception unusable: fallback mode commanded, no setpoints
    LINK_LOST = "link_lost"    # no HEARTBEAT: the fallback mode sent once, then nothing
    ABORTED = "aborted"        # disarmed or taken out of GUIDED in flight: nothing commanded
    MONITOR = "monitor"        # monitor mode: perception and FDI only, nothing commanded


#: the phases in which the core flies the vehicle (its safety checks apply)
_FLYING = frozenset((Phase.TAKEOFF, Phase.SETTLE, Phase.MISSION))


@dataclass(frozen=True)
class CoreConfig:
    """Timing and safety of the core (s, Hz, m)."""

    setpoint_hz: float = 25.0          # ≥ 25 Hz, well inside ArduCopter's GUID_TIMEOUT (3 s)
    retry_s: float = 1.0               # re-send mode/arm/take-off commands not yet effective
    link_timeout_s: float = 3.0        # HEARTBEAT age (ArduPilot sends 1 Hz) → link lost
    unusable_after_s: float = 1.0      # vote in alarm this long → perception unusable
    fallback_mode: str = "LAND"        # LAND, BRAKE or LOITER
    takeoff_reached: float = 0.95      # fraction of the take-off altitude that ends the climb
    perception_settle_s: float = 5.0   # branches converge before the detector runs
    param_wait_s: float = 3.0          # how long to wait for COMPASS_DEC before doing without
    monitor_altitude_m: float = 1.0    # monitor mode: the detector runs armed above this

    def __post_init__(self) -> None:
        if self.fallback_mode not in COPTER_MODES:
            raise ValueError(f"fallback_mode {self.fallback_mode!r}: one of "
                             + ", ".join(COPTER_MODES))


@dataclass(frozen=True)
class CompanionConfigs:
    """The configuration files a :class:`Companion` flies with, read at the edge (the run
    builders, the CLI) so that nothing is read while it flies."""

    perception: PerceptionConfig       # configs/perception/NAME.toml: voter, detector, recovery
    filters: FilterConfig              # configs/perception/filters.toml: the KFs and the DM
    motor_fdi: MotorFdiConfig          # configs/fdi/motor.toml: motor FDI and its response
    recovery: AutopilotRecoveryConfig  # configs/recovery/default.toml: actions on ArduPilot

    @classmethod
    def for_scenario(cls, scenario: Scenario, link_filters: str | None = None
                     ) -> CompanionConfigs:
        """The scenario's perception configuration, the default filters (with
        ``configs/filters/LINK_FILTERS.toml`` over them when given: what the link's sensor
        stamps mean, e.g. ``"ardupilot"``), motor FDI and recovery actions on the autopilot."""
        filters = (load_named_filter_config() if link_filters is None
                   else load_named_link_filter_config(link_filters))
        return cls(load_named_perception_config(scenario.perception), filters,
                   load_named_motor_fdi_config(), load_named_recovery_config())


@dataclass
class StepResult:
    """What one step produced: commands to send, perception cycles run, new events."""

    commands: list[Command] = field(default_factory=list)
    outputs: list[PerceptionOutput] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    reference: Reference | None = None


class Companion:
    """One flight of ``scenario`` on ``vehicle`` with ``configs`` (module docstring; e.g.
    :meth:`CompanionConfigs.for_scenario`). ``declination_rad``: the magnetic declination at
    the origin (ArduPilot's COMPASS_DEC), for the compass heading. ``monitor``: monitor mode
    (module docstring)."""

    def __init__(self, vehicle: VehicleParams, scenario: Scenario, configs: CompanionConfigs,
                 *, declination_rad: float = 0.0, config: CoreConfig = CoreConfig(),
                 controller=None, monitor: bool = False) -> None:
        self.vehicle = vehicle
        self.monitor = monitor
        self.configs = configs
        self.motor_guard = MotorGuard(vehicle, configs.motor_fdi)
        self.scenario = scenario
        self.config = config
        self.declination_rad = declination_rad
        self.controller = controller          # None: ArduPilot flies our position targets
        # (else a pilot: command(perception, reference, t) → a setpoint; attitude_setpoints)
        self.autopilot_recovery = None if monitor else AutopilotRecovery(
            configs.recovery, steers_targets=controller is None
            or not controller.attitude_setpoints, vehicle=vehicle)
        self.phase = Phase.WAIT
        self.perception: Perception | None = None
        self.reception: ReceptionFaults | None = None
        self.t0: float | None = None           # run time of the scenario's τ = 0
        self.events: list[Event] = []
        self._software = FaultSchedule((), np.random.default_rng(0))
        #: each active covariance fault → the filter instance it is a defect of
        self._defective: dict[Fault, BranchFilter] = {}
        self._last_sent: dict[str, float] = {}
        self._next_setpoint = -math.inf
        self._phase_since = 0.0
        self._alarm_since: float | None = None
        self._origin: GeodeticOrigin | None = None
        self._watchdog: Watchdog | None = None
        self.ended_by: str | None = None       # ABORTED: vehicle_disarmed or pilot_takeover
        self._missing = ["the autopilot's HEARTBEAT"]   # what WAIT waits for (waiting_for)
        self._arm_blocked: list[str] = []      # the stale inputs ARM waits for (waiting_for)
        self._gps1_seen = False
        self._declination_asked: float | None = None   # when COMPASS_DEC was first asked for
        self._mag: MagSample | None = None
        self._sample_clock = 0.0               # latest sample time (the autopilot's clock)
        self._nav: np.ndarray | None = None   # ArduPilot's latest LOCAL_POSITION_NED (m)
        #: the take-off point in the NED frame (m): the trajectory is flown about it
        self.anchor_ned = np.zeros(3)
        self._params: Mapping[str, float] = {}
        #: parameter → how many distinct values of it the core refused (PARAM_LIMITS)
        self.params_refused: dict[str, int] = {}
        self._refused_value: dict[str, str] = {}   # parameter → the latest refused, as text

    # --- the step -----------------------------------------------------------------------------
    def step(self, samples: Sequence[Sample], t: float, autopilot: AutopilotState | None,
             origin: GeodeticOrigin | None,
             params: Mapping[str, float] | None = None, *, watchdog: Watchdog | None = None,
             link_closed: str | None = None) -> StepResult:
        """Take the samples accepted by the link at run time ``t`` (s) with the autopilot's
        latest HEARTBEAT state, the NED origin and the parameters it has reported, the link's
        stream watchdog (None: no freshness checks) and why its connection ended (None: it has
        not); return what to send and what happened."""
        self._params = params or {}
        self._watchdog = watchdog
        result = StepResult()
        if self.phase in (Phase.LINK_LOST, Phase.ABORTED):
            return result
        silent = autopilot is None or t - autopilot.last_seen_s > self.config.link_timeout_s
        if link_closed is not None or (silent and self.phase is not Phase.WAIT):
            why = (f"connection ended ({link_closed})" if link_closed is not None
                   else f"no HEARTBEAT for {self.config.link_timeout_s:g} s")
            self._event(result, t, "link_lost", detail=f"{why}: setpoints stopped, mode "
                        f"{self.config.fallback_mode} sent once in case the uplink still "
                        "works; the vehicle's own failsafe is in charge")
            if not self.monitor:
                result.commands.append(SetMode(self.config.fallback_mode))
            self._enter(Phase.LINK_LOST, t)
            return result
        if silent:
            return result
        self._origin = self._origin or origin
        if samples:
            self._sample_clock = max(self._sample_clock, max(s.t for s in samples))
            nav = [s for s in samples if isinstance(s, NavSample)]
            if nav:
                self._nav = np.asarray(nav[-1].position_ned, dtype=float)
        samples = self._received(samples)
        if self.perception is None and not self._start_perception(samples, t, result):
            return result
        assert self.perception is not None
        self._force_software_faults(t)
        # the DM flies on the motors the FDI still trusts (its estimates up to the last step)
        self.perception.set_motor_effectiveness(self.motor_guard.fdi.effectiveness)
        result.outputs = self.perception.step(samples, t)
        for output in result.outputs:
            for event in output.events:
                self._record(result, event)
        if self.autopilot_recovery is not None:
            commands, events = self.autopilot_recovery.step(t, samples, result.outputs,
                                                            self._params, watchdog=watchdog)
            result.commands += commands
            for event in events:
                self._record(result, event)
        self._guard_motors(samples, t, result)
        self._sequence(t, autopilot, result)
        return result

    def interrupted(self, t: float) -> Event:
        """The operator interrupted the run at run time ``t`` (Ctrl-C): record and return its
        ``link_lost`` event (the companion sends nothing more: its process is ending)."""
        event = Event(round(t, 4), "link_lost",
                      detail="interrupted by the operator: setpoints stopped")
        self.events.append(event)
        return event

    @property
    def phase_since(self) -> float:
        """Run time (s) the current phase was entered."""
        return self._phase_since

    @property
    def waiting_for(self) -> list[str]:
        """What the core waits for: in WAIT, what perception still needs before it starts; in
        ARM, the stale inputs that keep it from arming (empty otherwise)."""
        if self.perception is None:
            return self._missing
        return self._arm_blocked if self.phase is Phase.ARM else []

    # --- live faults (monitor mode) -----------------------------------------------------------
    def add_fault(self, fault: Fault, t: float) -> Fault:
        """Schedule companion-side ``fault`` from now until :meth:`remove_fault` (its own start
        and end are replaced): a sensor fault on the samples received from the latest one's
        time on, a covariance fault (kf1, kf2) from run time ``t``. Returns the scheduled
        object. RuntimeError before the fault schedules exist (MISSION or MONITOR starts them)."""
        if self.reception is None or self.t0 is None:
            raise RuntimeError("companion-side faults start with the mission or monitoring "
                               f"(phase {self.phase.value})")
        if fault.target in _ESTIMATORS:
            scheduled = replace(fault, start=max(0.0, t - self.t0), end=math.inf)
            self._software.add(scheduled)
        else:
            scheduled = replace(fault, start=self._sample_clock, end=math.inf)
            self.reception.schedule.add(scheduled)
        return scheduled

    def remove_fault(self, fault: Fault) -> None:
        """Unschedule a fault :meth:`add_fault` returned."""
        assert self.reception is not None
        schedule = self._software if fault.target in _ESTIMATORS else self.reception.schedule
        schedule.remove(fault)

    # --- inputs -------------------------------------------------------------------------------
    def _guard_motors(self, samples: Sequence[Sample], t: float, result: StepResult) -> None:
        """Motor FDI and its response (:class:`~companion.app.motor_guard.MotorGuard`): events;
        near the fault-tolerance limit, the policy's mode through the FALLBACK phase."""
        events, command = self.motor_guard.step(samples, t)
        if self.autopilot_recovery is not None:   # the table entry into ArduPilot's mixer
            events += self.autopilot_recovery.mixer(t, self.motor_guard.mixing)
        for event in events:
            self._record(result, event)
        if isinstance(command, SetMode) and not self.monitor and self.phase not in (
                Phase.FALLBACK, Phase.LINK_LOST):
            self.config = replace(self.config, fallback_mode=command.mode)
            self._enter(Phase.FALLBACK, t)

    def _received(self, samples: Sequence[Sample]) -> list[Sample]:
        if self.reception is None:
            return list(samples)
        return [f for s in samples if (f := self.reception.apply(s)) is not None]

    def _start_perception(self, samples: Sequence[Sample], t: float,
                          result: StepResult) -> bool:
        """Start perception once the origin, a GPS1 fix, a compass sample and the autopilot's
        COMPASS_DEC are known. COMPASS_DEC is asked for only once the origin is: ArduPilot
        (COMPASS_AUTODEC 1, its default) sets it from its first GPS position — ArduCopter 4.7
        SITL answers 0.0 at boot and 0.2234 rad (12.8°, its home's declination) seconds later;
        read at boot, it left our heading 12.8° off ArduPilot's. After ``param_wait_s`` from
        the first request without an answer, the constructor's declination is used; a
        hostile answer (non-finite, beyond ±π: :meth:`_param`) is no answer."""
        self._mag = self._mag or next((s for s in samples if isinstance(s, MagSample)
                                       and s.instance == 0), None)
        gps = next((s for s in samples if isinstance(s, GpsSample) and s.instance == 0), None)
        declination = self._param("COMPASS_DEC", t, result)
        origin = self._origin
        if origin is not None and declination is None:
            self._declination_asked = (t if self._declination_asked is None
                                       else self._declination_asked)
            if t - self._declination_asked < self.config.param_wait_s:
                self._retry(result, t, "declination", ParamRead("COMPASS_DEC"))
                self._missing = ["COMPASS_DEC (asked for once the EKF origin is set)"]
                return False
        self._gps1_seen = self._gps1_seen or gps is not None
        self._missing = [what for what, missing in (
            ("the NED origin (GPS_GLOBAL_ORIGIN, the EKF origin)", origin is None),
            ("a GPS1 fix", not self._gps1_seen), ("a compass sample", self._mag is None))
            if missing]
        if self._missing or gps is None:      # starts on a step with a GPS1 fix
            return False
        if declination is not None:
            self.declination_rad = declination
        self.perception = Perception(
            self.vehicle, self.configs.perception, self.configs.filters, origin,
            self.declination_rad,
            settle_s=self.config.perception_settle_s)
        self.perception.monitoring = False    # armed once airborne (SETTLE)
        return True

    def _force_software_faults(self, t: float) -> None:
        """Covariance faults (SPEC §7): each one a defect of the filter instance that ran its
        target (kf1, kf2) when it became active, forced on that instance while it is active
        (in the order scheduled) and released when it ends. A software recovery that replaces
        the instance (Sol1's new filter, Sol3's backup) leaves the defect behind with it."""
        assert self.perception is not None
        if self.t0 is None:
            return
        tau = t - self.t0
        for instance in dict.fromkeys(self._defective.values()):
            instance.release_covariance()
        defective: dict[Fault, BranchFilter] = {}
        for fault in (f for kf in _ESTIMATORS for f in self._software.software_faults(kf, tau)):
            instance = self._defective.get(fault)
            if instance is None:       # becomes active: a defect of the filter running kf now
                instance = self.perception.force_covariance(fault.target, fault.field,
                                                            fault.value[0])
            else:
                instance.force_covariance(fault.field, fault.value[0])
            defective[fault] = instance
        self._defective = defective

    # --- the sequence -------------------------------------------------------------------------
    def _sequence(self, t: float, autopilot: AutopilotState, result: StepResult) -> None:
        assert self.perception is not None
        phase, cfg = self.phase, self.config
        pose = self.perception.voted_pose
        if phase in _FLYING and self._taken_away(t, autopilot, result):
            return
        if phase in _FLYING:
            blind = self._blind(t, pose)
            unusable = blind is None and self._unusable(t, result)
            if blind is not None or unusable:
                sensor, why = blind or (None, "perception unusable")
                self._event(result, t, "fallback", sensor=sensor, detail=f"{why}: mode "
                            f"{cfg.fallback_mode} commanded, setpoints stopped")
                self._enter(Phase.FALLBACK, t)
                phase = self.phase
        if phase is Phase.WAIT:
            if t - self._phase_since >= cfg.perception_settle_s and self.monitor:
                self._start_mission(t, Phase.MONITOR)
            elif t - self._phase_since >= cfg.perception_settle_s:
                attitude = self.controller is not None and self.controller.attitude_setpoints
                self._enter(Phase.PARAMS if attitude else Phase.GUIDED, t)
        elif phase is Phase.MONITOR:
            self.perception.monitoring = (autopilot.armed
                                          and -pose[2] >= cfg.monitor_altitude_m)
        elif phase is Phase.PARAMS:
            options = self._param("GUID_OPTIONS", t, result)
            if options is None:
                self._retry(result, t, "read", ParamRead("GUID_OPTIONS"))
            elif int(options) & GUID_OPTION_THRUST:
                self._enter(Phase.GUIDED, t)
            else:
                self._retry(result, t, "set", ParamSet("GUID_OPTIONS",
                                                       int(options) | GUID_OPTION_THRUST, True))
        elif phase is Phase.GUIDED:
            if autopilot.custom_mode == COPTER_MODES["GUIDED"]:
                self._enter(Phase.ARM, t)
            else:
                self._retry(result, t, "mode", SetMode("GUIDED"))
        elif phase is Phase.ARM:
            self._arm_blocked = [] if autopilot.armed else self._stale_before_arming(t)
            if autopilot.armed:
                self._anchor(t)
                self._enter(Phase.TAKEOFF, t)
            elif not self._arm_blocked:
                self._retry(result, t, "arm", Arm(True))
        elif phase is Phase.TAKEOFF:
            altitude = self.anchor_ned[2] - self._climb_z(t, pose)   # above the take-off point
            if altitude >= cfg.takeoff_reached * self.scenario.takeoff_altitude_m:
                self.perception.monitoring = True
                self._enter(Phase.SETTLE, t)
            else:
                self._retry(result, t, "takeoff", Takeoff(self.scenario.takeoff_altitude_m),
                            period=5.0)
        elif phase is Phase.SETTLE:
            if t - self._phase_since >= self.scenario.settle_s:
                self._start_mission(t)
            else:
                self._fly(t, self.scenario.trajectory.reference(0.0), result)
        elif phase is Phase.MISSION:
            tau = t - self.t0
            if tau >= self.scenario.duration_s:
                self._enter(Phase.LAND, t)
            else:
                self._fly(t, self.scenario.trajectory.reference(tau), result)
        elif phase is Phase.LAND:
            if autopilot.custom_mode != COPTER_MODES["LAND"]:
                self._retry(result, t, "mode", SetMode("LAND"))
        elif phase is Phase.FALLBACK:
            if autopilot.custom_mode != COPTER_MODES[cfg.fallback_mode]:
                self._retry(result, t, "mode", SetMode(cfg.fallback_mode))

    def _start_mission(self, t: float, phase: Phase = Phase.MISSION) -> None:
        self.t0 = t
        self._enter(phase, t)
        sample_t0 = self._sample_clock
        scenario = self.scenario
        sensor = [replace(f, start=f.start + sample_t0, end=f.end + sample_t0)
                  for f in scenario.companion_faults if f.target not in _ESTIMATORS]
        software = [f for f in scenario.companion_faults if f.target in _ESTIMATORS]
        origin = self._origin
        assert origin is not None
        rng = np.random.default_rng(scenario.seed)
        self.reception = ReceptionFaults(FaultSchedule(sensor, rng), origin)
        self._software = FaultSchedule(software, rng)

    def _anchor(self, t: float) -> None:
        """The take-off point, where the vehicle was armed: ArduPilot's own estimate
        (LOCAL_POSITION_NED, about the EKF origin — the origin of our NED frame). The companion
        arms only with a fresh one (:meth:`_stale_before_arming`); a vehicle armed by someone
        else without one keeps the origin. A vehicle re-armed where it landed is away from the
        EKF origin; its scenario's trajectory starts where it takes off."""
        nav = self._fresh_nav(t)
        if nav is not None:
            self.anchor_ned = nav.copy()

    def _climb_z(self, t: float, pose: np.ndarray) -> float:
        """Down (m) of the vehicle during ArduPilot's take-off: its own estimate when fresh
        (it flies the climb on it; ours rests on GPS alone below the rangefinders' minimum
        range, and a receiver's slowly varying vertical error of ~1 m would end the climb on
        the ground), else the voted one."""
        nav = self._fresh_nav(t)
        return float(pose[2] if nav is None else nav[2])

    def _fresh_nav(self, t: float) -> np.ndarray | None:
        """ArduPilot's latest LOCAL_POSITION_NED position (m) while the link's watchdog has it
        fresh at run time ``t`` (``nav1`` within its limit, ``configs/link/default.toml``;
        without a watchdog, no freshness checks), else None."""
        dog = self._watchdog
        if self._nav is None or (dog is not None and dog.overdue([NAV_STREAM], t, unseen=True)):
            return None
        return self._nav

    def _fly(self, t: float, reference: Reference, result: StepResult) -> None:
        reference = replace(reference, position_ned=reference.position_ned + self.anchor_ned)
        result.reference = reference
        if t < self._next_setpoint:
            return
        # the next one is due a period after this one was due, not after the tick that
        # carried it: live, the run clock moves in the autopilot's 20 ms IMU steps, and
        # ``t + period`` made 25 Hz into 16.7 Hz (0.06 s apart, measured on real SITL); a
        # set-point more than a period late starts the schedule again from now
        period = 1.0 / self.config.setpoint_hz
        due = self._next_setpoint + period
        self._next_setpoint = due if due > t else t + period
        if self.controller is None:
            command = PositionTarget(
                tuple(reference.position_ned), tuple(reference.velocity_ned),
                tuple(reference.acceleration_ned), reference.yaw_rad)
        else:
            command = self.controller.command(self.perception, reference, t)
        if isinstance(command, PositionTarget) and self.autopilot_recovery is not None:
            # ArduPilot flies it on its own estimate: shifted by where that went (recovery)
            command = replace(command,
                              position_ned=self.autopilot_recovery.target(command.position_ned))
        result.commands.append(command)

    def _taken_away(self, t: float, autopilot: AutopilotState, result: StepResult) -> bool:
        """Whether the vehicle was disarmed or taken out of GUIDED while we fly it: then the
        event, and ABORTED (nothing commanded again)."""
        if not autopilot.armed:
            kind, why = "vehicle_disarmed", "the vehicle disarmed in flight"
        elif autopilot.custom_mode != COPTER_MODES["GUIDED"]:
            mode = next((name for name, number in COPTER_MODES.items()
                         if number == autopilot.custom_mode), str(autopilot.custom_mode))
            kind, why = "pilot_takeover", f"the vehicle left GUIDED for {mode}"
        else:
            return False
        self._event(result, t, kind, detail=f"{why} (phase {self.phase.value}): mission "
                    "ended, setpoints stopped, nothing more commanded")
        self.ended_by = kind
        self._enter(Phase.ABORTED, t)
        return True

    def _blind(self, t: float, pose: np.ndarray) -> tuple[str | None, str] | None:
        """(sensor, why) when a stream the flight depends on is stale (module docstring) or
        the voted pose is non-finite; None when the companion can see."""
        if not np.all(np.isfinite(pose)):
            return None, "voted pose non-finite"
        dog = self._watchdog
        climbing = self.phase is Phase.TAKEOFF
        stale = self._stale(t, excused=[s for s in _CLIMB_EXCUSED
                                        if climbing and dog is not None and s not in dog.streams])
        if stale:
            return stale[0], "stale input: " + "; ".join(dog.describe(s, t) for s in stale)
        why = self.autopilot_recovery.blind(t) if self.autopilot_recovery else None
        return None if why is None else ("nav1", why)

    def _stale_before_arming(self, t: float) -> list[str]:
        """Why the vehicle must not be armed yet: each stream the flight depends on that is
        past its freshness limit (the rangefinders excepted: on the ground they read below
        their minimum range, so nothing of theirs is accepted until the climb), and ArduPilot's
        own position (LOCAL_POSITION_NED) when none is fresh: the trajectory is flown about
        where the vehicle arms."""
        stale = [f"not arming: {self._watchdog.describe(s, t)}"
                 for s in self._stale(t, excused=_CLIMB_EXCUSED)]
        if self._fresh_nav(t) is None:    # the take-off point (_anchor) would be unknown
            why = ("none received" if self._watchdog is None
                   else self._watchdog.describe(NAV_STREAM, t))
            stale.append(f"not arming: LOCAL_POSITION_NED {why} (ArduPilot's position: the "
                         "take-off point)")
        return stale

    def _stale(self, t: float, excused: Sequence[str]) -> list[str]:
        """The streams the flight depends on, less ``excused``, past their freshness limit at
        ``t`` or never seen (none without a watchdog)."""
        dog = self._watchdog
        if dog is None:
            return []
        return dog.overdue([s for s in dog.freshness.required if s not in excused], t,
                           unseen=True)

    def _unusable(self, t: float, result: StepResult) -> bool:
        assert self.perception is not None
        if not self.perception.trusted_branches:
            return True
        alarm = any(o.alarm for o in result.outputs)
        if not alarm:
            self._alarm_since = None
            return False
        self._alarm_since = t if self._alarm_since is None else self._alarm_since
        return t - self._alarm_since >= self.config.unusable_after_s

    # --- helpers ------------------------------------------------------------------------------
    def _param(self, name: str, t: float, result: StepResult) -> float | None:
        """The autopilot's ``name`` if it reported a value inside :data:`PARAM_LIMITS`, else
        None (as if unanswered: asked again). Each new refused value is a ``refused`` event
        naming the parameter, the value and the range, counted in :attr:`params_refused`."""
        value = self._params.get(name)
        if value is None:
            return None
        why = param_refusal(value, *PARAM_LIMITS[name])
        if why is None:
            return value
        text = f"{value:g}"
        if self._refused_value.get(name) != text:
            self._refused_value[name] = text
            self.params_refused[name] = self.params_refused.get(name, 0) + 1
            self._record(result, Event(round(t, 4), "refused", detail=(
                f"{name} from the autopilot refused: {why}; not used"),
                extra={"parameter": name, "value": text}))
        return None

    def _retry(self, result: StepResult, t: float, key: str, command: Command,
               period: float | None = None) -> None:
        if t - self._last_sent.get(key, -math.inf) >= (period or self.config.retry_s):
            result.commands.append(command)
            self._last_sent[key] = t

    def _enter(self, phase: Phase, t: float) -> None:
        self.phase = phase
        self._phase_since = t
        self._last_sent.clear()

    def _event(self, result: StepResult, t: float, kind: str, detail: str,
               sensor: str | None = None) -> None:
        self._record(result, Event(round(t, 4), kind, sensor=sensor, detail=detail))

    def _record(self, result: StepResult, event: Event) -> None:
        result.events.append(event)
        self.events.append(event)

