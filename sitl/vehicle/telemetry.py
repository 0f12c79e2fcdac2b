"""The telemetry encoders: the simulator's state at one instant → the MAVLink messages ArduCopter sends.

This module owns :class:`Snapshot` (what the encoders read at one instant) and :class:`Telemetry`
(``messages(msg_id, snap)`` → the pymavlink messages ArduCopter 4.7 sends for that id, with its
message choice, units and conventions). Which id is due when is :mod:`.streams`' job; sending the
messages is the vehicle's. :meth:`Telemetry.observe` is fed every delivered sample (for the two
quantities ArduPilot accumulates between messages: the vibration filter and the ESCs' consumed
charge); everything is deterministic (no wall clock).

Units on the wire (ArduPilot's): accelerations mG, rates mrad/s, field mGauss, positions
lat/lon degE7, altitudes mm (MSL) or m, velocities cm/s (GPS/GLOBAL_POSITION_INT) or m/s
(LOCAL_POSITION_NED), angles rad (ATTITUDE/SIMSTATE/AHRS2) or cdeg (hdg, cog), pressure hPa,
temperatures cdegC (ESC: degC), battery mV/cA, rangefinder cm.

Checked against ArduPilot's source (``ArduPilot/ardupilot`` master, 2025–26):

* ``libraries/GCS_MAVLink/GCS_Common.cpp``: ``send_raw_imu`` (IMU1 accel·1000/GRAVITY_MSS, gyro·1000,
  compass 1 field in mGauss, ``id`` 0, ``time_usec`` = micros64, temperature cdegC);
  ``send_scaled_imu`` (instance n: sent only when an accel, gyro *or* compass n exists, missing parts
  zero — why ArduPilot SITL, with three compasses and two IMUs, sends SCALED_IMU3 with zero
  accel/gyro); ``send_scaled_pressure_instance`` (press_abs hPa, press_diff 0 without airspeed,
  temperature cdegC); ``send_distance_sensor`` (every backend that ``has_data()``, out of range included; min/max/current
  ``MIN(m·100, 65535)`` cm, id = instance, covariance 0, signal_quality 0 = unknown);
  ``send_servo_output_raw`` (16 raw µs, port 0, 65535 → 0); ``send_vibration`` (clipping counts of
  IMUs 0..2); ``send_sys_status`` (current cA constrained to ±INT16_MAX, −1 when unknown; voltage
  mV; battery_remaining %, −1 unknown); ``send_home_position`` (lat/lng degE7, alt mm, x/y/z = home
  relative to the EKF origin in m, q NaN — ArduPilot's own "unknown", the one NaN sent here, as in
  the fixtures — time_usec micros64); ``send_gps_global_origin`` (the EKF origin: lat/lng degE7,
  alt mm, time_usec); ``send_local_position`` (m, m/s about the EKF origin; none before the EKF
  has a position);
  ``send_attitude`` (rad, rad/s); ``send_global_position_int`` (alt mm MSL, relative_alt mm above
  home, vx/vy/vz cm/s NED with +down, hdg = ``yaw_sensor`` cdeg 0..35999);
  ``send_system_time`` (UTC µs, boot ms); ``send_ahrs2`` (euler rad, altitude m, lat/lng degE7).
* ``libraries/AP_GPS/AP_GPS.cpp`` ``send_mavlink_gps_raw`` / ``send_mavlink_gps2_raw``: time_usec
  = last fix time ms·1000, eph/epv = HDOP/VDOP·100 (``GPS_UNKNOWN_DOP`` = UINT16_MAX), vel cm/s,
  cog = ground course deg·100, alt_ellipsoid = alt − undulation (our simulator has no geoid: equal
  to alt, as in the SITL fixtures), h_acc/v_acc/vel_acc in mm(/s) from the receiver's accuracies (0
  when it reports none), hdg_acc 0, yaw 0 (no GPS yaw), GPS2 dgps_numch/dgps_age from RTK state (0).
* ``libraries/AP_ESC_Telem/AP_ESC_Telem.cpp`` ``send_esc_telemetry_mavlink``: groups of four ESCs,
  a group sent when any of its ESCs has fresh data, temperature degC, voltage cV, current cA,
  totalcurrent mAh (all constrained to 0..UINT16_MAX), |rpm|, count = telemetry updates received.
* ``libraries/AP_InertialSensor``: vibration = √(2 Hz low-pass of (accel − 5 Hz low-pass of
  accel)²) per axis (``AP_INERTIAL_SENSOR_ACCEL_VIBE_FLOOR_FILT_HZ`` 5, ``…_VIBE_FILT_HZ`` 2).
* EKF_STATUS_REPORT flags: the recorded ArduCopter 4.7 SITL logs report 895 (ATTITUDE | VELOCITY_HORIZ
  | VELOCITY_VERT | POS_HORIZ_REL | POS_HORIZ_ABS | POS_VERT_ABS | POS_VERT_AGL | PRED_POS_HORIZ_REL
  | PRED_POS_HORIZ_ABS) once healthy; 167 (ATTITUDE | VEL_HORIZ | VEL_VERT | POS_VERT_ABS |
  CONST_POS_MODE) before GPS aiding.
* SYS_STATUS bitmasks: as the recorded ArduCopter 4.7 SITL sets them for the same sensor set (IMU,
  compass, baro, GPS, rangefinder, RC, battery, ...): enabled = present minus GEOFENCE when armed,
  minus LOGGING and the XY/Z position controllers when disarmed; health = present plus PROXIMITY
  (ArduPilot reports it healthy though absent), minus the XY/Z controllers when disarmed, minus a
  sensor whose data is missing, minus AHRS and PREARM_CHECK when the EKF is not ok.
* SIMSTATE (``libraries/SITL/SITL.cpp``, and the fixtures): the simulator's truth: euler rad
  (yaw in (−π, π]), body specific force m/s² (z ≈ −9.8 at rest), body rates rad/s, lat/lng degE7.

Clamping: every integer field goes through :func:`_int` (C's float→int truncation, saturated to
the field's type; NaN gives the field's "unknown" value, UINT16_MAX where MAVLink defines one, else
0), every float field through :func:`_f32` (NaN → 0, saturated to the float32 range), so no input
makes a message unpackable.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.model.filters import lowpass_alpha
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import GRAVITY_M_S2, VehicleParams
from companion.samples import (BaroSample, EscSample, GpsSample, ImuSample, MagSample,
                               RangeSample, Sample)
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors.rangefinder import RangefinderConfig

_M = mavlink
Message = mavlink.MAVLink_message

INT8 = (-(2**7), 2**7 - 1)
UINT8 = (0, 2**8 - 1)
INT16 = (-(2**15), 2**15 - 1)
UINT16 = (0, 2**16 - 1)
INT32 = (-(2**31), 2**31 - 1)
UINT32 = (0, 2**32 - 1)
UINT64 = (0, 2**64 - 1)
UINT16_UNKNOWN = UINT16[1]
_FLOAT32_MAX = 3.4028234663852886e38

#: UTC at boot of the simulated vehicle (µs since the Unix epoch): 2025-01-01T00:00:00Z. Fixed, so
#: that SYSTEM_TIME is reproducible; the simulated clock adds the time since boot.
BOOT_UNIX_USEC = 1_735_689_600_000_000

#: Data older than this (s) counts as missing: ArduPilot's ``ESC_TELEM_DATA_TIMEOUT_MS`` (1 s) for
#: the ESCs; for the rangefinders, the 0.5 s after which we consider a rangefinder to have no data
#: (CHOSEN: 25 missed samples at 50 Hz). GPS samples go stale after ArduPilot's GPS_TIMEOUT_MS (4 s).
ESC_TIMEOUT_S = 1.0
RANGEFINDER_TIMEOUT_S = 0.5
GPS_TIMEOUT_S = 4.0

#: MAV_SENSOR_ORIENTATION of a downward rangefinder (RNGFNDn_ORIENT 25 = PITCH_270).
ORIENTATION_DOWN = _M.MAV_SENSOR_ROTATION_PITCH_270

VIBE_FLOOR_HZ = 5.0
VIBE_HZ = 2.0

EKF_FLAGS_HEALTHY = (
    _M.EKF_ATTITUDE | _M.EKF_VELOCITY_HORIZ | _M.EKF_VELOCITY_VERT | _M.EKF_POS_HORIZ_REL
    | _M.EKF_POS_HORIZ_ABS | _M.EKF_POS_VERT_ABS | _M.EKF_POS_VERT_AGL | _M.EKF_PRED_POS_HORIZ_REL
    | _M.EKF_PRED_POS_HORIZ_ABS)
"""895: a healthy EKF3 with GPS (the fixtures' value in flight)."""
EKF_FLAGS_NO_POSITION = (_M.EKF_ATTITUDE | _M.EKF_VELOCITY_HORIZ | _M.EKF_VELOCITY_VERT
                         | _M.EKF_POS_VERT_ABS | _M.EKF_CONST_POS_MODE)
"""167: attitude and height only, constant-position mode (the fixtures' value before GPS use)."""
#: EKF_STATUS_REPORT's test ratios (innovation / gate, dimensionless: < 1 passes) of a healthy
#: EKF: typical of the fixtures' hover (velocity 0.01, horizontal position 0.002, height 0.0005,
#: compass 0.02); 1.0 (at the gate) when the EKF is not ok. Our simulator runs no EKF.
EKF_RATIOS_HEALTHY = (0.01, 0.002, 0.0005, 0.02)
EKF_RATIOS_FAILED = (1.0, 1.0, 1.0, 1.0)

SENSORS_PRESENT = (
    _M.MAV_SYS_STATUS_SENSOR_3D_GYRO | _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _M.MAV_SYS_STATUS_SENSOR_3D_MAG | _M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | _M.MAV_SYS_STATUS_SENSOR_GPS | _M.MAV_SYS_STATUS_SENSOR_LASER_POSITION
    | _M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | _M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | _M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | _M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER | _M.MAV_SYS_STATUS_GEOFENCE | _M.MAV_SYS_STATUS_AHRS
    | _M.MAV_SYS_STATUS_TERRAIN | _M.MAV_SYS_STATUS_LOGGING | _M.MAV_SYS_STATUS_SENSOR_BATTERY
    | _M.MAV_SYS_STATUS_PREARM_CHECK | _M.MAV_SYS_STATUS_SENSOR_PROPULSION)
"""1399979311, the fixtures' value."""
_POSITION_CONTROLLERS = (_M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                         | _M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
_SENSOR_BITS: tuple[tuple[int, str, int], ...] = (
    (_M.MAV_SYS_STATUS_SENSOR_3D_GYRO | _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, "ImuSample", 0),
    (_M.MAV_SYS_STATUS_SENSOR_3D_MAG, "MagSample", 0),
    (_M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, "BaroSample", 0),
    (_M.MAV_SYS_STATUS_SENSOR_GPS, "GpsSample", 0),
    (_M.MAV_SYS_STATUS_SENSOR_LASER_POSITION, "RangeSample", 0),
)


# --- field conversions ---------------------------------------------------------------------------
def _int(value: float, limits: tuple[int, int], unknown: int = 0, *, nearest: bool = False) -> int:
    """``value`` as C converts a float to an integer field (toward zero; to the nearest integer
    with ``nearest``), saturated to ``limits``; ``unknown`` for NaN."""
    if math.isnan(value):
        return unknown
    lo, hi = limits
    if math.isinf(value):
        return hi if value > 0 else lo
    return min(max(round(value) if nearest else math.trunc(value), lo), hi)


def _f32(value: float) -> float:
    """A float field: NaN → 0, saturated to the float32 range (pymavlink cannot pack more)."""
    if math.isnan(value):
        return 0.0
    return min(max(value, -_FLOAT32_MAX), _FLOAT32_MAX)


def _deg_e7(deg: float) -> int:
    """Degrees → degE7 (int32, nearest: ArduPilot's ``Location`` holds degE7 integers)."""
    return _int(deg * 1e7, INT32, nearest=True)


def _mm(metres: float) -> int:
    """Metres → mm (int32, nearest: ArduPilot's ``Location`` holds whole cm)."""
    return _int(metres * 1000.0, INT32, nearest=True)


def _cdeg_360(rad: float) -> int:
    """An angle (rad) as a heading in whole centidegrees [0, 36000), like ArduPilot's
    ``wrap_360_cd`` (nearest; UINT16_MAX, MAVLink's "unknown", when not finite)."""
    if not math.isfinite(rad):
        return UINT16_UNKNOWN
    return _int(math.degrees(rad) % 360.0 * 100.0, UINT16, nearest=True) % 36000


def _euler(q: Sequence[float]) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX) of the unit quaternion (w, x, y, z), as ArduPilot's
    ``Quaternion::to_euler`` (pitch through a clamped asin)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = 2.0 * (w * y - z * x)
    pitch = math.asin(min(max(sin_pitch, -1.0), 1.0)) if not math.isnan(sin_pitch) else math.nan
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _mg(accel: Sequence[float]) -> list[int]:
    return [_int(a * 1000.0 / GRAVITY_M_S2, INT16) for a in accel]


def _mrad(gyro: Sequence[float]) -> list[int]:
    return [_int(g * 1000.0, INT16) for g in gyro]


def _mgauss(mag: Sequence[float]) -> list[int]:
    return [_int(b * 1000.0, INT16) for b in mag]


class HomeLike(Protocol):
    """Home (the EKF origin): WGS-84 lat/lon (deg), altitude above MSL (m)."""

    @property
    def lat_deg(self) -> float: ...
    @property
    def lon_deg(self) -> float: ...
    @property
    def alt_m(self) -> float: ...


SampleKey = tuple[str, int]


@dataclass(frozen=True)
class Snapshot:
    """What the encoders read at one instant (SI units; see the module docstring for the wire units).

    ``time_boot_s`` is seconds since the vehicle booted (the world's time). ``samples`` maps
    (sample class name, instance) — e.g. ``("ImuSample", 0)`` for IMU1, ``("EscSample", 5)`` for
    motor 6 — to the latest sample delivered. ``pwm_servo`` is the output PWM (µs) in SERVO order,
    SERVO1 first (at least 16 entries; 0 = output off). ``custom_mode`` is ArduCopter's mode
    number. ``battery_remaining_pct`` is −1 when unknown (ArduPilot's convention).
    """

    time_boot_s: float
    truth: TruthState
    motors: MotorTruth
    samples: Mapping[SampleKey, Sample]
    pwm_servo: Sequence[float]
    armed: bool
    custom_mode: int
    home: HomeLike
    battery_voltage_v: float
    battery_current_a: float
    ekf_ok: bool
    battery_remaining_pct: int = -1

    def sample(self, kind: type, instance: int = 0, timeout_s: float = math.inf) -> Sample | None:
        """The latest ``kind`` sample of ``instance``; ``None`` when absent or older than
        ``timeout_s``."""
        s = self.samples.get((kind.__name__, instance))
        if s is None or self.time_boot_s - s.t > timeout_s:
            return None
        return s

    @property
    def time_boot_ms(self) -> int:
        return _int(self.time_boot_s * 1000.0, UINT32)

    @property
    def time_usec(self) -> int:
        return _int(self.time_boot_s * 1e6, UINT64)


@dataclass
class _Lowpass3:
    """ArduPilot's first-order ``LowPassFilter`` on a 3-vector: α = dt / (dt + 1/(2π·fc))."""

    cutoff_hz: float
    value: list[float] | None = None

    def apply(self, x: Sequence[float], dt: float) -> list[float]:
        if self.value is None:
            self.value = list(x)
        else:
            alpha = lowpass_alpha(dt, self.cutoff_hz)
            self.value = [v + alpha * (xi - v) for v, xi in zip(self.value, x)]
        return self.value


@dataclass
class _EscTotals:
    """Per-motor charge consumed (mAh) and telemetry updates received (ArduPilot's ``count``)."""

    consumed_mah: float = 0.0
    count: int = 0
    t_last: float | None = None


@dataclass
class _Accumulators:
    """State :meth:`Telemetry.observe` builds from every delivered sample."""

    vibe_floor: _Lowpass3 = field(default_factory=lambda: _Lowpass3(VIBE_FLOOR_HZ))
    vibe: _Lowpass3 = field(default_factory=lambda: _Lowpass3(VIBE_HZ))
    imu_t: float | None = None
    esc: dict[int, _EscTotals] = field(default_factory=dict)


Encoder = Callable[[Snapshot], list[Message]]


def _out_of_range_cm(c: RangefinderConfig, truth: TruthState) -> float | None:
    """The reading (cm) of rangefinder ``c`` that gave no valid sample because it is out of
    range: its noise-free distance (:class:`~sitl.sensors.rangefinder.Rangefinder`'s geometry),
    at least 1 cm below its minimum (ArduPilot's value on the ground); 1 m beyond its maximum
    when it reads farther or the beam misses the ground. None when the distance is in range:
    then the sensor has no data (a vehicle fault, or no sample yet) and, as ArduPilot does for a
    backend without ``has_data()``, nothing is sent — never the truth."""
    _, x, y, _ = truth.quaternion
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    if cos_tilt > math.cos(math.radians(c.max_tilt_deg)):
        d = -float(truth.position_ned[2]) / cos_tilt + c.mount_height_m
        if math.isfinite(d) and d < c.min_m:
            return max(1.0, d * 100.0)
        if math.isfinite(d) and d <= c.max_m:
            return None
    return (c.max_m + 1.0) * 100.0


class Telemetry:
    """ArduCopter 4.7's telemetry messages for one vehicle (see the module docstring).

    ``system_id``/``component_id`` are stamped on the messages by the MAVLink sender, not here;
    they are kept for the sender's use.
    """

    def __init__(self, vehicle: VehicleParams, system_id: int = 1, component_id: int = 1,
                 rangefinders: Sequence[RangefinderConfig] = ()) -> None:
        self.vehicle = vehicle
        self.rangefinders = tuple(rangefinders)   # instance i = rangefinders[i] (RNGFNDi+1)
        self.system_id = system_id
        self.component_id = component_id
        self._acc = _Accumulators()
        self._encoders: dict[int, Encoder] = {
            _M.MAVLINK_MSG_ID_RAW_IMU: self._raw_imu,
            _M.MAVLINK_MSG_ID_SCALED_IMU2: lambda s: self._scaled_imu(s, 1),
            _M.MAVLINK_MSG_ID_SCALED_IMU3: lambda s: self._scaled_imu(s, 2),
            _M.MAVLINK_MSG_ID_GPS_RAW_INT: lambda s: self._gps(s, 0),
            _M.MAVLINK_MSG_ID_GPS2_RAW: lambda s: self._gps(s, 1),
            _M.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            _M.MAVLINK_MSG_ID_DISTANCE_SENSOR: self._distance_sensors,
            _M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            _M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            _M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_global_origin,
            _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            _M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4: self._esc_telemetry,
            _M.MAVLINK_MSG_ID_VIBRATION: self._vibration,
            _M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            _M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self._ekf_status,
            _M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            _M.MAVLINK_MSG_ID_SIMSTATE: self._simstate,
            _M.MAVLINK_MSG_ID_AHRS2: self._ahrs2,
        }

    @property
    def message_ids(self) -> frozenset[int]:
        """The MAVLink ids :meth:`messages` builds."""
        return frozenset(self._encoders)

    def messages(self, msg_id: int, snap: Snapshot) -> list[Message]:
        """The messages ArduCopter sends for ``msg_id`` at ``snap``; ``[]`` when their data is
        missing or when ``msg_id`` is not one of :attr:`message_ids`."""
        encoder = self._encoders.get(msg_id)
        return [] if encoder is None else encoder(snap)

    def observe(self, samples: Iterable[Sample]) -> None:
        """Accumulate delivered samples: IMU1 accel into the vibration filters, ESC current into
        each motor's consumed charge (rectangle rule over the time between its samples, mAh) and
        update count. Call it with every sample the world delivers, in order."""
        acc = self._acc
        for s in samples:
            if isinstance(s, ImuSample) and s.instance == 0:
                dt = 0.0 if acc.imu_t is None else s.t - acc.imu_t
                acc.imu_t = s.t
                if dt <= 0.0 and acc.vibe_floor.value is not None:
                    continue
                accel = [a if math.isfinite(a) else 0.0 for a in s.accel]
                floor = acc.vibe_floor.apply(accel, dt)
                acc.vibe.apply([(a - f) ** 2 for a, f in zip(accel, floor)], dt)
            elif isinstance(s, EscSample):
                totals = acc.esc.setdefault(s.instance, _EscTotals())
                if totals.t_last is not None and math.isfinite(s.current_a) and s.t > totals.t_last:
                    totals.consumed_mah += s.current_a * (s.t - totals.t_last) * 1000.0 / 3600.0
                totals.t_last = s.t
                totals.count = (totals.count + 1) % (UINT16[1] + 1)

    # --- IMU, baro ---------------------------------------------------------------------------
    def _raw_imu(self, snap: Snapshot) -> list[Message]:
        imu = snap.sample(ImuSample, 0)
        if imu is None:
            return []
        mag = snap.sample(MagSample, 0)
        # temperature 0: our IMU model has none (MAVLink's "not provided")
        return [_M.MAVLink_raw_imu_message(
            snap.time_usec, *_mg(imu.accel), *_mrad(imu.gyro),
            *_mgauss(mag.field if mag else (0.0, 0.0, 0.0)), 0, 0)]

    def _scaled_imu(self, snap: Snapshot, instance: int) -> list[Message]:
        imu = snap.sample(ImuSample, instance)
        mag = snap.sample(MagSample, instance)
        if imu is None and mag is None:
            return []
        zero = (0.0, 0.0, 0.0)
        cls = (_M.MAVLink_scaled_imu2_message if instance == 1
               else _M.MAVLink_scaled_imu3_message)
        return [cls(snap.time_boot_ms, *_mg(imu.accel if imu else zero),
                    *_mrad(imu.gyro if imu else zero), *_mgauss(mag.field if mag else zero), 0)]

    def _scaled_pressure(self, snap: Snapshot) -> list[Message]:
        baro = snap.sample(BaroSample, 0)
        if baro is None:
            return []
        return [_M.MAVLink_scaled_pressure_message(
            snap.time_boot_ms, _f32(baro.pressure_pa * 0.01), 0.0,
            _int(baro.temperature_c * 100.0, INT16), 0)]

    def _vibration(self, snap: Snapshot) -> list[Message]:
        level = self._acc.vibe.value
        if level is None:
            return []
        x, y, z = (_f32(math.sqrt(max(v, 0.0))) for v in level)
        return [_M.MAVLink_vibration_message(snap.time_usec, x, y, z, 0, 0, 0)]

    # --- GPS, rangefinders -------------------------------------------------------------------
    def _gps(self, snap: Snapshot, instance: int) -> list[Message]:
        gps = snap.sample(GpsSample, instance, GPS_TIMEOUT_S)
        if gps is None:
            return []
        vn, ve, _ = gps.vel_ned
        common = dict(
            time_usec=_int(gps.t * 1000.0, UINT32) * 1000,  # last fix time, whole ms
            fix_type=_int(gps.fix_type, UINT8),
            lat=_deg_e7(gps.lat_deg), lon=_deg_e7(gps.lon_deg), alt=_mm(gps.alt_m),
            eph=_int(gps.hdop * 100.0, UINT16, UINT16_UNKNOWN),
            epv=UINT16_UNKNOWN,  # our receiver model reports no VDOP
            vel=_int(math.hypot(vn, ve) * 100.0, UINT16, UINT16_UNKNOWN),
            cog=_cdeg_360(math.atan2(ve, vn)),
            satellites_visible=_int(gps.satellites, UINT8, UINT8[1]),
            yaw=0, alt_ellipsoid=_mm(gps.alt_m), h_acc=0, v_acc=0, vel_acc=0, hdg_acc=0)
        if instance == 0:
            return [_M.MAVLink_gps_raw_int_message(**common)]
        return [_M.MAVLink_gps2_raw_message(dgps_numch=0, dgps_age=0, **common)]

    def _distance_sensors(self, snap: Snapshot) -> list[Message]:
        """One DISTANCE_SENSOR per rangefinder the vehicle has, as ArduPilot sends one per
        backend that ``has_data()`` — out of range too (status OutOfRangeLow/High): then
        ``current_distance`` is the out-of-range reading (below ``min_distance`` on the ground;
        ArduCopter 4.7 SITL sends 0 cm after boot, 1 cm after a flight: tests/ardupilot/README.md), taken from the truth
        as the sensor would read it (:func:`_out_of_range_cm`). Instances with a fresh sample and
        no config (a bare Snapshot) are sent as before."""
        out: list[Message] = []
        instances = set(range(len(self.rangefinders)))
        instances |= {i for kind, i in snap.samples if kind == RangeSample.__name__}
        for instance in sorted(instances):
            r = snap.sample(RangeSample, instance, RANGEFINDER_TIMEOUT_S)
            if r is not None:
                lo, hi, cm = r.min_m * 100.0, r.max_m * 100.0, r.distance_m * 100.0
            elif instance < len(self.rangefinders) and (
                    cm := _out_of_range_cm(c := self.rangefinders[instance], snap.truth)) is not None:
                lo, hi = c.min_m * 100.0, c.max_m * 100.0
            else:
                continue
            out.append(_M.MAVLink_distance_sensor_message(
                snap.time_boot_ms, _int(lo, UINT16), _int(hi, UINT16), _int(cm, UINT16),
                _M.MAV_DISTANCE_SENSOR_LASER, instance,
                ORIENTATION_DOWN, 0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0], 0))
        return out

    # --- state estimate (truth: our vehicle's EKF is perfect) ----------------------------------
    def _attitude(self, snap: Snapshot) -> list[Message]:
        roll, pitch, yaw = _euler(snap.truth.quaternion)
        p, q, r = snap.truth.rates_body
        return [_M.MAVLink_attitude_message(snap.time_boot_ms, *map(_f32, (roll, pitch, yaw, p, q, r)))]

    def _local_position(self, snap: Snapshot) -> list[Message]:
        if not snap.ekf_ok:       # ArduPilot sends it once its EKF has a position
            return []
        t = snap.truth
        return [_M.MAVLink_local_position_ned_message(
            snap.time_boot_ms, *map(_f32, (*t.position_ned, *t.velocity_ned)))]

    def _geodetic(self, snap: Snapshot) -> tuple[float, float, float]:
        """Truth as WGS-84 lat/lon (deg) and altitude (m, the home's datum: MSL)."""
        h = snap.home   # non-finite truth → NaN → "unknown"
        return GeodeticOrigin(h.lat_deg, h.lon_deg, h.alt_m).to_geodetic(*snap.truth.position_ned)

    def _global_position(self, snap: Snapshot) -> list[Message]:
        lat, lon, alt = self._geodetic(snap)
        vn, ve, vd = snap.truth.velocity_ned
        _, _, yaw = _euler(snap.truth.quaternion)
        return [_M.MAVLink_global_position_int_message(
            snap.time_boot_ms, _deg_e7(lat), _deg_e7(lon), _mm(alt),
            _mm(-snap.truth.position_ned[2]), *(_int(v * 100.0, INT16) for v in (vn, ve, vd)),
            _cdeg_360(yaw))]

    def _home_position(self, snap: Snapshot) -> list[Message]:
        h = snap.home
        nan = math.nan
        # x, y, z: home relative to the EKF origin, which is home here
        return [_M.MAVLink_home_position_message(
            _deg_e7(h.lat_deg), _deg_e7(h.lon_deg), _mm(h.alt_m), 0.0, 0.0, 0.0,
            [nan, nan, nan, nan], 0.0, 0.0, 0.0, snap.time_usec)]

    def _gps_global_origin(self, snap: Snapshot) -> list[Message]:
        h = snap.home        # the EKF origin, which is home here
        return [_M.MAVLink_gps_global_origin_message(
            _deg_e7(h.lat_deg), _deg_e7(h.lon_deg), _mm(h.alt_m), snap.time_usec)]

    def _ahrs2(self, snap: Snapshot) -> list[Message]:
        lat, lon, alt = self._geodetic(snap)
        roll, pitch, yaw = _euler(snap.truth.quaternion)
        return [_M.MAVLink_ahrs2_message(*map(_f32, (roll, pitch, yaw, alt)),
                                         _deg_e7(lat), _deg_e7(lon))]

    def _simstate(self, snap: Snapshot) -> list[Message]:
        lat, lon, _ = self._geodetic(snap)
        t = snap.truth
        return [_M.MAVLink_simstate_message(
            *map(_f32, (*_euler(t.quaternion), *t.specific_force_body, *t.rates_body)),
            _deg_e7(lat), _deg_e7(lon))]

    def _ekf_status(self, snap: Snapshot) -> list[Message]:
        flags = EKF_FLAGS_HEALTHY if snap.ekf_ok else EKF_FLAGS_NO_POSITION
        ratios = EKF_RATIOS_HEALTHY if snap.ekf_ok else EKF_RATIOS_FAILED
        return [_M.MAVLink_ekf_status_report_message(flags, *ratios, 0.0, 0.0)]

    # --- outputs, power, status --------------------------------------------------------------
    def _servo_output_raw(self, snap: Snapshot) -> list[Message]:
        raw = [_int(p, UINT16) for p in list(snap.pwm_servo)[:16]]
        raw = [0 if v == UINT16[1] else v for v in raw] + [0] * (16 - len(raw))
        return [_M.MAVLink_servo_output_raw_message(_int(snap.time_usec, UINT32), 0, *raw)]

    def _esc_telemetry(self, snap: Snapshot) -> list[Message]:
        """ESCs are numbered by output channel, as ArduPilot's are: slot k is the ESC on SERVO
        k + 1, which drives our motor ``servo_map.channels.index(k + 1)``."""
        classes = (_M.MAVLink_esc_telemetry_1_to_4_message, _M.MAVLink_esc_telemetry_5_to_8_message)
        channels = self.vehicle.servo_map.channels
        motor_of_slot = {c - 1: m for m, c in enumerate(channels)}
        out: list[Message] = []
        for group, cls in enumerate(classes[: (max(channels) + 3) // 4]):
            motors = [motor_of_slot.get(slot) for slot in range(4 * group, 4 * group + 4)]
            escs = [None if m is None else snap.sample(EscSample, m, ESC_TIMEOUT_S) for m in motors]
            if all(e is None for e in escs):
                continue
            totals = [self._acc.esc.get(m, _EscTotals()) for m in motors]
            fields: list[list[int]] = [[], [], [], [], [], []]
            for esc, tot in zip(escs, totals):
                values = (0, 0, 0, 0, 0, 0) if esc is None else (
                    _int(esc.temperature_c, UINT8), _int(esc.voltage_v * 100.0, UINT16),
                    _int(esc.current_a * 100.0, UINT16), _int(tot.consumed_mah, UINT16),
                    _int(abs(esc.rpm), UINT16), tot.count)
                for column, value in zip(fields, values):
                    column.append(value)
            out.append(cls(*fields))
        return out

    def _sys_status(self, snap: Snapshot) -> list[Message]:
        enabled = SENSORS_PRESENT & ~_M.MAV_SYS_STATUS_GEOFENCE
        health = SENSORS_PRESENT | _M.MAV_SYS_STATUS_SENSOR_PROXIMITY
        if not snap.armed:
            enabled &= ~(_M.MAV_SYS_STATUS_LOGGING | _POSITION_CONTROLLERS)
            health &= ~_POSITION_CONTROLLERS
        for bits, kind, instance in _SENSOR_BITS:
            if (kind, instance) not in snap.samples:
                health &= ~bits
        if not snap.ekf_ok:
            health &= ~(_M.MAV_SYS_STATUS_AHRS | _M.MAV_SYS_STATUS_PREARM_CHECK)
        current = (-1 if not math.isfinite(snap.battery_current_a)
                   else _int(snap.battery_current_a * 100.0, (-INT16[1], INT16[1])))
        return [_M.MAVLink_sys_status_message(
            SENSORS_PRESENT, enabled, health, 0, _int(snap.battery_voltage_v * 1000.0, UINT16,
                                                      UINT16_UNKNOWN),
            current, _int(snap.battery_remaining_pct, INT8, -1), 0, 0, 0, 0, 0, 0, 0, 0, 0)]

    def _system_time(self, snap: Snapshot) -> list[Message]:
        return [_M.MAVLink_system_time_message(BOOT_UNIX_USEC + snap.time_usec, snap.time_boot_ms)]
