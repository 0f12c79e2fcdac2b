"""Control configuration (``configs/control/*.toml``) and the factories of the position
controllers, the attitude STA, the wind observer and the set-point limits.

Read through :mod:`companion.config`: a bad value fails with a :class:`ConfigError` naming the
file, the key and the allowed range; unknown keys are errors. The keys and the thesis
table/equation of every gain are documented in ``configs/control/default.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from companion.config import ConfigError, ConfigTable, load_toml
from companion.control.adaptive_sta import AdaptiveGains, AdaptiveStaController
from companion.control.limits import SetpointLimits
from companion.control.pid import PidPositionController
from companion.control.reference import Reference
from companion.control.smooth_position import ObserverStaController, SmoothAxis
from companion.control.sta import AttitudeSta, SlidingAxis, StaPositionController
from companion.control.state import AttitudeThrust, VehicleState
from companion.control.super_twisting import SuperTwisting
from companion.control.wind_feedforward import WindFeedForward
from companion.control.wind_observer import ObserverGains, WindObserver, gains_for_sampling
from companion.model.params import GRAVITY_M_S2, VehicleParams, config_dir
from companion.model.pid import Pid, PidGains

#: Where obs_sta's observer takes its known input U (companion/control/smooth_position.py).
OBSERVER_INPUTS = ("commanded", "achieved", "measured")
#: Names accepted by :func:`build_position_controller`.
CONTROLLERS = ("obs_sta", "sta", "adaptive_sta", "pid")


class PositionController(Protocol):
    """Position → attitude/thrust set-point. ``update`` takes the state and reference in NED
    (SI) and the control period ``dt`` (s); non-finite input gives a NaN command (see
    :func:`~companion.control.state.finite_inputs`) that :class:`SetpointLimits` rejects.
    ``reset`` starts from rest (integrators and estimates 0); ``prime`` starts a law taking
    over in flight, its integral terms (or wind estimate) at the trim the current lean holds
    (:func:`~companion.control.sta.hold_acceleration`: bumpless hand-over); it needs a finite
    state and reference (the caller checks, :func:`~companion.control.state.finite_inputs`)."""

    name: str

    def reset(self) -> None: ...

    def prime(self, state: VehicleState, reference: Reference) -> None: ...

    def update(self, state: VehicleState, reference: Reference, dt: float) -> AttitudeThrust: ...


@dataclass(frozen=True)
class StaGains:
    """λ (1/s), K1, K2 of one sliding axis (eq 3.40–3.41, Table 4.1)."""

    lam: float
    k1: float
    k2: float


@dataclass(frozen=True)
class StaConfig:
    boundary_layer: float
    xy: StaGains
    z: StaGains
    roll_pitch: StaGains
    yaw: StaGains


@dataclass(frozen=True)
class ObsStaConfig:
    kp: float
    k1: float
    k2: float
    boundary_layer: float
    observer_input: str        # "commanded" (thesis), "achieved" or "measured" (beyond it)


@dataclass(frozen=True)
class ObserverRule:
    """An airframe's observer gains by :func:`~companion.control.wind_observer.gains_for_sampling`
    instead of Table 4.2: the control period (s), the chattering allowed (m/s² peak to peak),
    the boundary layer ε; used by ``ardupilot_ff``, and by ``obs_sta`` when its observer input
    on this airframe is ``"measured"``."""

    sample_period_s: float
    chattering_m_s2: float
    boundary_layer: float
    obs_sta_input: str | None   # obs_sta's observer input on this airframe (None: [obs_sta]'s)


@dataclass(frozen=True)
class ObserverConfig:
    boundary_layer: float
    deadband_n: float
    x: ObserverGains
    y: ObserverGains
    airframes: dict[str, ObserverRule]   # vehicle name → its rule (Table 4.2 for the others)


@dataclass(frozen=True)
class AdaptiveStaConfig:
    boundary_layer: float
    xy: AdaptiveGains
    z: AdaptiveGains


@dataclass(frozen=True)
class PidConfig:
    pos_xy_p: float
    pos_z_p: float
    angle_boost: bool
    vel_xy: PidGains
    vel_z: PidGains


@dataclass(frozen=True)
class FeedForwardConfig:
    tau_s: float               # the lag modelling ArduCopter's velocity integrator (s)


@dataclass(frozen=True)
class LimitsConfig:
    max_tilt_rad: float
    max_tilt_rate_rad_s: float
    thrust_min_weights: float
    thrust_max_fraction: float
    max_thrust_rate_weights_per_s: float


@dataclass(frozen=True)
class ControlConfig:
    sta: StaConfig
    obs_sta: ObsStaConfig
    observer: ObserverConfig
    adaptive_sta: AdaptiveStaConfig
    pid: PidConfig
    ardupilot_ff: FeedForwardConfig
    limits: LimitsConfig
    source: str


_GAIN_MAX = 1000.0


def _positive(t: ConfigTable, key: str, hi: float = _GAIN_MAX) -> float:
    return t.number(key, 0.0, hi, lo_open=True)


def _boundary_layer(t: ConfigTable) -> float:
    return t.number("boundary_layer", 0.0, 10.0)


def _sta_gains(t: ConfigTable) -> StaGains:
    gains = StaGains(_positive(t, "lambda"), _positive(t, "k1"), _positive(t, "k2"))
    t.finish()
    return gains


def _read_sta(t: ConfigTable) -> StaConfig:
    config = StaConfig(_boundary_layer(t), _sta_gains(t.section("xy")), _sta_gains(t.section("z")),
                       _sta_gains(t.section("roll_pitch")), _sta_gains(t.section("yaw")))
    t.finish()
    return config


def _read_obs_sta(t: ConfigTable) -> ObsStaConfig:
    config = ObsStaConfig(_positive(t, "kp", 100.0), _positive(t, "k1"), _positive(t, "k2"),
                          _boundary_layer(t), t.string("observer_input", OBSERVER_INPUTS,
                                                       default="commanded"))
    t.finish()
    return config


def _observer_gains(t: ConfigTable) -> ObserverGains:
    gains = ObserverGains(_positive(t, "alpha0"), _positive(t, "alpha1"), _positive(t, "alpha2"))
    t.finish()
    return gains


def _observer_rule(t: ConfigTable) -> ObserverRule:
    rule = ObserverRule(t.number("sample_period_s", 0.001, 1.0),
                        _positive(t, "chattering_m_s2", 10.0), _boundary_layer(t),
                        t.string("obs_sta_input", OBSERVER_INPUTS)
                        if t.has("obs_sta_input") else None)
    t.finish()
    return rule


def _read_observer(t: ConfigTable) -> ObserverConfig:
    airframes = t.table("airframes", optional=True)
    rules = {} if airframes is None else {
        name: _observer_rule(airframes.section(name)) for name in list(airframes.keys())}
    if airframes is not None:
        airframes.finish()
    config = ObserverConfig(_boundary_layer(t), t.number("deadband_n", 0.0, 100.0),
                            _observer_gains(t.section("x")), _observer_gains(t.section("y")),
                            rules)
    t.finish()
    return config


def _adaptive_gains(t: ConfigTable) -> AdaptiveGains:
    alpha_min = _positive(t, "alpha_min")
    alpha_max = t.number("alpha_max", alpha_min, _GAIN_MAX)
    gains = AdaptiveGains(
        lambda1=_positive(t, "lambda1"), omega=_positive(t, "omega"),
        lambda2=_positive(t, "lambda2"), eta=_positive(t, "eta"),
        lambda3=_positive(t, "lambda3"), beta=_positive(t, "beta"),
        mu=_positive(t, "mu", 100.0), alpha_min=alpha_min, alpha_max=alpha_max,
        alpha_initial=t.number("alpha_initial", alpha_min, alpha_max),
    )
    t.finish()
    return gains


def _read_adaptive(t: ConfigTable) -> AdaptiveStaConfig:
    config = AdaptiveStaConfig(_boundary_layer(t), _adaptive_gains(t.section("xy")),
                               _adaptive_gains(t.section("z")))
    t.finish()
    return config


def _pid_gains(t: ConfigTable) -> PidGains:
    gains = PidGains(
        p=t.number("kp", 0.0, _GAIN_MAX), i=t.number("ki", 0.0, _GAIN_MAX),
        d=t.number("kd", 0.0, _GAIN_MAX), imax=t.number("imax", 0.0, 100.0),
        filt_e_hz=t.number("filt_e_hz", 0.0, 1000.0), filt_d_hz=t.number("filt_d_hz", 0.0, 1000.0),
    )
    t.finish()
    return gains


def _read_pid(t: ConfigTable) -> PidConfig:
    config = PidConfig(_positive(t, "pos_xy_p", 100.0), _positive(t, "pos_z_p", 100.0),
                       t.boolean("angle_boost"), _pid_gains(t.section("vel_xy")),
                       _pid_gains(t.section("vel_z")))
    t.finish()
    return config


def _read_feedforward(t: ConfigTable) -> FeedForwardConfig:
    config = FeedForwardConfig(_positive(t, "tau_s", 100.0))
    t.finish()
    return config


def _read_limits(t: ConfigTable) -> LimitsConfig:
    config = LimitsConfig(
        max_tilt_rad=math.radians(t.number("max_tilt_deg", 0.0, 80.0, lo_open=True)),
        max_tilt_rate_rad_s=math.radians(t.number("max_tilt_rate_deg_s", 0.0, 3600.0, lo_open=True)),
        thrust_min_weights=t.number("thrust_min_weights", 0.0, 1.0),
        thrust_max_fraction=t.number("thrust_max_fraction", 0.0, 1.0, lo_open=True),
        max_thrust_rate_weights_per_s=t.number("max_thrust_rate_weights_per_s", 0.0, 1000.0,
                                                lo_open=True),
    )
    t.finish()
    return config


def load_control_config(path: str | Path) -> ControlConfig:
    """Read and validate a control TOML file (keys: ``configs/control/default.toml``)."""
    root = load_toml(path)
    config = ControlConfig(
        sta=_read_sta(root.section("sta")),
        obs_sta=_read_obs_sta(root.section("obs_sta")),
        observer=_read_observer(root.section("observer")),
        adaptive_sta=_read_adaptive(root.section("adaptive_sta")),
        pid=_read_pid(root.section("pid")),
        ardupilot_ff=_read_feedforward(root.section("ardupilot_ff")),
        limits=_read_limits(root.section("limits")),
        source=str(path),
    )
    root.finish()
    return config


def load_named_control_config(name: str = "default") -> ControlConfig:
    """:func:`load_control_config` of ``configs/control/NAME.toml``."""
    return load_control_config(config_dir() / "control" / f"{name}.toml")


def _sta_axis(gains: StaGains, boundary_layer: float) -> SlidingAxis:
    return SlidingAxis(gains.lam, SuperTwisting(gains.k1, gains.k2, boundary_layer))


def build_wind_observer(vehicle: VehicleParams, config: ControlConfig,
                        airframe_rule: bool = False) -> WindObserver:
    """Eq 4.23 for ``vehicle``: Table 4.2's gains, or with ``airframe_rule`` the vehicle's
    rule in ``[observer.airframes]`` when it has one (the same gains on x and y)."""
    o = config.observer
    rule = o.airframes.get(vehicle.name) if airframe_rule else None
    if rule is None:
        return WindObserver(vehicle.mass_kg, o.x, o.y, o.boundary_layer, o.deadband_n)
    gains = gains_for_sampling(rule.sample_period_s, rule.chattering_m_s2)
    return WindObserver(vehicle.mass_kg, gains, gains, rule.boundary_layer, o.deadband_n)


def build_wind_feedforward(vehicle: VehicleParams, config: ControlConfig) -> WindFeedForward:
    """The ``ardupilot_ff`` position-target law, its feed-forward bounded by the tilt limit, its
    observer by the vehicle's ``[observer.airframes]`` rule when it has one."""
    return WindFeedForward(vehicle.mass_kg, build_wind_observer(vehicle, config, True),
                           config.ardupilot_ff.tau_s,
                           GRAVITY_M_S2 * math.tan(config.limits.max_tilt_rad))


def build_attitude_sta(vehicle: VehicleParams, config: ControlConfig) -> AttitudeSta:
    """Torque laws (eq 3.55, 3.62–3.63) with the vehicle's inertia."""
    c = config.sta
    return AttitudeSta(vehicle.inertia_kg_m2, _sta_axis(c.roll_pitch, c.boundary_layer),
                       _sta_axis(c.roll_pitch, c.boundary_layer), _sta_axis(c.yaw, c.boundary_layer))


def build_position_controller(name: str, vehicle: VehicleParams,
                              config: ControlConfig) -> PositionController:
    """The position controller ``name`` (one of :data:`CONTROLLERS`) for ``vehicle``."""
    m = vehicle.mass_kg
    sta = config.sta
    if name == "sta":
        return StaPositionController(m, _sta_axis(sta.xy, sta.boundary_layer),
                                     _sta_axis(sta.xy, sta.boundary_layer),
                                     _sta_axis(sta.z, sta.boundary_layer))
    if name == "obs_sta":
        o = config.obs_sta

        def smooth() -> SmoothAxis:   # eq 4.24: exponents ⅔ and ⅓ (eq 4.16 with m = 2)
            return SmoothAxis(o.kp, SuperTwisting(o.k1, o.k2, o.boundary_layer, 2.0 / 3.0, 1.0 / 3.0))

        rule = config.observer.airframes.get(vehicle.name)
        observer_input = o.observer_input if rule is None or rule.obs_sta_input is None \
            else rule.obs_sta_input
        return ObserverStaController(
            m, smooth(), smooth(), _sta_axis(sta.z, sta.boundary_layer),
            build_wind_observer(vehicle, config, airframe_rule=observer_input == "measured"),
            observer_input=observer_input)
    if name == "adaptive_sta":
        a = config.adaptive_sta
        limits = build_setpoint_limits(vehicle, config)
        g = GRAVITY_M_S2          # a_z (NED, down) = g − T/m for a level vehicle (eq 3.52)
        return AdaptiveStaController(
            m, a.xy, a.z, a.boundary_layer, g * math.tan(limits.max_tilt_rad),
            (g - limits.thrust_max_n / m, g - limits.thrust_min_n / m))
    if name == "pid":
        p = config.pid
        return PidPositionController(m, p.pos_xy_p, Pid(p.vel_xy), Pid(p.vel_xy),
                                     p.pos_z_p, Pid(p.vel_z), p.angle_boost)
    raise ConfigError(config.source, "controller",
                      f"{name!r} is not allowed, allowed: {', '.join(CONTROLLERS)}")


def build_setpoint_limits(vehicle: VehicleParams, config: ControlConfig) -> SetpointLimits:
    """:class:`SetpointLimits` of ``config`` for ``vehicle``: thrust bounds from its weight
    and its full thrust (every motor at ``f_max``, coaxial losses included)."""
    c = config.limits
    full = vehicle.rotor.f_max_n * sum(vehicle.airframe.thrust_factor)
    weight = vehicle.weight_n
    thrust_max = c.thrust_max_fraction * full
    if thrust_max <= weight:
        raise ConfigError(config.source, "limits.thrust_max_fraction",
                          f"{c.thrust_max_fraction} of {full:.2f} N does not lift the "
                          f"{weight:.2f} N of {vehicle.name}")
    return SetpointLimits(hover_thrust_n=weight, thrust_min_n=c.thrust_min_weights * weight,
                          thrust_max_n=thrust_max, max_tilt_rad=c.max_tilt_rad,
                          max_tilt_rate_rad_s=c.max_tilt_rate_rad_s,
                          max_thrust_rate_n_s=c.max_thrust_rate_weights_per_s * weight)
