"""The simulated ArduCopter behind MAVLink: identity, commands, parameters, streams, signing.

:class:`SimVehicle` is what ``ftc sitl`` and the lockstep link put on the wire. It owns the
MAVLink protocol of an ArduCopter 4.5–4.7 as a companion computer or a ground station sees it
and delegates the rest: flight logic to :class:`~sitl.vehicle.flight.Copter`, the parameter
table to :class:`~sitl.vehicle.params.ParamStore`, stream rates to one
:class:`~sitl.vehicle.streams.StreamScheduler` per channel (kept across reconnects, as
ArduPilot keeps a serial port's rates), message contents to
:class:`~sitl.vehicle.telemetry.Telemetry`, SIM_* fault parameters to
:class:`~sitl.vehicle.sim_faults.SimFaults`.

Checked against ArduPilot (ArduCopter/GCS_Mavlink.cpp, libraries/GCS_MAVLink/GCS_Common.cpp):

* HEARTBEAT at 1 Hz: MAV_TYPE_QUADROTOR or MAV_TYPE_OCTOROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA,
  base_mode = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED, plus
  GUIDED_ENABLED in the guided-type modes and SAFETY_ARMED when armed
  (``GCS_MAVLINK_Copter::base_mode``); system_status STANDBY disarmed, ACTIVE armed, CRITICAL in
  a failsafe;
* COMMAND_LONG / COMMAND_INT answered with COMMAND_ACK: ACCEPTED, FAILED when refused (arming
  checks, take-off outside GUIDED), UNSUPPORTED for commands we do not implement;
  DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1; SET_MODE is acknowledged with
  ``command = 11`` (the message id), as ``handle_set_mode`` does;
* REQUEST_MESSAGE sends the message once (FAILED for one we cannot build),
  REQUEST_AUTOPILOT_CAPABILITIES sends AUTOPILOT_VERSION;
* SET_ATTITUDE_TARGET: ignored unless the quaternion is unit length within 1e-3 (or ignored
  with all three body rates given), with the body rates all given or all ignored, and without
  the throttle-ignore bit; no ACK exists for it;
* SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED,
  BODY_OFFSET_NED) and SET_POSITION_TARGET_GLOBAL_INT (MSL or home-relative altitude);
  position and/or velocity, each with an optional acceleration (kinematic feed-forward as
  ``AC_PosControl::input_pos_vel_accel_xy`` uses it, :mod:`sitl.vehicle.position_control`;
  zeroed with the velocity after GUID_TIMEOUT without a new target), yaw optional;
  acceleration-only targets are ignored;
* PARAM_REQUEST_LIST: one list in progress per channel, a new request restarts it, sent
  :data:`PARAMS_PER_STEP` PARAM_VALUEs per step (``GCS_Param.cpp`` ``handle_param_request_list``,
  ``queued_param_send``), so a flood of requests costs no more than one list;
* TIMESYNC requests (tc1 = 0) answered with our time in ns; SETUP_SIGNING sets the key of
  every channel (``GCS_MAVLINK::handle_setup_signing``) when it is signed with the current key
  (any channel) or arrives on the secure channel 0 (signed or not), and is refused otherwise
  — see "Signing" below; GET_HOME_POSITION sends
  HOME_POSITION; MAVFTP requests get a NAK (we serve no files, so MAVProxy falls back to the
  PARAM protocol); a command's unused parameters may be NaN ("unset" in MAVLink).

Signing (``libraries/GCS_MAVLink/GCS_Signing.cpp``; the checks are
:mod:`companion.link.wire`'s): one key, one time stamp and one stream table for the whole
vehicle, shared by all its channels, as ArduPilot's ``load_signing_key`` points every channel
at one ``signing`` and one static ``signing_streams`` — a frame accepted on one channel is a
replay on every other. ArduPilot has no rule of its own for SETUP_SIGNING:
``handle_setup_signing`` checks nothing, so it is taken as any message is, and
``accept_unsigned_callback`` takes every unsigned message on MAVLINK_COMM_0 ("assumed to be
secure channel. This is USB on PX4 boards"), only RADIO_STATUS and RADIO on the others. We keep
that secure channel — channel 0: the lockstep link, or the first TCP client of ``ftc sitl``
(ArduPilot SITL's SERIAL0, also COMM_0) — and narrow the rest: SETUP_SIGNING is taken when
signed with the current key (any channel) or on channel 0, signed or not; anywhere else it is
refused — dropped as any unsigned frame once a key is set, and before that (where ArduPilot
would take it) with a STATUSTEXT — so a UDP peer or a second TCP client can neither set nor
change the key. Unsigned, channel 0 takes only
SETUP_SIGNING (ArduPilot takes everything there). An all-zero key turns signing off.

Messages addressed to another system (target_system not 0 and not ours) are ignored; ours is
SYSID_THISMAV at boot (a PARAM_SET of it takes effect at the next boot, as on ArduPilot).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.wire import SigningState
from companion.model.frames import euler_from_quat, quat_from_euler, rotate_body_to_ned
from companion.model.params import config_dir
from companion.samples import EscSample
from sitl.vehicle.autopilot import Autopilot
from sitl.vehicle.channel import MavChannel
from sitl.vehicle.flight import FORCE_MAGIC, GUIDED_FLAG_MODES, MODES, AttitudeTarget, Copter
from sitl.vehicle.params import ParamStore
from sitl.vehicle.sim_faults import SimFaults
from sitl.vehicle.streams import StreamScheduler
from sitl.vehicle.telemetry import Snapshot, Telemetry
from sitl.world import World

#: ArduCopter 4.7.0-dev, encoded as ArduPilot does (major<<24 | minor<<16 | patch<<8 | type).
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT)
_BASE_MODE = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
              | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
#: SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK)
_RATES_IGNORED = 0b111
_THROTTLE_IGNORE = 1 << 6
_ATTITUDE_IGNORE = 1 << 7
#: SET_POSITION_TARGET type_mask bits (POSITION_TARGET_TYPEMASK)
_POS_IGNORE, _VEL_IGNORE, _ACC_IGNORE = 0b111, 0b111 << 3, 0b111 << 6
_YAW_IGNORE = 1 << 10
_SERVO_CHANNELS = 16
_FTP_NAK, _FTP_FILE_NOT_FOUND = 129, 10   # MAVFTP opcode and error code (mavlink.io FTP)
#: PARAM_VALUEs of a parameter list sent per channel and vehicle step (ArduPilot's
#: ``queued_param_send``: at most 5 per call without flow control); 2,000/s at 400 Hz
PARAMS_PER_STEP = 5


def default_parm_files() -> tuple[Path, ...]:
    """``configs/ardupilot/ftc_sensors.parm``: the sensor set the companion needs."""
    return (config_dir() / "ardupilot" / "ftc_sensors.parm",)


class SimVehicle:
    """One simulated ArduCopter flying ``world`` (see the module docstring).

    Feed each link's bytes to :meth:`receive`, call :meth:`step` once per world step, send
    :meth:`outgoing` of each channel back on its link.
    """

    def __init__(self, world: World, *, parm_files: Iterable[Path] | None = None,
                 system_id: int = 1) -> None:
        vehicle = world.vehicle
        self.world = world
        overrides: dict[str, float] = {"SYSID_THISMAV": system_id,
                                       "FRAME_CLASS": vehicle.servo_map.frame_class,
                                       "FRAME_TYPE": vehicle.servo_map.frame_type,
                                       "COMPASS_DEC": math.radians(
                                           world.sensors.config.origin.declination_deg)}
        self.params = ParamStore.load(overrides=overrides)
        for path in default_parm_files() if parm_files is None else parm_files:
            self.params.load_parm_file(path)
        self.system_id = self.params.system_id   # SYSID_THISMAV at boot, kept until a reboot
        self.autopilot = Autopilot(vehicle)
        self.copter = Copter(self.autopilot, self.params)
        origin = world.sensors.config.origin
        self.home = origin
        self.sim_faults = SimFaults(self.params, world, vehicle.servo_map,
                                    origin.lat_deg, origin.lon_deg, origin.alt_m)
        self.telemetry = Telemetry(vehicle, system_id=self.system_id,
                                   rangefinders=world.sensors.config.rangefinders)
        self._channels: dict[int, MavChannel] = {}
        self._streams: dict[int, StreamScheduler] = {}
        self._param_lists: dict[int, int] = {}   # channel → index of the next listed parameter
        self._latest: dict[tuple[str, int], object] = {}
        self._escs: dict[int, EscSample] = {}     # the latest ESC sample per motor, first seen first
        self._pwm: tuple[float, ...] | None = None   # the last step's motor PWM, our motor order
        self._current_a = 0.0     # the sum of the latest ESC currents (updated with them), A
        self._signing = SigningState()     # the key, time stamp and streams of every channel
        self._consumed_mah = 0.0
        self.copter.observe(world.t, world.truth(), ())

    # --- links -------------------------------------------------------------------------------
    def channel(self, index: int) -> MavChannel:
        """Channel ``index`` (0 = SERIAL0 / MAV1), created on first use; its stream rates
        persist for the vehicle's life, across reconnects of its link."""
        if index not in self._channels:
            channel = MavChannel(index, self.system_id, signing=self._signing)
            self._channels[index] = channel
            self._streams[index] = StreamScheduler(
                self.params, channel=min(index, 2) + 1,
                emitted=self.telemetry.message_ids | {mavlink.MAVLINK_MSG_ID_HEARTBEAT})
        return self._channels[index]

    def receive(self, index: int, data: bytes) -> None:
        """Bytes that arrived on channel ``index``."""
        channel = self.channel(index)
        for msg in channel.receive(data):
            self._handle(channel, msg)

    def outgoing(self, index: int) -> bytes:
        """Bytes to send on channel ``index`` since the last call."""
        return self.channel(index).outgoing()

    # --- simulation --------------------------------------------------------------------------
    def step(self) -> None:
        """One world step: flight mode and 400 Hz loop, plant, sensors, then due telemetry."""
        world = self.world
        pwm = self._pwm = self.copter.step(world.dt)
        samples = world.step(self.sim_faults.engine_pwm(pwm))
        escs_changed = False
        for sample in samples:
            self._latest[(type(sample).__name__, sample.instance)] = sample
            if type(sample) is EscSample:
                self._escs[sample.instance] = sample
                escs_changed = True
        if escs_changed:
            self._current_a = sum(s.current_a for s in self._escs.values())
        self.telemetry.observe(samples)
        self.copter.observe(world.t, world.truth(), samples)
        self._consumed_mah += self._battery_current() * world.dt / 3.6
        self._send_statustexts()
        self._send_param_lists()
        snapshot: Snapshot | None = None
        for index, channel in self._channels.items():
            for msg_id in self._streams[index].due(world.t):
                if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                    channel.send(self.heartbeat())
                    continue
                snapshot = snapshot or self.snapshot()
                for msg in self.telemetry.messages(msg_id, snapshot):
                    channel.send(msg)

    def snapshot(self) -> Snapshot:
        """What the telemetry encoders see now."""
        world = self.world
        return Snapshot(
            time_boot_s=world.t, truth=world.truth(), motors=world.motors(),
            samples=dict(self._latest), pwm_servo=self._pwm_servo(), armed=self.copter.armed,
            custom_mode=self.copter.mode, home=self.home,
            battery_voltage_v=self._battery_voltage(), battery_current_a=self._battery_current(),
            ekf_ok=self.copter.has_position, battery_remaining_pct=self._battery_remaining_pct())

    def _battery_voltage(self) -> float:
        first = next(iter(self._escs.values()), None)
        return 0.0 if first is None else first.voltage_v

    def _battery_remaining_pct(self) -> int:
        """100 % less what the motors drew from BATT_CAPACITY (−1 = unknown, capacity 0)."""
        capacity = self.params.get("BATT_CAPACITY")
        if capacity <= 0:
            return -1
        return max(0, min(100, round(100.0 * (1.0 - self._consumed_mah / capacity))))

    def _battery_current(self) -> float:
        return self._current_a

    def _pwm_servo(self) -> tuple[float, ...]:
        """The last step's PWM on the SERVO1..16 outputs (µs; 0 before the first step): built
        when a snapshot needs it, not at every step."""
        if self._pwm is None:
            return (0.0,) * _SERVO_CHANNELS
        return self.world.vehicle.servo_map.to_servo(self._pwm, _SERVO_CHANNELS)

    # --- messages we build -------------------------------------------------------------------
    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        copter = self.copter
        base = _BASE_MODE
        if copter.mode in GUIDED_FLAG_MODES:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if copter.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if copter.armed else mavlink.MAV_STATE_STANDBY
        if copter.gcs_failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        mav_type = (mavlink.MAV_TYPE_OCTOROTOR if self.world.vehicle.n_motors == 8
                    else mavlink.MAV_TYPE_QUADROTOR)
        return mavlink.MAVLink_heartbeat_message(
            mav_type, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, copter.mode, status, 3)

    def autopilot_version(self) -> mavlink.MAVLink_autopilot_version_message:
        return mavlink.MAVLink_autopilot_version_message(
            capabilities=_CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION,
            middleware_sw_version=0, os_sw_version=0, board_version=0,
            flight_custom_version=b"ftc-sitl", middleware_custom_version=bytes(8),
            os_custom_version=bytes(8), vendor_id=0, product_id=0, uid=self.system_id,
            uid2=bytes(18))

    def _broadcast(self, msg: mavlink.MAVLink_message) -> None:
        for channel in self._channels.values():
            channel.send(msg)

    def _send_param_lists(self) -> None:
        """The next :data:`PARAMS_PER_STEP` PARAM_VALUEs of each channel's list in progress."""
        if not self._param_lists:
            return          # the common case, every step: no list in progress
        names = self.params.names()
        for index, start in list(self._param_lists.items()):
            end = min(start + PARAMS_PER_STEP, len(names))
            for i in range(start, end):
                self._channels[index].send(self.params.param_value(names[i], i))
            if end == len(names):
                del self._param_lists[index]
            else:
                self._param_lists[index] = end

    def _send_statustexts(self) -> None:
        for severity, text in self.copter.messages:
            self._broadcast(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))
        self.copter.messages.clear()

    # --- dispatch ----------------------------------------------------------------------------
    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.system_id)

    def _handle(self, channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.copter.gcs_heartbeat(msg.get_srcSystem())
            return
        if not self._for_us(msg):
            return
        if kind == "PARAM_REQUEST_LIST":
            if self.params.is_for_us(msg):
                self._param_lists[channel.index] = 0   # (re)start this channel's list
            return
        for handler in (self.params.handle, self._streams[channel.index].handle):
            replies = handler(msg)
            if replies is not None:
                for reply in replies:
                    channel.send(reply)
                return
        handle = self._HANDLERS.get(kind)
        if handle is not None:
            handle(self, channel, msg)

    def _ack(self, channel: MavChannel, msg: mavlink.MAVLink_message, command: int,
             result: int) -> None:
        channel.send(mavlink.MAVLink_command_ack_message(
            command=command, result=result, target_system=msg.get_srcSystem(),
            target_component=msg.get_srcComponent()))

    def _on_command(self, channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        z = msg.z if msg.get_type() == "COMMAND_INT" else msg.param7
        result = self._command(channel, msg.command, params, z)
        self._ack(channel, msg, msg.command, result)

    def _command(self, channel: MavChannel, command: int, p: Sequence[float], z: float) -> int:
        """Run one command; its MAV_RESULT. Only the parameters a command uses are checked:
        NaN in the others means "unset" in MAVLink (MAVSDK sends NAV_LAND with yaw NaN)."""
        copter = self.copter
        ok = {True: mavlink.MAV_RESULT_ACCEPTED, False: mavlink.MAV_RESULT_FAILED}
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p[1]) and int(p[1]) == FORCE_MAGIC
            if p[0] == 1.0:
                return ok[copter.arm(force)]
            if p[0] == 0.0:
                return ok[copter.disarm(force)]
            return mavlink.MAV_RESULT_DENIED
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return mavlink.MAV_RESULT_FAILED
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_UNSUPPORTED
            return ok[copter.set_mode(int(p[1]))]
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return ok[copter.takeoff(z)]
        if command == mavlink.MAV_CMD_NAV_LAND:
            return ok[copter.land()]
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ok[copter.set_mode(MODES["RTL"])]
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            channel.send(self.autopilot_version())
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(channel, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if not math.isfinite(p[0]):
                return mavlink.MAV_RESULT_FAILED
            return self._request_message(channel, int(p[0]))
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _request_message(self, channel: MavChannel, msg_id: int) -> int:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            channel.send(self.autopilot_version())
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            channel.send(self.heartbeat())
        else:
            messages = self.telemetry.messages(msg_id, self.snapshot())
            if not messages:
                return mavlink.MAV_RESULT_FAILED
            for msg in messages:
                channel.send(msg)
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        ok = (msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
              and self.copter.set_mode(msg.custom_mode))
        self._ack(channel, msg, mavlink.MAVLINK_MSG_ID_SET_MODE,
                  mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED)

    def _on_attitude_target(self, _channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        target = attitude_target(msg, self.world.t, self.copter)
        if target is not None:
            self.copter.set_attitude_target(target)

    def _on_position_target(self, _channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        parsed = self._position_target(msg)
        if parsed is not None:
            self.copter.set_position_target(*parsed)

    def _position_target(self, msg: mavlink.MAVLink_message):
        mask = msg.type_mask
        values = [msg.vx, msg.vy, msg.vz, msg.yaw]
        truth = self.world.truth()
        yaw_now = euler_from_quat(truth.quaternion)[2]
        position = velocity = acceleration = None
        if not mask & _POS_IGNORE:
            if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
                position = self._global_to_ned(msg)
            else:
                values += [msg.x, msg.y, msg.z]
                position = (msg.x, msg.y, msg.z)
        if not mask & _VEL_IGNORE:
            velocity = (msg.vx, msg.vy, msg.vz)
        if not mask & _ACC_IGNORE:
            acceleration = (msg.afx, msg.afy, msg.afz)
            values += acceleration
        if not all(math.isfinite(v) for v in values) or (position is not None
                                                          and not all(map(math.isfinite, position))):
            return None
        frame = msg.coordinate_frame
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            body = frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
            offset = frame in (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                               mavlink.MAV_FRAME_BODY_OFFSET_NED)
            heading = quat_from_euler(0.0, 0.0, yaw_now)
            if position is not None:
                if body:
                    position = rotate_body_to_ned(heading, position)
                if offset:
                    position = tuple(p + c for p, c in zip(position, truth.position_ned))
            if body and velocity is not None:
                velocity = rotate_body_to_ned(heading, velocity)
            if body and acceleration is not None:
                acceleration = rotate_body_to_ned(heading, acceleration)
        yaw = None if mask & _YAW_IGNORE else msg.yaw
        if position is None and velocity is None:
            return None
        return position, velocity, yaw, acceleration

    def _global_to_ned(self, msg: mavlink.MAVLink_message) -> tuple[float, float, float]:
        home = self.home
        alt = msg.alt
        if msg.coordinate_frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            alt_msl = alt
        else:  # relative to home (GLOBAL_RELATIVE_ALT[_INT], terrain frames read the same)
            alt_msl = home.alt_m + alt
        n, e, d = pymap3d.geodetic2ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt_msl,
                                       home.lat_deg, home.lon_deg, home.alt_m)
        return float(n), float(e), float(d)

    def _on_timesync(self, channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:
            channel.send(mavlink.MAVLink_timesync_message(
                tc1=round(self.world.t * 1e9), ts1=msg.ts1))

    def _on_ftp(self, channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        """MAVFTP is not served: NAK every request with FileNotFound, so that clients (MAVProxy
        fetching @PARAM/param.pck) fall back to the PARAM protocol at once."""
        payload = bytes(msg.payload)
        seq, session, opcode = int.from_bytes(payload[0:2], "little"), payload[2], payload[3]
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2], reply[3], reply[4], reply[5] = session, _FTP_NAK, 1, opcode
        reply[12] = _FTP_FILE_NOT_FOUND
        channel.send(mavlink.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), bytes(reply)))

    def _on_setup_signing(self, channel: MavChannel, msg: mavlink.MAVLink_message) -> None:
        """The vehicle's key and time stamp, if signed with the current key or on the secure
        channel (module docstring, "Signing"); refused with a STATUSTEXT otherwise."""
        if not (msg.get_signed() or channel.secure):
            channel.send(mavlink.MAVLink_statustext_message(
                mavlink.MAV_SEVERITY_WARNING, b"SETUP_SIGNING refused: unsigned, not on SERIAL0"))
            return
        self._signing.set_key(bytes(msg.secret_key), msg.initial_timestamp)

    _HANDLERS = {
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_MODE": _on_set_mode,
        "SET_ATTITUDE_TARGET": _on_attitude_target,
        "SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
        "SET_POSITION_TARGET_GLOBAL_INT": _on_position_target,
        "TIMESYNC": _on_timesync,
        "SETUP_SIGNING": _on_setup_signing,
        "FILE_TRANSFER_PROTOCOL": _on_ftp,
    }


def attitude_target(msg: mavlink.MAVLink_message, t: float, copter: Copter) -> AttitudeTarget | None:
    """SET_ATTITUDE_TARGET → our target, or ``None`` when ArduCopter ignores the message."""
    mask = msg.type_mask
    if mask & _THROTTLE_IGNORE:
        return None
    rates_ignored = mask & _RATES_IGNORED
    if rates_ignored not in (0, _RATES_IGNORED):
        return None   # body rates are all-or-none
    values = [*msg.q, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
    if not all(math.isfinite(v) for v in values):
        return None
    rates = None if rates_ignored else (msg.body_roll_rate, msg.body_pitch_rate,
                                        msg.body_yaw_rate)
    quaternion = None
    if not mask & _ATTITUDE_IGNORE:
        norm = math.sqrt(sum(q * q for q in msg.q))
        if abs(norm - 1.0) > 1e-3:
            return None
        quaternion = tuple(q / norm for q in msg.q)
    elif rates is None:
        return None   # neither attitude nor rates
    if copter.thrust_is_thrust:
        return AttitudeTarget(t, quaternion, rates, None, min(1.0, max(0.0, msg.thrust)))
    if quaternion is None:
        return None   # rate-only targets need thrust (GUID_OPTIONS bit 3)
    return AttitudeTarget(t, quaternion, rates, copter.climb_rate_of(msg.thrust), None)
