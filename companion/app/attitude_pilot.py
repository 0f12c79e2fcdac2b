"""Our position controllers flying ArduCopter through SET_ATTITUDE_TARGET (DESIGN.md data path).

This module owns :class:`AttitudePilot`, the bridge from the perception's voted state to one
attitude + thrust set-point: it builds the controller's :class:`~companion.control.state.VehicleState`
(voted position and attitude, the trusted branches' mean velocity, the latest gyro), runs the
position law (``obs_sta``, ``sta``, ``adaptive_sta`` or ``pid``, ``configs/control``), passes
its output through :class:`~companion.control.limits.SetpointLimits` (tilt, thrust, rates; a
NaN can never leave) and turns thrust (N) into ArduCopter's normalised thrust with the learnt
hover throttle (:class:`~companion.control.hover_throttle.HoverThrottle`). ArduCopter reads that
number as thrust only with GUID_OPTIONS bit 3 set; the flight core sets and verifies it first.

Hand-over: the first command takes over from ArduCopter's own controller (its take-off) in
flight. It primes the law from the voted state (``prime``: integral terms, or the observer's
wind estimate, at the trim the current lean holds) and sends the current attitude with the
thrust that holds the altitude at that tilt, so the rate limits start from there; the law runs
from the second command on. Starting level with empty integrators instead dropped the lean
that held the wind: hovering in 4 m/s steady wind, with the reference step of the hand-over
removed (the two estimators disagree by the GPS error, ≈ 0.5–1 m), the largest horizontal
deviation of the voted position in the 5 s after it fell from 0.27 to 0.13 m (obs_sta), 0.21 to
0.08 m (sta), 0.14 to 0.09 m (pid), mean of seeds 1–3; adaptive_sta's own limit cycle (≈ 1.2 m)
hides it. ``bumpless=False`` restores the start from rest (level, laws reset): the setting of
the thesis's simulations, where every law starts with zero integrators in the wind.
"""

from __future__ import annotations

import math

import numpy as np

from companion.control.controller_config import (
    build_position_controller, build_setpoint_limits, load_named_control_config,
)
from companion.control.hover_throttle import HoverThrottle
from companion.control.reference import Reference
from companion.control.sta import collective_thrust
from companion.control.state import AttitudeThrust, VehicleState, finite_inputs
from companion.estimation.perception import Perception
from companion.link.commands import AttitudeTarget
from companion.model.params import VehicleParams


def voted_state(perception: Perception) -> VehicleState:
    """The controllers' state: voted position and attitude, the trusted branches' mean
    velocity, the latest gyro."""
    pose = perception.voted_pose
    return VehicleState(pose[:3], perception.velocity_ned(), pose[3:], perception.rates_body())


class AttitudePilot:
    """Position controller ``name`` for ``vehicle``, gains from ``configs/control/CONFIG.toml``;
    ``bumpless``: the hand-over of the module docstring. ``attitude_setpoints``: the flight core
    sets GUID_OPTIONS bit 3 first."""

    attitude_setpoints = True

    def __init__(self, vehicle: VehicleParams, name: str, config: str = "default",
                 bumpless: bool = True) -> None:
        control = load_named_control_config(config)
        self.controller = build_position_controller(name, vehicle, control)
        self.limits = build_setpoint_limits(vehicle, control)
        # ArduCopter's thrust curve makes throttle ≈ thrust / full thrust: start from that
        full_thrust = vehicle.rotor.f_max_n * sum(vehicle.airframe.thrust_factor)
        self.hover = HoverThrottle(vehicle.mass_kg, initial=min(
            0.6875, max(0.125, vehicle.weight_n / full_thrust)))
        self.name = name
        self.mass_kg = vehicle.mass_kg
        self.bumpless = bumpless
        self.last: AttitudeThrust | None = None
        self._last_t: float | None = None

    def command(self, perception: Perception, reference: Reference, t: float) -> AttitudeTarget:
        """The set-point for run time ``t`` (s), from the perception's latest estimate."""
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        state = voted_state(perception)
        if self.last is None and not self.bumpless:
            self.controller.reset()
            raw = self.limits.hover(reference.yaw_rad)
        elif self.last is None:
            if finite_inputs(state, reference, 1.0) is None:
                self.controller.reset()        # never prime with NaN: it would stay in the law
            else:
                self.controller.prime(state, reference)
            raw = self._current(state, reference.yaw_rad)   # NaN → the limits' level hover
        else:
            raw = self.controller.update(state, reference, dt)
        safe = self.limits.limit(raw, self.last, dt)
        self.last = safe
        limited = getattr(self.controller, "limited", None)
        if limited is not None:           # obs_sta with observer_input = "achieved"
            limited(safe)
        throttle = self.hover.throttle(safe.thrust_n)
        roll, pitch = state.euler_rad[:2].tolist()
        lean = math.acos(min(1.0, math.cos(roll) * math.cos(pitch)))
        self.hover.learn(throttle, -float(state.velocity_ned[2]), lean, dt)
        return AttitudeTarget(safe.roll_rad, safe.pitch_rad, safe.yaw_rad, throttle)

    def _current(self, state: VehicleState, yaw_rad: float) -> AttitudeThrust:
        """The vehicle's current roll and pitch, yaw ``yaw_rad``, and the thrust that holds
        the altitude at that tilt (eq 3.52 with a_z = 0)."""
        roll, pitch = state.euler_rad[:2].tolist()
        return AttitudeThrust(roll, pitch, yaw_rad,
                              collective_thrust(0.0, self.mass_kg, roll, pitch))

    @property
    def wind_estimate_n(self) -> np.ndarray | None:
        """The observer's wind-force estimate (N, NED x/y) when the law has one."""
        estimate = getattr(self.controller, "wind_estimate_n", None)
        return None if estimate is None else np.asarray(estimate, dtype=float)
