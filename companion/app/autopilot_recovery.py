"""What the companion's identifications make ArduPilot do: recovery actions on the autopilot.

Perception's own recovery (:mod:`companion.estimation.recovery`) repairs the companion's
estimate; the aircraft does not benefit when ArduPilot steers on its own EKF3 estimate. This
module owns :class:`AutopilotRecovery`, which turns identified sensor faults into actions on
the autopilot through ArduPilot's own mechanisms (``configs/recovery/default.toml``,
:class:`AutopilotRecoveryConfig`). Every parameter an action needs is read (PARAM_REQUEST_READ,
every ``retry_s``, ``max_attempts`` times) when the recovery starts, so that it can be put back;
an autopilot that never reported it (another firmware, an aircraft set up otherwise), or
reported a value it cannot take (:data:`PARAM_RANGES`: NaN, 1e30 from the wire), gets no
PARAM_SET: the action is **refused** with a ``refused`` event, never sent blind. Each PARAM_SET
is re-sent every ``retry_s`` until its PARAM_VALUE echo shows it (no echo after
``max_attempts``: ``refused``). ArduPilot stores every PARAM_SET in its EEPROM, so whatever is
still changed when the run ends is set back by the same driver
(:meth:`AutopilotRecovery.put_back`, which the run loop calls after its last tick: re-sent every
:data:`UNDO_RETRY_S` for :data:`UNDO_CONFIRM_S`, then ``refused`` naming the parameter).

**GPS receiver** (``identified`` hardware, ``gps1``/``gps2``):

* ``switch_receiver`` — AP_GPS's selection: ``GPS_AUTO_SWITCH`` 0 ("use primary") and
  ``GPS_PRIMARY`` = the healthy receiver (0-based), so that EKF3 fuses the healthy one.
* ``correct_targets`` (``never``, ``when_not_switched`` — the default: only when the switch
  was refused or is off —, ``until_settled`` — from the identification until ``settle_s``
  after the switch's echo, then faded out over ``fade_s``: EKF3 resets its position onto the
  new receiver at its next GPS fusion, so the correction covers only the time before — or
  ``always``) — for the controllers that give ArduPilot positions
  (``ardupilot``, ``ardupilot_ff``): ArduCopter's position controller flies the target against
  its own estimate, and EKF3 takes a receiver's glitch whole (a 3 m SIM_GPS1_GLTCH moved it
  3.06 m with no message, ``tests/ardupilot``). While the fault lasts every position target is
  shifted by how far ArduPilot's estimate (LOCAL_POSITION_NED,
  :class:`~companion.samples.NavSample`) has moved from the voted one since before the fault::

      target_NE = reference_NE + (nav_NE − voted_NE) − baseline_NE

  horizontal only (ArduPilot's altitude source is the barometer, EK3_SRC1_POSZ = 1: a GPS fault
  does not move it); ``baseline`` is the mean of ``nav − voted`` over the ``baseline_s`` before
  the identification — the two estimators' ordinary disagreement, which must not become a step
  of the target. No NavSample ever received: ``refused``. While it corrects, LOCAL_POSITION_NED
  stale on the link's watchdog (``nav1``: its freshness limit, ``configs/link/default.toml``,
  0.5 s at 25 Hz) or a correction larger than ``max_correction_m`` makes
  :meth:`AutopilotRecovery.blind` say why, and the core falls back (it cannot know where
  ArduPilot will fly a target).
* **restored** when perception takes the receiver back (its ``restored`` event: it agrees with
  its twin and with the dynamic model again, ``configs/perception/*.toml``
  ``recovery.restore_after_s``): targets no longer corrected, ``GPS_AUTO_SWITCH`` and
  ``GPS_PRIMARY`` set back to the values read at the start.

Which GPS action is better was measured on real ArduCopter 4.7 SITL
(``tests/ardupilot/test_recovery.py``, README "Recovery through ArduPilot"): with the switch
EKF3 flies on the healthy receiver and the aircraft is as good as fault-free; the correction
makes the aircraft as good as the voted estimate, which is worse than EKF3 on a healthy
receiver — hence the default. ``until_settled`` measured no better than the switch alone: what
remains (≈ 0.2 m, ≈ 2 s after a 3 m glitch) is EKF3's velocity, pulled by the glitch before the
switch and not reset with its position, which no target correction by position removes.

**IMU** (``identified`` hardware, ``imu1``/``imu2``; a frozen gyro or accelerometer is its
IMU's): ``exclude_imu`` — ``INS_USE`` / ``INS_USE2`` = 0. ArduPilot reads it at run time
(``AP_InertialSensor::use_gyro``/``use_accel``), and each EKF3 lane whose IMU is not to be used
takes the primary (first usable) IMU's gyro and accelerometer with the biases it learned for
them (``NavEKF3_core::readIMUData``). Not restored in flight: a readings-agree test cannot tell
a healthy gyro from a frozen one in a quiet hover; set back when the run ends.

**Rangefinder** (``lidar1``/``lidar2``): ArduCopter's EKF3 uses a rangefinder for height only
when ``EK3_SRC1_POSZ`` = 2; by default it is 1 (barometer) and a rangefinder fault cannot reach
ArduPilot's estimate: nothing is sent. When it is 2 and the faulty rangefinder is the one EKF3
uses (the first downward one, ``lidar1``), ``height_source``: ``EK3_SRC1_POSZ`` = 1 (barometer);
set back when the run ends.

**Motors** (the Modulo-X8 with ArduPilot's dynamic scripting matrix, ``[mixer]``):
``switch_mixer`` — the motor guard's table entry for the motors failed so far
(:attr:`~companion.app.motor_guard.MotorGuard.mixing`, given to :meth:`AutopilotRecovery.mixer`)
becomes PARAM_SET ``FTC_MIX`` = its failure mask, which ``scripts/ftc_mixer.lua``
(:mod:`companion.control.ardupilot_mixer`: the protocol) loads into ArduPilot's mixer. The script
is there when the autopilot reported ``FTC_MIX_LD`` (read at the start with the other
parameters); otherwise nothing is sent and the request is ``refused``. After the echo of
``FTC_MIX``, ``FTC_MIX_LD`` is read every ``confirm_s`` until it shows the mask — then the
``recovered`` event names the motors, the ArduPilot outputs and the entry — or, after
``confirm_timeout_s``, ``refused``. A yaw-free entry (a combination with no hover under yaw
control, which the motor guard asks for with its LAND) goes the same way; its ``recovered``
event says that yaw is given up. Not restored in flight (a failed motor does not come back);
FTC_MIX is set back (normally to 0, the nominal matrix) when the run ends, after the landing.

Each action taken is a ``recovered`` event, each one taken back a ``restored`` event (``extra``:
``action``, ``mechanism``, ``notice`` — the operator's STATUSTEXT, :mod:`companion.app.notices`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.config import load_toml
from companion.control.ardupilot_mixer import (LOADED_PARAM, MIX_PARAM, failure_mask,
                                               vehicle_table)
from companion.control.mixing import MixingEntry, YawFreeEntry
from companion.estimation.perception import PerceptionOutput
from companion.events import Event
from companion.link.commands import Command, ParamRead, ParamSet
from companion.link.validate import NAV_STREAM, Watchdog, param_refusal
from companion.model.params import VehicleParams, config_dir
from companion.samples import NavSample, Sample

#: the GPS receivers a position-source fault may name, and their 0-based AP_GPS index
RECEIVERS = {"gps1": 0, "gps2": 1}
#: ArduPilot's GPS selection parameters (AP_GPS): 0 = use the primary; the primary's index
GPS_PARAMS = ("GPS_AUTO_SWITCH", "GPS_PRIMARY")
#: the IMU a fault may name → its ArduPilot "use" parameter (AP_InertialSensor)
IMU_PARAMS = {"imu1": "INS_USE", "imu2": "INS_USE2"}
#: EKF3's height source (AP_NavEKF_Source): 1 barometer, 2 rangefinder
HEIGHT_SOURCE, BARO, RANGEFINDER = "EK3_SRC1_POSZ", 1.0, 2.0
#: the values each parameter an action reads may take (all integers: AP_GPS's GPS_AUTO_SWITCH
#: 0–4 and GPS_PRIMARY 0–1, AP_InertialSensor's INS_USE(2) 0–1, AP_NavEKF_Source's
#: EK3_SRC1_POSZ 0–6, ftc_mixer.lua's 8-motor masks): a PARAM_VALUE outside is not a value read
#: at the start — its action is refused, and it is never put back
PARAM_RANGES = {"GPS_AUTO_SWITCH": (0.0, 4.0), "GPS_PRIMARY": (0.0, 1.0), "INS_USE": (0.0, 1.0),
                "INS_USE2": (0.0, 1.0), HEIGHT_SOURCE: (0.0, 6.0), MIX_PARAM: (0.0, 255.0),
                LOADED_PARAM: (0.0, 255.0)}
SWITCH, CORRECT, EXCLUDE, HEIGHT, MIXER = ("switch_receiver", "correct_targets", "exclude_imu",
                                           "height_source", "switch_mixer")
#: the end of a run's action: every parameter still changed set back to its value at the start
PUT_BACK = "put_back"
#: how long the end of a run waits (s, on the run clock; the run loop also bounds it on the wall
#: clock: a lost autopilot's clock stands still) for ArduPilot to echo the parameters put back,
#: re-sending the ones not yet echoed every UNDO_RETRY_S
UNDO_CONFIRM_S = 3.0
UNDO_RETRY_S = 0.5
#: when ``correct_targets`` applies
CORRECT_WHEN = ("never", "when_not_switched", "until_settled", "always")
MECHANISM = {SWITCH: "PARAM_SET GPS_AUTO_SWITCH, GPS_PRIMARY",
             CORRECT: "SET_POSITION_TARGET_LOCAL_NED corrected by LOCAL_POSITION_NED",
             EXCLUDE: "PARAM_SET INS_USE / INS_USE2",
             HEIGHT: "PARAM_SET EK3_SRC1_POSZ",
             MIXER: f"PARAM_SET {MIX_PARAM}, ftc_mixer.lua loads the entry, {LOADED_PARAM} "
                    "echoes it",
             PUT_BACK: "PARAM_SET of the value read at the start, until echoed"}


@dataclass(frozen=True)
class AutopilotRecoveryConfig:
    """``configs/recovery/NAME.toml`` (module docstring; s, m)."""

    switch_receiver: bool = True
    correct_targets: str = "when_not_switched"     # one of CORRECT_WHEN
    baseline_s: float = 2.0
    max_correction_m: float = 10.0
    settle_s: float = 0.5
    fade_s: float = 1.0
    exclude_imu: bool = True
    height_source: bool = True
    switch_mixer: bool = True
    confirm_s: float = 0.2
    confirm_timeout_s: float = 3.0
    retry_s: float = 1.0
    max_attempts: int = 5
    notices_rate_hz: float = 2.0
    notices_burst: int = 4
    notices_queue: int = 16

    @property
    def params(self) -> tuple[str, ...]:
        """The parameters the enabled actions need read at the start."""
        return ((GPS_PARAMS if self.switch_receiver else ())
                + (tuple(IMU_PARAMS.values()) if self.exclude_imu else ())
                + ((HEIGHT_SOURCE,) if self.height_source else ()))


def load_recovery_config(path: str | Path) -> AutopilotRecoveryConfig:
    """A recovery config; bad or unknown keys raise a ConfigError naming file, key, range."""
    root = load_toml(path)
    pos, imu, lidar = root.section("position"), root.section("imu"), root.section("lidar")
    mixer = root.section("mixer")
    common, notices = root.section("params"), root.section("notices")
    config = AutopilotRecoveryConfig(
        switch_receiver=pos.boolean("switch_receiver"),
        correct_targets=pos.string("correct_targets", CORRECT_WHEN),
        baseline_s=pos.number("baseline_s", 0.1, 60.0),
        max_correction_m=pos.number("max_correction_m", 0.5, 100.0),
        settle_s=pos.number("settle_s", 0.0, 30.0),
        fade_s=pos.number("fade_s", 0.0, 30.0),
        exclude_imu=imu.boolean("exclude_imu"),
        height_source=lidar.boolean("height_source"),
        switch_mixer=mixer.boolean("switch_mixer"),
        confirm_s=mixer.number("confirm_s", 0.02, 5.0),
        confirm_timeout_s=mixer.number("confirm_timeout_s", 0.1, 30.0),
        retry_s=common.number("retry_s", 0.1, 10.0),
        max_attempts=common.integer("max_attempts", 1, 100),
        notices_rate_hz=notices.number("rate_hz", 0.1, 20.0),
        notices_burst=notices.integer("burst", 1, 50),
        notices_queue=notices.integer("queue", 1, 1000))
    for table in (pos, imu, lidar, mixer, common, notices, root):
        table.finish()
    return config


def load_named_recovery_config(name: str = "default") -> AutopilotRecoveryConfig:
    """:func:`load_recovery_config` of ``configs/recovery/NAME.toml``."""
    return load_recovery_config(config_dir() / "recovery" / f"{name}.toml")


@dataclass
class _ParamWrite:
    """A PARAM_SET of ``action`` re-sent every ``retry_s`` (from its first send, without drift)
    until its echo shows ``value``, at most ``max_attempts`` times
    (:meth:`AutopilotRecovery._write_params`)."""

    action: str
    name: str
    value: float
    retry_s: float
    max_attempts: int
    attempts: int = 0
    due_s: float = -math.inf            # the next send (or the refusal) is due


@dataclass
class _MixerRequest:
    """An entry sent as FTC_MIX = ``mask`` at ``since`` (s), awaiting FTC_MIX_LD = ``mask``."""

    entry: MixingEntry | YawFreeEntry
    mask: int
    since: float
    last_read_s: float = -math.inf


@dataclass
class _Episode:
    """One receiver's fault on the autopilot: what was done, the correction's baseline."""

    sensor: str
    branch: str | None
    actions: list[str] = field(default_factory=list)
    baseline: np.ndarray = field(default_factory=lambda: np.zeros(2))
    switched_s: float | None = None     # when the switch's PARAM_SETs were all echoed
    weight: float = 1.0                 # of the correction: 1 until settled, then faded to 0


class AutopilotRecovery:
    """Recovery actions on ArduPilot (module docstring). ``steers_targets``: the controller
    gives ArduPilot positions (else ``correct_targets`` does not apply). ``vehicle``: the
    aircraft, whose offline mixing table (if it has one) ``switch_mixer`` sends. Runs on the
    caller's clock (s)."""

    def __init__(self, config: AutopilotRecoveryConfig, *, steers_targets: bool,
                 vehicle: VehicleParams | None = None) -> None:
        self.config = config
        self.steers_targets = steers_targets
        mixes = (config.switch_mixer and vehicle is not None
                 and vehicle_table(vehicle) is not None)
        self._servo_map = vehicle.servo_map if mixes and vehicle is not None else None
        self._needed = config.params + ((MIX_PARAM, LOADED_PARAM) if mixes else ())
        self._mix_failed: frozenset[int] = frozenset()   # the latest entry asked for
        self._mix: _MixerRequest | None = None           # sent, not yet confirmed
        self.episode: _Episode | None = None     # the GPS receiver's
        self._original: dict[str, float] = {}   # parameter → value read at the start
        self._hostile: dict[str, str] = {}      # parameter → why its reported value is unusable
        self._changed: set[str] = set()         # parameters set and not yet set back
        self._reads: dict[str, int] = {}
        self._last_read_s = -math.inf
        self._writes: list[_ParamWrite] = []
        self._putting_back = False              # put_back() has started: the run is over
        self._nav: NavSample | None = None     # ArduPilot's latest estimate
        self._watchdog: Watchdog | None = None  # the link's: owns nav1's freshness
        self._offsets: deque[tuple[float, np.ndarray]] = deque()   # (t, nav − voted) NE
        self._done: set[str] = set()            # IMUs excluded, rangefinders acted on

    # --- the step --------------------------------------------------------------------------
    def step(self, t: float, samples: Sequence[Sample], outputs: Sequence[PerceptionOutput],
             params: Mapping[str, float], *, watchdog: Watchdog | None = None
             ) -> tuple[list[Command], list[Event]]:
        """Follow the inputs, act on this step's ``identified`` events, restore, and return
        the commands to send and the events of what was done. ``watchdog``: the link's, which
        says whether LOCAL_POSITION_NED (``nav1``) is fresh (None: no freshness checks)."""
        self._watchdog = watchdog
        commands: list[Command] = self._read_params(t, params)
        events: list[Event] = []
        for sample in samples:
            if isinstance(sample, NavSample):
                self._nav = sample
        fresh = self._nav_stale(t) is None
        for output in outputs:
            if fresh:
                self._note_offset(output)
            for event in output.events:
                if event.kind == "identified" and event.fault == "hardware":
                    events += self._identified(t, event)
                elif (event.kind == "restored" and self.episode is not None
                      and event.sensor == self.episode.sensor):
                    events += self._restore(t, event)
        commands += self._write_params(t, params, events)
        events += self._settle(t, params)
        commands += self._confirm_mixer(t, params, events)
        return commands, events

    def mixer(self, t: float, entry: MixingEntry | YawFreeEntry | None) -> list[Event]:
        """Have ArduPilot's mixer fly ``entry`` (the motor guard's, module docstring; None: the
        matrix as it is). The PARAM_SET goes out with the next :meth:`step`; the events of a
        refusal now, the ``recovered`` one once FTC_MIX_LD shows the entry."""
        if self._servo_map is None or entry is None or entry.failed == self._mix_failed:
            return []
        self._mix_failed = entry.failed
        mask = failure_mask(entry.failed, self._servo_map)
        motors = sorted(entry.failed)
        missing = [n for n in (LOADED_PARAM, MIX_PARAM) if n not in self._original]
        if missing:
            return [self._event(t, "refused", MIXER, None, None, (
                f"mixing entry for motors {motors} not sent: {self._unreported(missing[0])}: "
                "no ftc_mixer.lua answering, ArduPilot's own mixer flies on"),
                f"MIX {_motor_list(motors)}: no script", fault="motor")]
        self._writes = [w for w in self._writes if w.name != MIX_PARAM]   # the newer wins
        self._writes.append(self._write(MIXER, MIX_PARAM, float(mask)))
        self._changed.add(MIX_PARAM)
        self._mix = _MixerRequest(entry, mask, t)
        return []

    def target(self, position_ned: Sequence[float]) -> tuple[float, float, float]:
        """The position target for ArduPilot that puts the vehicle at ``position_ned`` (m)."""
        shift = self.correction()
        return (float(position_ned[0] + shift[0]), float(position_ned[1] + shift[1]),
                float(position_ned[2]))

    def correction(self) -> np.ndarray:
        """The current horizontal target correction (m, NE); zeros when not correcting."""
        episode = self.episode
        if episode is None or CORRECT not in episode.actions or not self._offsets:
            return np.zeros(2)
        return episode.weight * (self._offsets[-1][1] - episode.baseline)

    def blind(self, t: float) -> str | None:
        """Why the corrected targets cannot be trusted (module docstring), or None."""
        episode = self.episode
        if episode is None or CORRECT not in episode.actions:
            return None
        stale = self._nav_stale(t)
        if stale is not None:
            return f"ArduPilot's estimate (LOCAL_POSITION_NED) {stale} while correcting its targets"
        size = float(np.linalg.norm(self.correction()))
        if size > self.config.max_correction_m:
            return (f"ArduPilot's estimate is {size:.1f} m off ours (limit "
                    f"{self.config.max_correction_m:g} m): its targets cannot be corrected")
        return None

    def undo(self) -> list[ParamSet]:
        """PARAM_SETs putting back every parameter still changed, to their values at the
        start (:meth:`put_back` sends them until echoed)."""
        return [ParamSet(name, self._original[name], True) for name in sorted(self._changed)]

    def put_back(self, t: float, params: Mapping[str, float], *,
                 final: bool = False) -> tuple[list[Command], list[Event]]:
        """After the run's last step (the run loop calls it until :attr:`putting_back` is
        False, polling the link in between): the first call replaces whatever is still being
        set with :meth:`undo`'s PARAM_SETs, each then re-sent every :data:`UNDO_RETRY_S` until
        its echo shows the value, for :data:`UNDO_CONFIRM_S`; one never echoed is a
        ``refused`` event naming the parameter and the value ArduPilot was last seen to hold
        (it keeps it in its EEPROM: the operator must set it). ``final`` (the link closed, or
        the wall-clock bound passed): each one not yet echoed is sent once more and refused."""
        if not self._putting_back:
            self._putting_back = True
            self._mix = None
            attempts = round(UNDO_CONFIRM_S / UNDO_RETRY_S)
            self._writes = [_ParamWrite(PUT_BACK, c.name, c.value, UNDO_RETRY_S, attempts)
                            for c in self.undo()]
        events: list[Event] = []
        if not final:
            return self._write_params(t, params, events), events
        left = [w for w in self._writes if not _echoed(params.get(w.name), w.value)]
        self._changed.difference_update(w.name for w in self._writes if w not in left)
        self._writes = []
        return ([ParamSet(w.name, w.value, True) for w in left],
                [self._refusal(t, w, params) for w in left])

    @property
    def putting_back(self) -> bool:
        """Whether :meth:`put_back` still waits for an echo."""
        return self._putting_back and bool(self._writes)

    # --- inside ----------------------------------------------------------------------------
    def _read_params(self, t: float, params: Mapping[str, float]) -> list[Command]:
        """Ask for the actions' parameters and remember their values at the start."""
        out: list[Command] = []
        due = t - self._last_read_s >= self.config.retry_s
        for name in self._needed:
            if name in params and name not in self._original:
                why = param_refusal(params[name], *PARAM_RANGES[name], True)
                if why is None:
                    self._original[name] = params[name]
                else:                    # a hostile value: asked again, never put back
                    self._hostile[name] = why
            if (name not in self._original and due
                    and self._reads.get(name, 0) < self.config.max_attempts):
                self._reads[name] = self._reads.get(name, 0) + 1
                out.append(ParamRead(name))
        if out:
            self._last_read_s = t
        return out

    def _unreported(self, name: str) -> str:
        """Why ``name`` has no value read at the start: never reported, or not sanely."""
        reads = f"{self._reads.get(name, 0)} PARAM_REQUEST_READs"
        if name in self._hostile:
            return f"the autopilot reported {name} = {self._hostile[name]} ({reads})"
        return f"the autopilot never reported {name} ({reads})"

    def _nav_stale(self, t: float) -> str | None:
        """Why ArduPilot's estimate cannot be used at ``t`` — never received, or stale on the
        link's watchdog (``nav1``) — or None."""
        if self._nav is None:
            return "never received"
        dog = self._watchdog
        if dog is not None and dog.overdue([NAV_STREAM], t, unseen=True):
            return f"stale ({dog.describe(NAV_STREAM, t)})"
        return None

    def _note_offset(self, output: PerceptionOutput) -> None:
        """Keep nav − voted (NE) over the last baseline_s (called while nav is fresh)."""
        nav = self._nav
        assert nav is not None
        self._offsets.append((output.t, np.asarray(nav.position_ned[:2]) - output.pose[:2]))
        while self._offsets[0][0] < output.t - self.config.baseline_s:
            self._offsets.popleft()

    def _identified(self, t: float, event: Event) -> list[Event]:
        sensor = event.sensor
        if sensor in RECEIVERS and self.episode is None:
            return self._begin(t, event)
        if sensor in IMU_PARAMS and self.config.exclude_imu and sensor not in self._done:
            self._done.add(sensor)
            name, twin = IMU_PARAMS[sensor], "imu2" if sensor == "imu1" else "imu1"
            return [self._set(t, EXCLUDE, sensor, event.branch, {name: 0.0}, (
                f"ArduPilot told not to use {sensor}: PARAM_SET {name}=0 (EKF3 lanes take the "
                f"first usable IMU)"), f"{sensor.upper()} fault, EKF on {twin.upper()}")]
        if sensor == "lidar1" and self.config.height_source and sensor not in self._done:
            self._done.add(sensor)
            if self._original.get(HEIGHT_SOURCE) == RANGEFINDER:
                return [self._set(t, HEIGHT, sensor, event.branch, {HEIGHT_SOURCE: BARO}, (
                    f"EKF3's height source was {sensor}: PARAM_SET {HEIGHT_SOURCE}=1 "
                    "(barometer)"), "LIDAR1 fault, EKF height on baro")]
        return []

    def _set(self, t: float, action: str, sensor: str, branch: str | None,
             values: Mapping[str, float], detail: str, notice: str) -> Event:
        """``recovered`` and the PARAM_SETs of ``values``, or ``refused`` naming the first
        parameter the autopilot never reported (sanely)."""
        missing = [n for n in values if n not in self._original]
        if missing:
            return self._event(t, "refused", action, sensor, branch, (
                f"{action} not sent: {self._unreported(missing[0])}"),
                f"{sensor.upper()}: no {missing[0]}, not sent")
        self._writes += [self._write(action, n, v) for n, v in values.items()]
        self._changed.update(values)
        return self._event(t, "recovered", action, sensor, branch, detail, notice)

    def _begin(self, t: float, event: Event) -> list[Event]:
        sensor = event.sensor
        assert sensor is not None
        healthy = 1 - RECEIVERS[sensor]
        episode = self.episode = _Episode(sensor, event.branch)
        events = []
        if self.config.switch_receiver:
            switch = self._set(t, SWITCH, sensor, event.branch,
                               {"GPS_AUTO_SWITCH": 0.0, "GPS_PRIMARY": float(healthy)}, (
                f"ArduPilot moved off {sensor}: PARAM_SET GPS_AUTO_SWITCH=0 (use primary), "
                f"GPS_PRIMARY={healthy} (GPS{healthy + 1})"),
                f"{sensor.upper()} fault, on GPS{healthy + 1}")
            if switch.kind == "recovered":
                episode.actions.append(SWITCH)
            events.append(switch)
        when = self.config.correct_targets
        if self.steers_targets and (when in ("always", "until_settled") or (
                when == "when_not_switched" and SWITCH not in episode.actions)):
            if self._nav is None:
                events.append(self._event(t, "refused", CORRECT, sensor, event.branch,
                                          "targets not corrected: no LOCAL_POSITION_NED from "
                                          "the autopilot", "no LOCAL_POSITION_NED: targets as is"))
            else:
                offsets = [o for _, o in self._offsets]
                episode.baseline = (np.mean(offsets, axis=0) if offsets else np.zeros(2))
                episode.actions.append(CORRECT)
                events.append(self._event(t, "recovered", CORRECT, sensor, event.branch, (
                    "position targets shifted by ArduPilot's estimate (LOCAL_POSITION_NED) "
                    f"minus ours, baseline {np.round(episode.baseline, 3).tolist()} m NE"),
                    f"{sensor.upper()} fault: targets corrected"))
        return events

    def _restore(self, t: float, event: Event) -> list[Event]:
        """Perception took ``event.sensor`` back (it agrees with its twin and the DM again):
        so does ArduPilot — GPS_AUTO_SWITCH and GPS_PRIMARY back to the values read at the
        start, targets no longer corrected."""
        episode = self.episode
        assert episode is not None
        sensor, branch, events = episode.sensor, episode.branch, []
        if SWITCH in episode.actions:
            back = {n: self._original[n] for n in GPS_PARAMS}
            self._writes += [self._write(SWITCH, n, v) for n, v in back.items()]
            self._changed.difference_update(back)
            events.append(self._event(t, "restored", SWITCH, sensor, branch, (
                f"{sensor} healthy again (perception restored it): PARAM_SET GPS_AUTO_SWITCH="
                f"{back['GPS_AUTO_SWITCH']:g}, GPS_PRIMARY={back['GPS_PRIMARY']:g}"),
                f"{sensor.upper()} healthy, back on GPS{int(back['GPS_PRIMARY']) + 1}"))
        if CORRECT in episode.actions:
            step = np.round(self.correction(), 3).tolist()
            events.append(self._event(t, "restored", CORRECT, sensor, branch, (
                f"{sensor} healthy again: targets no longer corrected (last correction "
                f"{step} m NE)"), f"{sensor.upper()} healthy: targets as is"))
        self.episode = None
        return events

    def _settle(self, t: float, params: Mapping[str, float]) -> list[Event]:
        """``until_settled``: note when the switch's PARAM_SETs are all echoed (EKF3 resets
        its position onto the healthy receiver at its next GPS fusion), hold the correction
        ``settle_s`` more, fade it out over ``fade_s``, then a ``restored`` event."""
        episode = self.episode
        if (episode is None or self.config.correct_targets != "until_settled"
                or SWITCH not in episode.actions or CORRECT not in episode.actions):
            return []
        if episode.switched_s is None:
            healthy = float(1 - RECEIVERS[episode.sensor])
            if (any(w.action == SWITCH for w in self._writes)
                    or params.get("GPS_PRIMARY") != healthy):   # pending, or refused
                return []
            episode.switched_s = t
        since = t - episode.switched_s - self.config.settle_s
        episode.weight = (1.0 if since <= 0.0 else 0.0 if since >= self.config.fade_s
                          else 1.0 - since / self.config.fade_s)
        if episode.weight > 0.0:
            return []
        episode.actions.remove(CORRECT)
        return [self._event(t, "restored", CORRECT, episode.sensor, episode.branch, (
            f"ArduPilot on the healthy receiver {t - episode.switched_s:.2f} s since the "
            "switch was echoed: targets no longer corrected"),
            f"{episode.sensor.upper()}: EKF settled, targets as is")]

    def _write(self, action: str, name: str, value: float) -> _ParamWrite:
        """A PARAM_SET of ``action`` in flight: ``retry_s``, ``max_attempts`` of the config."""
        return _ParamWrite(action, name, value, self.config.retry_s, self.config.max_attempts)

    def _write_params(self, t: float, params: Mapping[str, float],
                      events: list[Event]) -> list[Command]:
        """The one PARAM_SET driver (in flight and :meth:`put_back`): re-send each pending
        write every ``retry_s`` of its own until echoed; after its ``max_attempts``,
        ``refused``."""
        out: list[Command] = []
        pending = []
        for write in self._writes:
            if write.attempts and _echoed(params.get(write.name), write.value):
                if write.action == PUT_BACK:
                    self._changed.discard(write.name)
                continue
            if t >= write.due_s:
                if write.attempts >= write.max_attempts:
                    events.append(self._refusal(t, write, params))
                    continue
                write.due_s = (t if write.attempts == 0 else write.due_s) + write.retry_s
                write.attempts += 1
                out.append(ParamSet(write.name, write.value, True))
            pending.append(write)
        self._writes = pending
        return out

    def _refusal(self, t: float, write: _ParamWrite, params: Mapping[str, float]) -> Event:
        """The ``refused`` event of a PARAM_SET never echoed."""
        if write.action != PUT_BACK:
            return self._event(t, "refused", write.action, None, None, (
                f"PARAM_SET {write.name}={write.value:g}: no PARAM_VALUE echo after "
                f"{write.attempts} attempts"), f"{write.name} not set")
        seen = params.get(write.name)
        return self._event(t, "refused", PUT_BACK, None, None, (
            f"{write.name} not put back to {write.value:g}: no echo in {UNDO_CONFIRM_S:g} s "
            f"(last seen {'never' if seen is None else f'{seen:g}'}); ArduPilot keeps it in "
            "its EEPROM: set it by hand"), f"{write.name} not put back", parameter=write.name)

    def _confirm_mixer(self, t: float, params: Mapping[str, float],
                       events: list[Event]) -> list[Command]:
        """Read FTC_MIX_LD every confirm_s once FTC_MIX is echoed: ``recovered`` when it shows
        the mask, ``refused`` after confirm_timeout_s."""
        request = self._mix
        if request is None or any(w.name == MIX_PARAM for w in self._writes):
            return []
        if params.get(MIX_PARAM) != request.mask:   # its PARAM_SET was refused (no echo)
            self._mix = None
            return []
        motors = sorted(request.entry.failed)
        if params.get(LOADED_PARAM) == request.mask:
            self._mix = None
            events.append(self._mixer_event(t, "recovered", request, (
                f"ArduPilot's mixer on the {_described(request.entry)} for failed motors "
                f"{motors} (SERVO {self._servos(motors)}): PARAM_SET {MIX_PARAM}="
                f"0x{request.mask:02X}, {LOADED_PARAM} echoed it {t - request.since:.2f} s "
                "after the request"),
                "yaw-free" if isinstance(request.entry, YawFreeEntry) else "loaded"))
            return []
        if t - request.since > self.config.confirm_timeout_s:
            self._mix = None
            events.append(self._mixer_event(t, "refused", request, (
                f"{LOADED_PARAM} still {params.get(LOADED_PARAM)} "
                f"{self.config.confirm_timeout_s:g} s after PARAM_SET {MIX_PARAM}="
                f"0x{request.mask:02X}: the script did not load the entry for motors {motors}"),
                "not loaded"))
            return []
        if t - request.last_read_s < self.config.confirm_s:
            return []
        request.last_read_s = t
        return [ParamRead(LOADED_PARAM)]

    def _mixer_event(self, t: float, kind: str, request: _MixerRequest, detail: str,
                     outcome: str) -> Event:
        """The ``recovered`` / ``refused`` event of a mixer request: ``detail``, the notice
        ``MIX off 1,8 <outcome>``, and the request's mask, our motors and their ArduPilot
        outputs in ``extra``."""
        motors = sorted(request.entry.failed)
        return self._event(t, kind, MIXER, None, None, detail,
                           f"MIX {_motor_list(motors)} {outcome}", fault="motor",
                           mask=request.mask, motors=motors, servos=self._servos(motors))

    def _servos(self, motors: Sequence[int]) -> list[int]:
        """ArduPilot's SERVOn outputs of our motors (1-based)."""
        assert self._servo_map is not None
        return [self._servo_map.channels[m - 1] for m in motors]

    @staticmethod
    def _event(t: float, kind: str, action: str, sensor: str | None, branch: str | None,
               detail: str, notice: str, fault: str = "hardware", **extra) -> Event:
        return Event(round(t, 4), kind, branch=branch, fault=fault, sensor=sensor,
                     detail=detail, extra={"action": action, "mechanism": MECHANISM[action],
                                           "notice": notice, **extra})


def _echoed(seen: float | None, value: float) -> bool:
    """Whether a PARAM_VALUE ``seen`` shows ``value`` (float32 on the wire)."""
    return seen is not None and math.isclose(seen, value, rel_tol=1e-6, abs_tol=1e-6)


def _described(entry: MixingEntry | YawFreeEntry) -> str:
    """What a mixer entry is, for its ``recovered`` event."""
    if isinstance(entry, YawFreeEntry):
        return (f"yaw-free entry (yaw given up: thrust, roll and pitch only, residual yaw "
                f"torque {entry.yaw_torque_nm:+.3f} N·m)")
    return (f"table entry (class {entry.symmetry_class}, "
            f"{'controllable' if entry.controllable else 'not controllable in every axis'})")


def _motor_list(motors: Sequence[int]) -> str:
    """``off 1,8``: our failed motors for a notice."""
    return "off " + ",".join(map(str, motors))
