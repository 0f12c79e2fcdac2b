"""ArduPilot's ``SIM_*`` fault parameters, turned into our fault vocabulary and our wind.

This module owns :class:`SimFaults`: it listens to the vehicle's :class:`~.params.ParamStore`
and keeps, in the world's fault schedule (:mod:`companion.faults`), exactly the faults that the
current ``SIM_*`` values of ArduCopter 4.7 SITL mean, plus the steady/turbulent part of the
world's wind and the motor PWM of ArduPilot's engine failure. So the same PARAM_SET (console,
MAVProxy, a test script) injects the same fault on real ArduPilot SITL and on our simulator.

Ownership. Faults are grouped (one group per target and field, table ``_groups``); a group's
faults are the Fault objects this module added, recomputed from all of the group's parameters
whenever one changes. Scenario or console faults in the same schedule are never touched. A
fault starts at the world time of the change (``world.t``: the next sample is the first
faulted one) and has no end: a group whose parameters return to their neutral values is
removed. A group keeps its faults in ArduPilot's order of application (e.g. bias, then the
accelerometer failure value, then the freeze); on a change, the faults before the first
changed one stay as they are (a freeze keeps its held value when only a later fault changes)
and the rest is re-added from now on.

=================================  ========  ==========================================================  ================================================
ArduPilot SIM_* parameter          unit      our fault / target                                          notes
=================================  ========  ==========================================================  ================================================
SIM_GPS1_GLTCH_X/Y/Z               deg, m    ``offset`` gps1 ``position`` (NED m)                        X→Δlat, Y→Δlon, Z→Δalt; N, E from
SIM_GPS2_GLTCH_X/Y/Z                         ``offset`` gps2 ``position``                                pymap3d.geodetic2ned about the origin, D = −Δalt
SIM_GPS1_ENABLE = 0                          ``dropout`` gps1                                            ArduPilot's GPS1 keeps sending, without lock
SIM_GPS2_ENABLE, GPS2_TYPE = 0               ``dropout`` gps2                                            no second receiver simulated / configured
SIM_ENGINE_FAIL, SIM_ENGINE_MUL    mask, ×   :meth:`SimFaults.engine_pwm` on the plant's PWM             bit0 = SERVO1, via the ServoMap;
                                                                                                         pwm ← (pwm − 1000)·MUL + 1000
SIM_WIND_SPD, _DIR, _TURB          m/s, deg  ``WindConfig`` steady_speed_m_s, steady_from_deg,           replaces the scenario's steady wind and
                                   m/s       turbulence_sigma_m_s (``World.set_wind``)                   turbulence only; gusts and force stay
SIM_ACC1_BIAS_X/Y/Z, SIM_ACC2_*    m/s²      ``offset`` imu1/imu2 ``accel``                              body FRD
SIM_GYR1_BIAS_X/Y/Z, SIM_GYR2_*    rad/s     ``offset`` imu1/imu2 ``gyro``
SIM_ACCEL1_FAIL, SIM_ACCEL2_FAIL   m/s²      ``gain`` 0 then ``offset`` [v, v, v] on imu1/imu2 accel     |v| > 1e-6: all three axes read v (after bias)
SIM_ACC_FAIL_MSK                   mask      ``stuck`` imu1/imu2 ``accel``                               bit0 = IMU1; bits of IMU3+ ignored
SIM_GYR_FAIL_MSK                   mask      ``stuck`` imu1/imu2 ``gyro``                                bit0 = IMU1; bits of IMU3+ ignored
SIM_SONAR_RND                      m         ``noise`` σ = |RND|/√3 on lidar1 and lidar2                 ArduPilot: uniform ±RND, same variance
SIM_ESC_TELEM = 0                            ``dropout`` esc
SIM_FTC_RF1_OFS, SIM_FTC_RF2_OFS   m         ``offset`` lidar1 / lidar2 ``distance``                     ours: ArduPilot has no per-rangefinder fault
SIM_FTC_RF1_FAIL, _RF2_FAIL        0/1       ``dropout`` lidar1 / lidar2                                 ours
=================================  ========  ==========================================================  ================================================

Checked against ArduPilot's source (master, which 4.7 branches from):

* ``libraries/SITL/SIM_GPS.cpp`` ``GPS::update``: ``d.latitude += glitch.x``,
  ``d.longitude += glitch.y`` (degrees), ``d.altitude += glitch.z`` (m), applied after the lag
  interpolation, so the next published sample jumps. ``GPS::write_to_autopilot``: a disabled
  second GPS sends nothing; a disabled first GPS reports ``have_lock = false``. The recorded
  glitch (fixtures ``ardupilot_quad_gps1_glitch``, X = 4.4916e-5, Y = 5.508e-5 at CMAC) moved
  GPS1 by 5.0 m north and 5.0 m east relative to SIMSTATE (the fixture README's "6.1 m east"
  is 5 m / cos(lat), a conversion slip); the conversion here gives 4.98 m, 5.01 m. ArduPilot
  converts at the vehicle's latitude, we at the origin's (the same within a flight area).
* ``libraries/SITL/SITL.cpp``: ``SIM_ENGINE_FAIL`` is a bitmask of SERVO outputs ("mask of
  motors which SIM_ENGINE_MUL will be applied to"); ``SIM_ENGINE_MUL`` @Range 0 1 (not
  enforced). The scaling ``(servo − 1000)·engine_mul + 1000`` is ArduPilot's SITL servo input
  (``AP_HAL_SITL/SITL_State``); it acts on the PWM the physics sees, not on the autopilot's
  output, so SERVO_OUTPUT_RAW keeps showing the mixer's command.
* ``libraries/AP_InertialSensor/AP_InertialSensor_SITL.cpp``: accel = scale, + bias, + noise;
  ``if (fabsf(accel_fail) > 1e-6) xAccel = yAccel = zAccel = accel_fail`` (every axis, after
  the bias); ``timer_update`` skips generating samples of an IMU whose bit is set in
  ``accel_fail_mask`` / ``gyro_fail_mask`` (readings stop: the last one stays). ArduPilot then
  gets no new sample and eventually flags the IMU unhealthy; we keep delivering the frozen value.
* ``libraries/SITL/SIM_Aircraft.cpp`` ``rangefinder_range``: ``altitude += sonar_noise *
  rand_float()`` (uniform in [−1, 1]) once per physics frame, the one range every SITL
  rangefinder reads: ArduPilot's two rangefinders share each draw, our lidar1 and lidar2 draw
  independently. ``update_wind``: ``wind_ef = (cos dir, sin dir, ·)·speed`` with
  ``velocity_air_ef = velocity_ef + wind_ef``: the air moves away from SIM_WIND_DIR (90 →
  towards the west), our ``steady_from_deg`` convention. ArduPilot's turbulence is an IIR-
  filtered random speed of standard deviation ≈ SIM_WIND_TURB, ours Dryden of σ = SIM_WIND_TURB.
  Not reproduced: ArduPilot low-passes changes of speed and direction (SIM_WIND_TC) and scales
  the wind down below SIM_WIND_T_ALT (square law, 60 m); ours steps and is uniform in height.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import NamedTuple

import pymap3d

from companion.faults import Fault
from companion.model.servo_map import ServoMap
from sitl.vehicle.params import ParamStore
from sitl.wind import WindConfig
from sitl.world import World

Get = Callable[[str], float]
"""Reads a parameter's current value (``ParamStore.get``)."""

#: IMUs with SIM_ACCn/SIM_GYRn parameters (ArduPilot SITL's SIM_IMU_COUNT default is 2)
IMU_INSTANCES = (1, 2)
GPS_INSTANCES = (1, 2)
LIDAR_INSTANCES = (1, 2)
#: ArduPilot's threshold on SIM_ACCELn_FAIL (AP_InertialSensor_SITL: fabsf(v) > 1e-6)
_ACCEL_FAIL_MIN = 1.0e-6
#: PWM that SIM_ENGINE_MUL scales from (ArduPilot's, not the vehicle's MOT_PWM_MIN)
_ENGINE_PWM_ZERO_US = 1000.0
_ENGINE_PARAMS = ("SIM_ENGINE_FAIL", "SIM_ENGINE_MUL")
_WIND_PARAMS = ("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB")
_AXES = ("X", "Y", "Z")


class _Spec(NamedTuple):
    """A fault without its start time: what a group's parameters ask for."""

    target: str
    kind: str
    field: str | None  # None: the target's default field
    value: tuple[float, ...] = ()


@dataclass(frozen=True)
class _Group:
    """Faults on one target/field, a function of ``params`` (built in application order)."""

    params: tuple[str, ...]
    build: Callable[[Get], tuple[_Spec, ...]]


def _vector(get: Get, pattern: str) -> tuple[float, float, float]:
    x, y, z = (get(pattern.format(axis)) for axis in _AXES)
    return (x, y, z)


def _bit(get: Get, name: str, index: int) -> bool:
    """Bit ``index`` (0-based) of integer parameter ``name`` (negative values: two's
    complement, as ArduPilot's ``(1U << i) & mask`` reads them)."""
    return bool(int(get(name)) >> index & 1)


def _offset(target: str, field: str, vector: tuple[float, ...]) -> tuple[_Spec, ...]:
    return (_Spec(target, "offset", field, vector),) if any(vector) else ()


def _gps_glitch(n: int, to_ned: Callable[[tuple[float, float, float]], tuple[float, ...]],
                get: Get) -> tuple[_Spec, ...]:
    glitch = _vector(get, f"SIM_GPS{n}_GLTCH_{{}}")
    return _offset(f"gps{n}", "position", to_ned(glitch) if any(glitch) else glitch)


def _dropout_unless(target: str, names: tuple[str, ...], get: Get) -> tuple[_Spec, ...]:
    """Dropout of ``target`` while any of the enable parameters ``names`` is 0."""
    return (_Spec(target, "dropout", None),) if any(get(n) == 0 for n in names) else ()


def _imu_accel(n: int, get: Get) -> tuple[_Spec, ...]:
    target = f"imu{n}"
    specs = _offset(target, "accel", _vector(get, f"SIM_ACC{n}_BIAS_{{}}"))
    fail = get(f"SIM_ACCEL{n}_FAIL")
    if abs(fail) > _ACCEL_FAIL_MIN:
        specs += (_Spec(target, "gain", "accel", (0.0, 0.0, 0.0)),
                  _Spec(target, "offset", "accel", (fail, fail, fail)))
    if _bit(get, "SIM_ACC_FAIL_MSK", n - 1):
        specs += (_Spec(target, "stuck", "accel"),)
    return specs


def _imu_gyro(n: int, get: Get) -> tuple[_Spec, ...]:
    target = f"imu{n}"
    specs = _offset(target, "gyro", _vector(get, f"SIM_GYR{n}_BIAS_{{}}"))
    if _bit(get, "SIM_GYR_FAIL_MSK", n - 1):
        specs += (_Spec(target, "stuck", "gyro"),)
    return specs


def _lidar(n: int, get: Get) -> tuple[_Spec, ...]:
    target = f"lidar{n}"
    specs = _offset(target, "distance", (get(f"SIM_FTC_RF{n}_OFS"),))
    noise = abs(get("SIM_SONAR_RND")) / math.sqrt(3.0)  # σ of ArduPilot's uniform ±RND
    if noise > 0.0:
        specs += (_Spec(target, "noise", "distance", (noise,)),)
    if get(f"SIM_FTC_RF{n}_FAIL") != 0 or get(f"RNGFND{n}_TYPE") == 0:
        specs += (_Spec(target, "dropout", "distance"),)   # failed, or not configured
    return specs


def _vector_params(pattern: str) -> tuple[str, ...]:
    return tuple(pattern.format(axis) for axis in _AXES)


def _is_calm(cfg: WindConfig) -> bool:
    return (cfg.steady_speed_m_s == 0.0 and cfg.turbulence_sigma_m_s <= 0.0 and not cfg.gusts
            and not any(cfg.force_n))


class SimFaults:
    """Keeps ``world``'s faults and wind in step with the ``SIM_*`` parameters of ``params``.

    ``servo_map`` says which SERVO output drives each motor (SIM_ENGINE_FAIL's bits);
    ``origin_*`` is the world's NED origin (WGS-84 deg, m AMSL), about which GPS glitches in
    degrees become metres. Parameter values already non-neutral at construction are applied at
    once (from ``world.t``); the scenario's wind is kept until a SIM_WIND_* parameter is set.
    Every parameter named in the module's table must exist in ``params`` (KeyError otherwise).
    """

    def __init__(self, params: ParamStore, world: World, servo_map: ServoMap,
                 origin_lat_deg: float, origin_lon_deg: float, origin_alt_m: float) -> None:
        self._params = params
        self._world = world
        self._servo_map = servo_map
        self._origin = (origin_lat_deg, origin_lon_deg, origin_alt_m)
        self._groups = self._make_groups()
        self._owned: dict[str, list[tuple[_Spec, Fault]]] = {name: [] for name in self._groups}
        self._groups_of: dict[str, list[str]] = {}
        for name, group in self._groups.items():
            for param in group.params:
                self._groups_of.setdefault(param, []).append(name)
        self._wind_base = WindConfig() if world.wind is None else world.wind.cfg
        self._failed_motors: tuple[int, ...] = ()
        self._engine_mul = 1.0
        for name in self._groups:
            self._update_group(name)
        self._update_engine()
        if any(params.get(p) != 0 for p in ("SIM_WIND_SPD", "SIM_WIND_TURB")):
            self._update_wind()
        params.add_listener(self._on_change)

    @property
    def faults(self) -> tuple[Fault, ...]:
        """The faults this object has in the world's schedule, group by group."""
        return tuple(fault for owned in self._owned.values() for _, fault in owned)

    def close(self) -> None:
        """Stop following the parameters and remove every fault this object added."""
        self._params.remove_listener(self._on_change)
        for name in self._groups:
            self._replace(name, ())

    def engine_pwm(self, pwm_by_motor: Sequence[float]) -> tuple[float, ...]:
        """The PWM (µs, our motor order) the plant receives: for each motor whose SERVO output
        is set in SIM_ENGINE_FAIL, ``(pwm − 1000)·SIM_ENGINE_MUL + 1000``; others unchanged."""
        if len(pwm_by_motor) != len(self._servo_map.channels):
            raise ValueError(f"{len(pwm_by_motor)} PWM values for "
                             f"{len(self._servo_map.channels)} motors")
        out = [float(p) for p in pwm_by_motor]
        for i in self._failed_motors:
            out[i] = (out[i] - _ENGINE_PWM_ZERO_US) * self._engine_mul + _ENGINE_PWM_ZERO_US
        return tuple(out)

    # --- parameter changes -------------------------------------------------------------------
    def _make_groups(self) -> dict[str, _Group]:
        groups: dict[str, _Group] = {}
        for n in GPS_INSTANCES:
            groups[f"gps{n}.position"] = _Group(_vector_params(f"SIM_GPS{n}_GLTCH_{{}}"),
                                                partial(_gps_glitch, n, self._glitch_ned))
        for n, enables in ((1, ("SIM_GPS1_ENABLE",)), (2, ("SIM_GPS2_ENABLE", "GPS2_TYPE"))):
            groups[f"gps{n}.enable"] = _Group(enables, partial(_dropout_unless, f"gps{n}",
                                                               enables))
        for n in IMU_INSTANCES:
            groups[f"imu{n}.accel"] = _Group(
                _vector_params(f"SIM_ACC{n}_BIAS_{{}}") + (f"SIM_ACCEL{n}_FAIL",
                                                           "SIM_ACC_FAIL_MSK"),
                partial(_imu_accel, n))
            groups[f"imu{n}.gyro"] = _Group(
                _vector_params(f"SIM_GYR{n}_BIAS_{{}}") + ("SIM_GYR_FAIL_MSK",),
                partial(_imu_gyro, n))
        for n in LIDAR_INSTANCES:
            groups[f"lidar{n}.distance"] = _Group(
                (f"SIM_FTC_RF{n}_OFS", "SIM_SONAR_RND", f"SIM_FTC_RF{n}_FAIL", f"RNGFND{n}_TYPE"),
                partial(_lidar, n))
        groups["esc"] = _Group(("SIM_ESC_TELEM",),
                               partial(_dropout_unless, "esc", ("SIM_ESC_TELEM",)))
        return groups

    def _glitch_ned(self, glitch: tuple[float, float, float]) -> tuple[float, float, float]:
        """A SIM_GPSn_GLTCH (Δlat deg, Δlon deg, Δalt m) as an NED offset (m) at the origin."""
        lat, lon, alt = self._origin
        north, east, _ = pymap3d.geodetic2ned(lat + glitch[0], lon + glitch[1], alt, lat, lon, alt)
        return (float(north), float(east), -glitch[2])

    def _on_change(self, name: str, value: float) -> None:
        for group in self._groups_of.get(name, ()):
            self._update_group(group)
        if name in _ENGINE_PARAMS:
            self._update_engine()
        if name in _WIND_PARAMS:
            self._update_wind()

    def _update_group(self, name: str) -> None:
        self._replace(name, self._groups[name].build(self._params.get))

    def _replace(self, name: str, specs: tuple[_Spec, ...]) -> None:
        """Make group ``name``'s faults ``specs``: keep the unchanged leading ones, remove the
        rest and add the new ones from ``world.t`` on."""
        owned = self._owned[name]
        keep = 0
        while keep < min(len(owned), len(specs)) and owned[keep][0] == specs[keep]:
            keep += 1
        schedule = self._world.faults
        for _, fault in owned[keep:]:
            if any(f is fault for f in schedule.faults):  # unless cleared by someone else
                schedule.remove(fault)
        t = self._world.t
        added = [(spec, Fault(spec.target, spec.kind, spec.value, field=spec.field,
                              start=t)) for spec in specs[keep:]]
        for _, fault in added:
            schedule.add(fault)
        self._owned[name] = owned[:keep] + added

    def _update_engine(self) -> None:
        get = self._params.get
        self._failed_motors = tuple(i for i, channel in enumerate(self._servo_map.channels)
                                    if _bit(get, "SIM_ENGINE_FAIL", channel - 1))
        self._engine_mul = get("SIM_ENGINE_MUL")

    def _update_wind(self) -> None:
        """SIM_WIND_* replace the steady wind and the turbulence intensity of the scenario's
        wind; its gusts, force and turbulence length scales stay. Calm air → no wind model."""
        get = self._params.get
        cfg = replace(self._wind_base, steady_speed_m_s=get("SIM_WIND_SPD"),
                      steady_from_deg=get("SIM_WIND_DIR"),
                      turbulence_sigma_m_s=get("SIM_WIND_TURB"))
        wanted = None if _is_calm(cfg) else cfg
        current = None if self._world.wind is None else self._world.wind.cfg
        if wanted != current:
            self._world.set_wind(wanted)
