"""Our position controllers flying ArduCopter through SET_ATTITUDE_TARGET (DESIGN.md data path).

This module owns :class:`AttitudePilot`, the bridge from the perception's voted state to one
attitude + thrust set-point: it builds the controller's :class:`~companion.control.state.VehicleState`
(voted position and attitude, the trusted branches' mean velocity, the latest gyro), runs the
position law (``obs_sta``, ``sta``, ``adaptive_sta`` or ``pid``, ``configs/control``), passes
its output through :class:`~companion.control.limits.SetpointLimits` (tilt, thrust, rates; a
NaN can never leave) and turns thrust (N) into ArduCopter's normalised thrust with the learnt
hover throttle (:class:`~companion.control.hover_throttle.HoverThrottle`). ArduCopter reads that
number as thrust only with GUID_OPTIONS bit 3 set; the flight core sets and verifies it first.
"""

from __future__ import annotations

import math

import numpy as np

from companion.control.controller_config import (
    build_position_controller, build_setpoint_limits, load_named_control_config,
)
from companion.control.hover_throttle import HoverThrottle
from companion.control.reference import Reference
from companion.control.state import AttitudeThrust, VehicleState
from companion.estimation.perception import Perception
from companion.link.commands import AttitudeTarget
from companion.model.params import VehicleParams


class AttitudePilot:
    """Position controller ``name`` for ``vehicle``, gains from ``configs/control/CONFIG.toml``."""

    def __init__(self, vehicle: VehicleParams, name: str, config: str = "default") -> None:
        control = load_named_control_config(config)
        self.controller = build_position_controller(name, vehicle, control)
        self.limits = build_setpoint_limits(vehicle, control)
        # ArduCopter's thrust curve makes throttle ≈ thrust / full thrust: start from that
        full_thrust = vehicle.rotor.f_max_n * sum(vehicle.airframe.thrust_factor)
        self.hover = HoverThrottle(vehicle.mass_kg, initial=min(
            0.6875, max(0.125, vehicle.weight_n / full_thrust)))
        self.name = name
        self.last: AttitudeThrust | None = None
        self._last_t: float | None = None

    def command(self, perception: Perception, reference: Reference, t: float) -> AttitudeTarget:
        """The set-point for run time ``t`` (s), from the perception's latest estimate."""
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        pose = perception.voted_pose
        state = VehicleState(pose[:3], perception.velocity_ned(), pose[3:],
                             perception.rates_body())
        raw = (self.controller.update(state, reference, dt) if dt > 0
               else self.limits.hover(reference.yaw_rad))
        safe = self.limits.limit(raw, self.last, dt)
        self.last = safe
        limited = getattr(self.controller, "limited", None)
        if limited is not None:           # obs_sta with observer_input = "achieved"
            limited(safe)
        throttle = self.hover.throttle(safe.thrust_n)
        lean = math.acos(min(1.0, math.cos(pose[3]) * math.cos(pose[4])))
        self.hover.learn(throttle, -float(state.velocity_ned[2]), lean, dt)
        return AttitudeTarget(safe.roll_rad, safe.pitch_rad, safe.yaw_rad, throttle)

    @property
    def wind_estimate_n(self) -> np.ndarray | None:
        """The observer's wind-force estimate (N, NED x/y) when the law has one."""
        estimate = getattr(self.controller, "wind_estimate_n", None)
        return None if estimate is None else np.asarray(estimate, dtype=float)
