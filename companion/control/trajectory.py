"""Trajectories: time → :class:`~companion.control.reference.Reference` (local NED, SI).

A trajectory is a pure function of the time since it started (s); after its end it holds its
last point. Kinds (the scenario files' ``[trajectory] kind``):

* :class:`Hold` — one set-point.
* :class:`Waypoints` — straight legs through the points, each a minimum-jerk (quintic) profile
  that starts and ends at rest, with its peak speed equal to the cruise speed, and an optional
  dwell at each point. The thesis's U-paths and square are waypoint lists.
* :class:`Setpoints` — the points as steps, each held for ``hold_s`` (the thesis's rectangle of
  set-points, a step-response test: no feed-forward).
* :class:`Circle` — constant speed around a centre, from a start point on the circle, the angular
  rate ramped up smoothly (quintic) over ``ramp_s`` so velocity and acceleration are continuous.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from companion.control.reference import Reference

_PEAK_SPEED_FACTOR = 1.875   # quintic s(τ) = 10τ³−15τ⁴+6τ⁵ peaks at ṡ = 1.875 (τ = ½)


class Trajectory(Protocol):
    """A reference that depends only on the time since the trajectory began."""

    duration_s: float

    def reference(self, t: float) -> Reference: ...


def _quintic(tau: float) -> tuple[float, float, float]:
    """Minimum-jerk progress s(τ) and its first two derivatives in τ, τ clamped to [0, 1]."""
    tau = min(1.0, max(0.0, tau))
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau ** 2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


def _points(points: Sequence[Sequence[float]], what: str) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3 or len(array) < 1 or not np.isfinite(array).all():
        raise ValueError(f"{what}: expected a list of finite [north, east, down] points (m)")
    return array


@dataclass(frozen=True)
class Hold:
    """Hold ``position_ned`` (m) at ``yaw_rad``."""

    position_ned: tuple[float, float, float]
    yaw_rad: float = 0.0
    duration_s: float = 0.0

    def reference(self, t: float) -> Reference:
        return Reference.hold(self.position_ned, self.yaw_rad)


class Waypoints:
    """Rest-to-rest minimum-jerk legs through ``points_ned`` at cruise ``speed_m_s`` (the peak
    speed of each leg), dwelling ``dwell_s`` at each point after the first."""

    def __init__(self, points_ned: Sequence[Sequence[float]], speed_m_s: float,
                 dwell_s: float = 0.0, yaw_rad: float = 0.0) -> None:
        self.points = _points(points_ned, "waypoints")
        if not speed_m_s > 0 or not dwell_s >= 0:
            raise ValueError(f"waypoints: speed {speed_m_s} must be > 0 and dwell {dwell_s} ≥ 0")
        self.yaw_rad = yaw_rad
        self._legs: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # start, T, p0, Δp
        t = 0.0
        for p0, p1 in zip(self.points[:-1], self.points[1:]):
            length = float(np.linalg.norm(p1 - p0))
            duration = _PEAK_SPEED_FACTOR * length / speed_m_s
            self._legs.append((t, duration, p0, p1 - p0))
            t += duration + dwell_s
        self.duration_s = t

    def reference(self, t: float) -> Reference:
        for start, duration, p0, delta in self._legs:
            if t < start:
                return Reference.hold(p0, self.yaw_rad)     # before the start, or dwelling
            if t < start + duration:
                s, ds, dds = _quintic((t - start) / duration)
                return Reference(p0 + s * delta, delta * ds / duration,
                                 delta * dds / duration ** 2, self.yaw_rad)
        return Reference.hold(self.points[-1], self.yaw_rad)


class Setpoints:
    """Step through ``points_ned``, holding each for ``hold_s`` (no feed-forward)."""

    def __init__(self, points_ned: Sequence[Sequence[float]], hold_s: float,
                 yaw_rad: float = 0.0) -> None:
        self.points = _points(points_ned, "setpoints")
        if not hold_s > 0:
            raise ValueError(f"setpoints: hold {hold_s} s must be > 0")
        self.hold_s = hold_s
        self.yaw_rad = yaw_rad
        self.duration_s = hold_s * len(self.points)

    def reference(self, t: float) -> Reference:
        index = min(len(self.points) - 1, max(0, int(t // self.hold_s)))
        return Reference.hold(self.points[index], self.yaw_rad)


class Circle:
    """``turns`` of a horizontal circle about ``center_ned`` through ``start_ned`` at
    ``speed_m_s``, counter-clockwise seen from above when ``clockwise`` is false; the angular
    rate ramps from 0 over ``ramp_s`` (quintic), and back down over the last ``ramp_s``."""

    def __init__(self, center_ned: Sequence[float], start_ned: Sequence[float],
                 speed_m_s: float, turns: float = 1.0, ramp_s: float = 3.0,
                 clockwise: bool = True, yaw_rad: float = 0.0) -> None:
        center, start = _points([center_ned, start_ned], "circle")
        offset = start[:2] - center[:2]
        self.radius_m = float(np.hypot(*offset))
        if not self.radius_m > 0 or not speed_m_s > 0 or not turns > 0 or not ramp_s >= 0:
            raise ValueError("circle: radius (start ≠ centre), speed and turns must be > 0, "
                             "ramp ≥ 0")
        self.center = np.array([center[0], center[1], start[2]])
        self.phase0 = math.atan2(offset[1], offset[0])
        self.rate = (1.0 if clockwise else -1.0) * speed_m_s / self.radius_m   # rad/s, NED
        sweep = 2.0 * math.pi * turns
        # the two ramps each sweep half of what full rate would over ramp_s; a sweep shorter
        # than one ramp at full rate shortens the ramps (and has no cruise)
        ramp_s = min(ramp_s, sweep / abs(self.rate))
        self.cruise_s = sweep / abs(self.rate) - ramp_s
        self.ramp_s = ramp_s
        self.duration_s = self.cruise_s + 2.0 * ramp_s
        self.yaw_rad = yaw_rad

    def _angle(self, t: float) -> tuple[float, float, float]:
        """Swept angle (rad), its rate and its acceleration at ``t``."""
        w, ramp = self.rate, self.ramp_s
        t = min(max(t, 0.0), self.duration_s)
        if ramp > 0 and t < ramp:
            tau = t / ramp
            s, ds, _ = _quintic(tau)
            integral = ramp * tau ** 4 * (2.5 - 3.0 * tau + tau * tau)   # ∫₀ᵗ s dt
            return w * integral, w * s, w * ds / ramp
        angle = w * (0.5 * ramp + (t - ramp))
        end_of_cruise = ramp + self.cruise_s
        if ramp > 0 and t > end_of_cruise:
            tau = (t - end_of_cruise) / ramp
            s, ds, _ = _quintic(tau)
            remaining = ramp * tau ** 4 * (2.5 - 3.0 * tau + tau * tau)
            angle = w * (0.5 * ramp + self.cruise_s + ramp * tau - remaining)
            return angle, w * (1.0 - s), -w * ds / ramp
        return angle, w, 0.0

    def reference(self, t: float) -> Reference:
        angle, rate, accel = self._angle(t)
        phase = self.phase0 + angle
        c, s = math.cos(phase), math.sin(phase)
        r = self.radius_m
        position = self.center + np.array([r * c, r * s, 0.0])
        velocity = np.array([-r * s * rate, r * c * rate, 0.0])
        acceleration = np.array([-r * (c * rate * rate + s * accel),
                                 r * (-s * rate * rate + c * accel), 0.0])
        return Reference(position, velocity, acceleration, self.yaw_rad)


class Offset:
    """``trajectory`` started ``start_s`` after t = 0 (holding its first point before)."""

    def __init__(self, trajectory: Trajectory, start_s: float) -> None:
        self.trajectory = trajectory
        self.start_s = start_s
        self.duration_s = start_s + trajectory.duration_s

    def reference(self, t: float) -> Reference:
        return self.trajectory.reference(t - self.start_s)
