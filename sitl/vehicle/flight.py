"""The simulated ArduCopter's flight logic: modes, arming, take-off, landing, GUIDED targets and
the GCS failsafe. MAVLink-free: the protocol layer (:mod:`.vehicle`) decodes messages into the
calls of :class:`Copter` and turns its results into COMMAND_ACKs and STATUSTEXTs.

ArduCopter behaviour followed (ArduCopter 4.5–4.7: ``mode.cpp`` set_mode, ``mode_guided.cpp``,
``mode_land.cpp``, ``mode_rtl.cpp``, ``AP_Arming_Copter.cpp``, ``events.cpp`` /
``failsafe_gcs_check``, ``GCS_Mavlink.cpp`` SET_ATTITUDE_TARGET handling):

* modes by ArduCopter's custom-mode numbers; GUIDED, LOITER, RTL and BRAKE need a position
  estimate (here: GPS1 delivering a 3D fix), the others do not; arming is refused in RTL and
  LAND ("Mode not armable") and without a position in a position mode, unless forced;
* NAV_TAKEOFF only in GUIDED, armed and landed; it climbs at WPNAV_SPEED_UP to the altitude;
* GUIDED attitude targets (SET_ATTITUDE_TARGET): thrust is a climb rate (0.5 = hold,
  1 = WPNAV_SPEED_UP up, 0 = WPNAV_SPEED_DN down) unless GUID_OPTIONS bit 3 makes it the
  normalised thrust; after GUID_TIMEOUT s without a new target the vehicle levels, stops
  rotating and holds its height; position/velocity targets drive the position controller;
* LAND descends at LAND_SPEED and disarms on touchdown; RTL climbs to RTL_ALT, returns home and
  lands; LOITER and BRAKE hold position; ALT_HOLD levels and holds height; STABILIZE levels with
  the (absent) pilot throttle at zero;
* disarmed on the ground after DISARM_DELAY s at idle in the other modes;
* GCS failsafe: with FS_GCS_ENABLE set, once a heartbeat from SYSID_MYGCS has been seen and
  none for FS_GCS_TIMEOUT s while armed: 1 → RTL, 5 → LAND, 7 → BRAKE, others → RTL.

The controllers see the simulator's truth (see :mod:`.autopilot`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from companion.model.frames import euler_from_quat, quat_from_euler
from companion.samples import GpsSample
from sitl.physics.state import TruthState
from sitl.vehicle.autopilot import Autopilot
from sitl.vehicle.params import ParamStore

#: ArduCopter custom mode numbers (ArduCopter/mode.h Mode::Number) of the modes we fly.
MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
         "BRAKE": 17, "GUIDED_NOGPS": 20}
MODE_NAMES = {number: name for name, number in MODES.items()}
_NEEDS_POSITION = frozenset({MODES["GUIDED"], MODES["LOITER"], MODES["RTL"], MODES["BRAKE"]})
_NOT_ARMABLE = frozenset({MODES["RTL"], MODES["LAND"]})
#: the modes ArduCopter's GCS_MAVLINK::base_mode flags as MAV_MODE_FLAG_GUIDED_ENABLED
GUIDED_FLAG_MODES = frozenset({MODES["GUIDED"], MODES["LOITER"], MODES["RTL"], MODES["BRAKE"]})

GUID_OPTION_THRUST = 1 << 3       # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust
FORCE_MAGIC = 21196               # MAV_CMD_COMPONENT_ARM_DISARM param2 forcing (dis)arm
GPS_FIX_TIMEOUT_S = 1.0           # a GPS silent for longer has lost its fix
LANDED_SPEED_M_S = 0.3            # land detector: on the ground and slower than this

_FS_GCS_ACTIONS = {1: "RTL", 5: "LAND", 7: "BRAKE"}


@dataclass
class AttitudeTarget:
    """The last GUIDED attitude target: quaternion, optional body rates (rad/s), and either a
    climb rate (m/s, up) or a normalised thrust; ``t`` is when it arrived (s)."""

    t: float
    quaternion: tuple[float, float, float, float] | None
    body_rates: tuple[float, float, float] | None
    climb_rate: float | None
    thrust: float | None


class Copter:
    """Flight modes and state of the simulated ArduCopter (see the module docstring)."""

    def __init__(self, autopilot: Autopilot, params: ParamStore) -> None:
        self.autopilot = autopilot
        self.params = params
        self.mode = MODES["STABILIZE"]
        self.armed = False
        self.messages: list[tuple[int, str]] = []   # (MAV_SEVERITY, text) for STATUSTEXT
        self._t = 0.0
        self._truth: TruthState | None = None
        self._last_gps_fix = -math.inf
        self._guided = "hold"                 # hold, takeoff, position, velocity, attitude
        self._attitude: AttitudeTarget | None = None
        self._target_t = -math.inf            # last GUIDED position / velocity target, s
        self._rtl_stage = ""
        self._target_alt = 0.0                # take-off or RTL climb altitude, m above home
        self._idle_since: float | None = None
        self._gcs_seen_at: float | None = None
        self.gcs_failsafe = False

    # --- inputs -----------------------------------------------------------------------------
    def observe(self, t: float, truth: TruthState, samples: Sequence[object]) -> None:
        """The world after a step: its time (s), truth and the samples it delivered."""
        self._t, self._truth = t, truth
        for sample in samples:
            if isinstance(sample, GpsSample) and sample.instance == 0 and sample.fix_type >= 3:
                self._last_gps_fix = t

    def gcs_heartbeat(self, system_id: int) -> None:
        """A HEARTBEAT from ``system_id``: the GCS's (SYSID_MYGCS) feeds the failsafe."""
        if system_id != int(self.params.get("SYSID_MYGCS")):
            return
        self._gcs_seen_at = self._t
        if self.gcs_failsafe:
            self.gcs_failsafe = False
            self._say(6, "GCS Failsafe Cleared")

    # --- state ------------------------------------------------------------------------------
    @property
    def has_position(self) -> bool:
        """Whether the vehicle has a position estimate (GPS1 3D fix within the last second)."""
        return self._t - self._last_gps_fix <= GPS_FIX_TIMEOUT_S

    @property
    def landed(self) -> bool:
        truth = self._truth
        if truth is None:
            return True
        speed = math.sqrt(sum(v * v for v in truth.velocity_ned))
        return truth.on_ground and speed < LANDED_SPEED_M_S

    @property
    def mode_name(self) -> str:
        return MODE_NAMES[self.mode]

    def _say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text))

    # --- commands ---------------------------------------------------------------------------
    def set_mode(self, mode: int) -> bool:
        """Change to ArduCopter custom mode ``mode``; False (with a STATUSTEXT) if refused."""
        if mode not in MODE_NAMES:
            self._say(3, f"Mode change to {mode} failed: unknown mode")
            return False
        if mode in _NEEDS_POSITION and not self.has_position:
            self._say(3, f"Mode change to {MODE_NAMES[mode]} failed: requires position")
            return False
        self.mode = mode
        self._enter_mode()
        return True

    def _enter_mode(self) -> None:
        truth = self._truth
        if truth is not None and self.armed:
            self.autopilot.reset(truth, self.autopilot.pos.throttle)
        self._guided = "hold"
        self._attitude = None
        self._rtl_stage = "climb"
        if self.mode == MODES["LAND"]:
            self.autopilot.pos.land()

    def arm(self, force: bool = False) -> bool:
        """Arm; refused with the ArduPilot-style reason unless ``force`` (param2 = 21196)."""
        if self.armed:
            return True
        if not force and int(self.params.get("ARMING_CHECK")) != 0:
            reason = self._arming_failure()
            if reason is not None:
                self._say(2, reason)
                return False
        self.armed = True
        self._idle_since = None
        if self._truth is not None:
            self.autopilot.reset(self._truth, 0.0)
        self._guided = "hold"
        return True

    def _arming_failure(self) -> str | None:
        if self.mode in _NOT_ARMABLE:
            return "Arm: Mode not armable"
        if self.mode in _NEEDS_POSITION and not self.has_position:
            return "PreArm: Need Position Estimate"
        if self._last_gps_fix == -math.inf:
            return "PreArm: GPS 1: Bad fix"
        return None

    def disarm(self, force: bool = False) -> bool:
        """Disarm; refused in flight unless ``force``."""
        if not self.armed:
            return True
        if not force and not self.landed:
            self._say(2, "Disarm: vehicle is flying")
            return False
        self.armed = False
        self._say(6, "Disarming motors")
        return True

    def takeoff(self, altitude_m: float) -> bool:
        """NAV_TAKEOFF to ``altitude_m`` above home: GUIDED, armed and landed only."""
        if (self.mode != MODES["GUIDED"] or not self.armed or not self.landed
                or not math.isfinite(altitude_m) or altitude_m <= 0.0):
            return False
        self.autopilot.reset(self._truth, 0.0)
        self.autopilot.pos.takeoff(altitude_m)
        self._target_alt = altitude_m
        self._guided = "takeoff"
        return True

    def land(self) -> bool:
        """NAV_LAND: switch to LAND."""
        return self.set_mode(MODES["LAND"])

    def set_attitude_target(self, target: AttitudeTarget) -> bool:
        """A GUIDED / GUIDED_NOGPS attitude target (already validated); False outside them."""
        if self.mode not in (MODES["GUIDED"], MODES["GUIDED_NOGPS"]) or not self.armed:
            return False
        self._attitude = target
        self._guided = "attitude"
        return True

    @property
    def thrust_is_thrust(self) -> bool:
        """GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate."""
        return bool(int(self.params.get("GUID_OPTIONS")) & GUID_OPTION_THRUST)

    def climb_rate_of(self, thrust: float) -> float:
        """SET_ATTITUDE_TARGET thrust in [0, 1] read as a climb rate (m/s, up positive)."""
        thrust = min(1.0, max(0.0, thrust))
        if thrust >= 0.5:
            return (thrust - 0.5) * 2.0 * self.params.get("WPNAV_SPEED_UP") / 100.0
        return (thrust - 0.5) * 2.0 * self.params.get("WPNAV_SPEED_DN") / 100.0

    def set_position_target(self, position_ned: Sequence[float] | None,
                            velocity_ned: Sequence[float] | None, yaw: float | None,
                            acceleration_ned: Sequence[float] | None = None) -> bool:
        """A GUIDED position and/or velocity target (NED m, m/s; yaw rad or None) with an
        optional acceleration (m/s², kinematic: :mod:`sitl.vehicle.position_control`)."""
        if self.mode != MODES["GUIDED"] or not self.armed or self._guided == "takeoff":
            return False
        pos = self.autopilot.pos
        accel = acceleration_ned or (0.0, 0.0, 0.0)
        if position_ned is not None:
            pos.set_position_target(position_ned, velocity_ned or (0.0, 0.0, 0.0), yaw, accel)
            self._guided = "position"
        elif velocity_ned is not None:
            pos.set_velocity_target(velocity_ned, yaw, accel)
            self._guided = "velocity"
        else:
            return False
        self._target_t = self._t
        return True

    # --- the loop ---------------------------------------------------------------------------
    def step(self, dt: float) -> tuple[float, ...]:
        """Run the flight mode and the 400 Hz loop for ``dt`` s; the motor PWM (our order)."""
        truth = self._truth
        assert truth is not None, "observe() the world before stepping"
        self._check_gcs_failsafe()
        if not self.armed:
            return self.autopilot.disarmed_pwm()
        if self._disarm_when_idle(dt):
            return self.autopilot.disarmed_pwm()
        pwm = self._run_mode(truth, dt)
        return pwm

    def _run_mode(self, truth: TruthState, dt: float) -> tuple[float, ...]:
        ap = self.autopilot
        mode = self.mode
        if mode == MODES["LAND"] or (mode == MODES["RTL"] and self._rtl(truth)):
            if self.landed and ap.pos.throttle <= 0.05:
                self.disarm(force=True)
                return ap.disarmed_pwm()
            return ap.step(dt, truth)
        if mode in (MODES["GUIDED"], MODES["GUIDED_NOGPS"]) and self._guided == "attitude":
            return self._attitude_control(truth, dt)
        if mode in (MODES["STABILIZE"], MODES["GUIDED_NOGPS"]):
            yaw = euler_from_quat(truth.quaternion)[2]
            ap.att.set_euler_target(0.0, 0.0, yaw)
            ap.att.set_throttle(0.0, ap.pos.hover_throttle)
            return ap.step(dt, truth, position_control=False)
        if mode == MODES["ALT_HOLD"]:
            ap.pos.set_climb_rate_target(0.0, 0.0, 0.0, ap.pos.yaw_target)
        if self._on_ground_idle(mode):
            ap.reset(truth, 0.0)
            ap.att.set_throttle(0.0, ap.pos.hover_throttle)
            return ap.step(dt, truth, position_control=False)
        if self._guided == "takeoff" and -truth.position_ned[2] >= self._target_alt - 0.1:
            self._guided = "position"   # take-off complete: hold the reached position
        if (mode == MODES["GUIDED"] and self._guided in ("position", "velocity")
                and self._t - self._target_t > self.params.get("GUID_TIMEOUT")):
            ap.pos.stop_target_motion()   # mode_guided.cpp: no target for GUID_TIMEOUT s
        return ap.step(dt, truth)

    def _on_ground_idle(self, mode: int) -> bool:
        """Armed on the ground with nothing asking to climb: motors at ground idle."""
        return self.landed and not (mode == MODES["GUIDED"] and self._guided in ("takeoff",
                                                                                 "position",
                                                                                 "velocity"))

    def _attitude_control(self, truth: TruthState, dt: float) -> tuple[float, ...]:
        ap = self.autopilot
        target = self._attitude
        assert target is not None
        if self._t - target.t > self.params.get("GUID_TIMEOUT"):
            # mode_guided.cpp angle_control_run: timed out → level, zero yaw rate, zero climb.
            yaw = euler_from_quat(truth.quaternion)[2]
            target = AttitudeTarget(target.t, quat_from_euler(0.0, 0.0, yaw), None, 0.0, None)
        if target.thrust is not None:
            if target.quaternion is None:
                ap.att.set_rate_target(target.body_rates or (0.0, 0.0, 0.0))
            else:
                ap.att.set_attitude_target(target.quaternion, target.body_rates or (0.0, 0.0, 0.0))
            ap.att.set_throttle(target.thrust, ap.pos.hover_throttle)
            return ap.step(dt, truth, position_control=False)
        roll, pitch, yaw = euler_from_quat(target.quaternion or truth.quaternion)
        ap.pos.set_climb_rate_target(target.climb_rate or 0.0, roll, pitch, yaw)
        return ap.step(dt, truth)

    def _rtl(self, truth: TruthState) -> bool:
        """Advance RTL's climb → return stages; True once it is landing."""
        pos = self.autopilot.pos
        altitude = -truth.position_ned[2]
        rtl_alt = self.params.get("RTL_ALT") / 100.0
        if self._rtl_stage == "climb":
            self._target_alt = max(altitude, rtl_alt)
            pos.set_position_target((truth.position_ned[0], truth.position_ned[1],
                                     -self._target_alt))
            self._rtl_stage = "climbing"
        elif self._rtl_stage == "climbing" and altitude >= self._target_alt - 0.2:
            pos.set_position_target((0.0, 0.0, -self._target_alt))
            self._rtl_stage = "return"
        elif self._rtl_stage == "return" and math.hypot(*truth.position_ned[:2]) < 0.5:
            pos.land()
            self._rtl_stage = "land"
        return self._rtl_stage == "land"

    def _disarm_when_idle(self, dt: float) -> bool:
        """DISARM_DELAY: disarm after that long landed at idle (not in LAND/RTL, which disarm
        on touchdown)."""
        delay = self.params.get("DISARM_DELAY")
        idle = self.landed and self.mode not in (MODES["LAND"], MODES["RTL"]) and \
            self._guided not in ("takeoff", "position", "velocity", "attitude")
        if not idle or delay <= 0:
            self._idle_since = None
            return False
        if self._idle_since is None:
            self._idle_since = self._t
        if self._t - self._idle_since >= delay:
            self.disarm(force=True)
            return True
        return False

    def _check_gcs_failsafe(self) -> None:
        action = int(self.params.get("FS_GCS_ENABLE"))
        if (action == 0 or self.gcs_failsafe or not self.armed or self._gcs_seen_at is None
                or self._t - self._gcs_seen_at <= self.params.get("FS_GCS_TIMEOUT")):
            return
        self.gcs_failsafe = True
        self._say(2, "GCS Failsafe")
        mode = _FS_GCS_ACTIONS.get(action, "RTL")
        if self.landed:
            self.disarm(force=True)
        elif not self.set_mode(MODES[mode]):
            self.set_mode(MODES["LAND"])
