"""What the companion's identifications make ArduPilot do: recovery actions on the autopilot.

Perception's own recovery (:mod:`companion.estimation.recovery`) repairs the companion's
estimate; the aircraft does not benefit when ArduPilot steers on its own EKF3 estimate. This
module owns :class:`AutopilotRecovery`, which turns identified sensor faults into actions on
the autopilot through ArduPilot's own mechanisms (``configs/recovery/default.toml``,
:class:`AutopilotRecoveryConfig`). Every parameter an action needs is read (PARAM_REQUEST_READ,
every ``retry_s``, ``max_attempts`` times) when the recovery starts, so that it can be put back;
an autopilot that never reported it (another firmware, an aircraft set up otherwise) gets no
PARAM_SET: the action is **refused** with a ``refused`` event, never sent blind. Each PARAM_SET
is re-sent every ``retry_s`` until its PARAM_VALUE echo shows it (no echo after
``max_attempts``: ``refused``). ArduPilot stores every PARAM_SET in its EEPROM, so whatever is
still changed when the run ends is set back (:meth:`AutopilotRecovery.undo`).

**GPS receiver** (``identified`` hardware, ``gps1``/``gps2``):

* ``switch_receiver`` — AP_GPS's selection: ``GPS_AUTO_SWITCH`` 0 ("use primary") and
  ``GPS_PRIMARY`` = the healthy receiver (0-based), so that EKF3 fuses the healthy one.
* ``correct_targets`` (``never``, ``when_not_switched`` — the default: only when the switch
  was refused or is off — or ``always``) — for the controllers that give ArduPilot positions
  (``ardupilot``, ``ardupilot_ff``): ArduCopter's position controller flies the target against
  its own estimate, and EKF3 takes a receiver's glitch whole (a 3 m SIM_GPS1_GLTCH moved it
  3.06 m with no message, ``tests/ardupilot``). While the fault lasts every position target is
  shifted by how far ArduPilot's estimate (LOCAL_POSITION_NED,
  :class:`~companion.samples.NavSample`) has moved from the voted one since before the fault::

      target_NE = reference_NE + (nav_NE − voted_NE) − baseline_NE

  horizontal only (ArduPilot's altitude source is the barometer, EK3_SRC1_POSZ = 1: a GPS fault
  does not move it); ``baseline`` is the mean of ``nav − voted`` over the ``baseline_s`` before
  the identification — the two estimators' ordinary disagreement, which must not become a step
  of the target. No NavSample ever received: ``refused``. While it corrects, a NavSample older
  than ``nav_timeout_s`` or a correction larger than ``max_correction_m`` makes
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
receiver — hence the default.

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
``confirm_timeout_s``, ``refused``. Not restored in flight (a failed motor does not come back);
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
from companion.control.mixing import MixingEntry
from companion.estimation.perception import PerceptionOutput
from companion.events import Event
from companion.link.commands import Command, ParamRead, ParamSet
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
SWITCH, CORRECT, EXCLUDE, HEIGHT, MIXER = ("switch_receiver", "correct_targets", "exclude_imu",
                                           "height_source", "switch_mixer")
#: when ``correct_targets`` applies
CORRECT_WHEN = ("never", "when_not_switched", "always")
MECHANISM = {SWITCH: "PARAM_SET GPS_AUTO_SWITCH, GPS_PRIMARY",
             CORRECT: "SET_POSITION_TARGET_LOCAL_NED corrected by LOCAL_POSITION_NED",
             EXCLUDE: "PARAM_SET INS_USE / INS_USE2",
             HEIGHT: "PARAM_SET EK3_SRC1_POSZ",
             MIXER: f"PARAM_SET {MIX_PARAM}, ftc_mixer.lua loads the entry, {LOADED_PARAM} "
                    "echoes it"}


@dataclass(frozen=True)
class AutopilotRecoveryConfig:
    """``configs/recovery/NAME.toml`` (module docstring; s, m)."""

    switch_receiver: bool = True
    correct_targets: str = "when_not_switched"     # one of CORRECT_WHEN
    baseline_s: float = 2.0
    max_correction_m: float = 10.0
    nav_timeout_s: float = 0.5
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
        nav_timeout_s=pos.number("nav_timeout_s", 0.05, 5.0),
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
    """A PARAM_SET of ``action`` re-sent until its echo shows ``value``."""

    action: str
    name: str
    value: float
    attempts: int = 0
    last_s: float = -math.inf


@dataclass
class _MixerRequest:
    """An entry sent as FTC_MIX = ``mask`` at ``since`` (s), awaiting FTC_MIX_LD = ``mask``."""

    entry: MixingEntry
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
        self._changed: set[str] = set()         # parameters set and not yet set back
        self._reads: dict[str, int] = {}
        self._last_read_s = -math.inf
        self._writes: list[_ParamWrite] = []
        self._nav: NavSample | None = None
        self._nav_t = -math.inf          # when it was received (the caller's clock)
        self._offsets: deque[tuple[float, np.ndarray]] = deque()   # (t, nav − voted) NE
        self._done: set[str] = set()            # IMUs excluded, rangefinders acted on

    # --- the step --------------------------------------------------------------------------
    def step(self, t: float, samples: Sequence[Sample], outputs: Sequence[PerceptionOutput],
             params: Mapping[str, float]) -> tuple[list[Command], list[Event]]:
        """Follow the inputs, act on this step's ``identified`` events, restore, and return
        the commands to send and the events of what was done."""
        commands: list[Command] = self._read_params(t, params)
        events: list[Event] = []
        for sample in samples:
            if isinstance(sample, NavSample):
                self._nav, self._nav_t = sample, t
        for output in outputs:
            self._note_offset(output)
            for event in output.events:
                if event.kind == "identified" and event.fault == "hardware":
                    events += self._identified(t, event)
                elif (event.kind == "restored" and self.episode is not None
                      and event.sensor == self.episode.sensor):
                    events += self._restore(t, event)
        commands += self._write_params(t, params, events)
        commands += self._confirm_mixer(t, params, events)
        return commands, events

    def mixer(self, t: float, entry: MixingEntry | None) -> list[Event]:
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
                f"mixing entry for motors {motors} not sent: the autopilot never reported "
                f"{missing[0]} ({self._reads.get(missing[0], 0)} PARAM_REQUEST_READs): no "
                "ftc_mixer.lua answering, ArduPilot's own mixer flies on"),
                f"MIX {_motor_list(motors)}: no script", fault="motor")]
        self._writes = [w for w in self._writes if w.name != MIX_PARAM]   # the newer wins
        self._writes.append(_ParamWrite(MIXER, MIX_PARAM, float(mask)))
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
        return self._offsets[-1][1] - episode.baseline

    def blind(self, t: float) -> str | None:
        """Why the corrected targets cannot be trusted (module docstring), or None."""
        episode = self.episode
        if episode is None or CORRECT not in episode.actions:
            return None
        if self._nav is None or t - self._nav_t > self.config.nav_timeout_s:
            age = "never" if self._nav is None else f"{t - self._nav_t:.2f} s ago"
            return (f"ArduPilot's estimate (LOCAL_POSITION_NED) last received {age} "
                    f"(limit {self.config.nav_timeout_s:g} s) while correcting its targets")
        size = float(np.linalg.norm(self.correction()))
        if size > self.config.max_correction_m:
            return (f"ArduPilot's estimate is {size:.1f} m off ours (limit "
                    f"{self.config.max_correction_m:g} m): its targets cannot be corrected")
        return None

    def undo(self) -> list[Command]:
        """PARAM_SETs putting back every parameter still changed, to their values at the
        start (the run loop re-sends each until ArduPilot echoes it:
        ``companion/app/session.py`` ``_put_back``)."""
        return [ParamSet(name, self._original[name], True) for name in sorted(self._changed)]

    # --- inside ----------------------------------------------------------------------------
    def _read_params(self, t: float, params: Mapping[str, float]) -> list[Command]:
        """Ask for the actions' parameters and remember their values at the start."""
        out: list[Command] = []
        due = t - self._last_read_s >= self.config.retry_s
        for name in self._needed:
            if name in params:
                self._original.setdefault(name, params[name])
            elif due and self._reads.get(name, 0) < self.config.max_attempts:
                self._reads[name] = self._reads.get(name, 0) + 1
                out.append(ParamRead(name))
        if out:
            self._last_read_s = t
        return out

    def _note_offset(self, output: PerceptionOutput) -> None:
        """Keep nav − voted (NE) over the last baseline_s, while the nav sample is fresh."""
        nav = self._nav
        if nav is None or output.t - self._nav_t > self.config.nav_timeout_s:
            return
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
        parameter the autopilot never reported."""
        missing = [n for n in values if n not in self._original]
        if missing:
            return self._event(t, "refused", action, sensor, branch, (
                f"{action} not sent: the autopilot never reported {missing[0]} "
                f"({self._reads.get(missing[0], 0)} PARAM_REQUEST_READs)"),
                f"{sensor.upper()}: no {missing[0]}, not sent")
        self._writes += [_ParamWrite(action, n, v) for n, v in values.items()]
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
        if self.steers_targets and (when == "always" or (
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
            self._writes += [_ParamWrite(SWITCH, n, v) for n, v in back.items()]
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

    def _write_params(self, t: float, params: Mapping[str, float],
                      events: list[Event]) -> list[Command]:
        """Re-send each pending PARAM_SET until echoed; give up (refused) after max_attempts."""
        out: list[Command] = []
        pending = []
        for write in self._writes:
            if write.attempts and params.get(write.name) == write.value:
                continue
            if t - write.last_s >= self.config.retry_s:
                if write.attempts >= self.config.max_attempts:
                    events.append(self._event(t, "refused", write.action, None, None, (
                        f"PARAM_SET {write.name}={write.value:g}: no PARAM_VALUE echo after "
                        f"{write.attempts} attempts"), f"{write.name} not set"))
                    continue
                write.attempts += 1
                write.last_s = t
                out.append(ParamSet(write.name, write.value, True))
            pending.append(write)
        self._writes = pending
        return out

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
        assert self._servo_map is not None
        motors = sorted(request.entry.failed)
        servos = [self._servo_map.channels[m - 1] for m in motors]
        if params.get(LOADED_PARAM) == request.mask:
            self._mix = None
            entry = request.entry
            events.append(self._event(t, "recovered", MIXER, None, None, (
                f"ArduPilot's mixer on the table entry for failed motors {motors} (SERVO "
                f"{servos}, class {entry.symmetry_class}, "
                f"{'controllable' if entry.controllable else 'not controllable in every axis'}"
                f"): PARAM_SET {MIX_PARAM}=0x{request.mask:02X}, {LOADED_PARAM} echoed it "
                f"{t - request.since:.2f} s after the request"),
                f"MIX {_motor_list(motors)} loaded", fault="motor",
                mask=request.mask, motors=motors, servos=servos))
            return []
        if t - request.since > self.config.confirm_timeout_s:
            self._mix = None
            events.append(self._event(t, "refused", MIXER, None, None, (
                f"{LOADED_PARAM} still {params.get(LOADED_PARAM)} "
                f"{self.config.confirm_timeout_s:g} s after PARAM_SET {MIX_PARAM}="
                f"0x{request.mask:02X}: the script did not load the entry for motors {motors}"),
                f"MIX {_motor_list(motors)} not loaded", fault="motor",
                mask=request.mask, motors=motors, servos=servos))
            return []
        if t - request.last_read_s < self.config.confirm_s:
            return []
        request.last_read_s = t
        return [ParamRead(LOADED_PARAM)]

    @staticmethod
    def _event(t: float, kind: str, action: str, sensor: str | None, branch: str | None,
               detail: str, notice: str, fault: str = "hardware", **extra) -> Event:
        return Event(round(t, 4), kind, branch=branch, fault=fault, sensor=sensor,
                     detail=detail, extra={"action": action, "mechanism": MECHANISM[action],
                                           "notice": notice, **extra})


def _motor_list(motors: Sequence[int]) -> str:
    """``off 1,8``: our failed motors for a notice."""
    return "off " + ",".join(map(str, motors))
