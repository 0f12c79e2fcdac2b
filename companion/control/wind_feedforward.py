"""The wind observer feeding ArduCopter's own position controller (issue 7, beyond the thesis):
the ``ardupilot_ff`` position-target law.

The companion keeps ArduCopter's attitude loop and position controller and sends position
targets (SET_POSITION_TARGET_LOCAL_NED) with an acceleration feed-forward from the wind
estimate. This module owns :class:`WindFeedForward`, which turns the voted state and the
reference into that target.

**Observer.** :class:`~companion.control.wind_observer.WindObserver` (eq 4.23, Table 4.2 gains)
on ``ṡ = U + b`` with ``s = V`` (the horizontal velocity) and ``U`` the acceleration the
current lean gives at the thrust that holds the altitude
(:func:`~companion.control.sta.hold_acceleration`): then ``b = F/m``. There is no sliding law of
ours here, so the velocity itself is the sliding variable; U is what the achieved-input option
of ``obs_sta`` uses, here the only choice (ArduCopter, not we, commands the acceleration).

**What may be fed forward.** In ArduCopter the target's acceleration is kinematic
(``AC_PosControl::input_pos_vel_accel_xy``, ``shape_pos_vel_accel`` in AP_Math
``control.cpp``; see :mod:`sitl.vehicle.position_control`): it is added to the correction that
shapes ArduCopter's internal path, and only the path's acceleration reaches the velocity PID's
output. A held path has zero acceleration, so a constant ``A = −F̂/m`` cannot stay: the path
settles ``A/(KPv·KPa)`` away from the target (upwind), and the velocity PID's integrator still
has to hold the wind. Compensating the position target by that offset does not help either:
in the path's linear range ``A`` enters exactly as a position command of ``A/(KPv·KPa)`` would,
so target minus offset plus ``A`` is the plain target again. What the feed-forward can do is
act while ArduCopter's integrator has not yet caught up with a change of the force. So it
sends only that part,

    A_ff = A − A_i,   A_i ← A_i + Δt/(τ + Δt)·(A − A_i)           (first-order lag, τ = ``tau_s``)

with ``A_i`` a model of what the velocity PI has integrated (its time constant ``τ`` ≈
PSC_VELXY_P / PSC_VELXY_I). ``A_ff`` decays to 0 in steady wind (no standing offset) and leads
ArduCopter's integrator after a change; it is bounded by ``g·tan(max_tilt)``.

Checked again for issue 18 in ArduCopter 4.7's ``ModeGuided::posvelaccel_control_run``
(``mode_guided.cpp``): the SET_POSITION_TARGET_LOCAL_NED acceleration goes to
``input_pos_vel_accel_xy(pos, vel, accel, false)`` and nowhere else, so the analysis above
holds; no other GUIDED input reaches the velocity PID's output directly. In a linear model of
that cascade (path KPa = 2, KPv = 1 from PSC_JERK_XY 5 / WPNAV_ACCEL 2.5; PSC_POSXY_P 1;
PSC_VELXY_P 2, I 1; a 0.1 s attitude lag) the high-pass of a 1 m/s² step that cancels the
error best has ``τ = 2 s`` (PSC_VELXY_P / PSC_VELXY_I) and unit gain, and on real ArduCopter
SITL τ = 0.5 / 1 / 2 / 4 s gave 0.103 / 0.077 / 0.047 / 0.073 m RMS after a 3 m/s gust
against 0.128 m without the feed-forward (``scripts/ardupilot_wind_compare.py --paths hover
--winds gust --ff-tau T``). What limits it is the observer's lag, hence the airframe rule of
:mod:`~companion.control.wind_observer` (``[observer.airframes]``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from companion.control.reference import Reference
from companion.control.sta import hold_acceleration
from companion.control.state import VehicleState, finite_inputs
from companion.control.wind_observer import WindObserver
from companion.model.filters import lowpass_gain


def lean_acceleration(state: VehicleState, reference: Reference) -> tuple[float, float]:
    """The observer's ``U`` (m/s², north, east): :func:`~companion.control.sta.hold_acceleration`
    of the measured roll and pitch, turned into NED by the *target's* yaw. ArduCopter holds
    the yaw it is sent, on its own heading; the voted yaw may carry a heading error of ours
    that would rotate the lean and book part of the wind on the other axis. Measured on real
    SITL (CMAC): the voted yaw sat ≈ 13° from SIMSTATE's (−0.22 to −0.25 rad against
    −0.02 to 0.02), about the magnetic declination there, and in a 3 m/s gust from the east
    the north estimate went to −1.25 N with the voted yaw, pushing the vehicle 0.085–0.107 m
    north (tests/ardupilot/test_wind_ardupilot.py)."""
    att = state.euler_rad.copy()
    att[2] = reference.yaw_rad
    return hold_acceleration(replace(state, euler_rad=att))


class WindFeedForward:
    """Position target with the feed-forward of the module docstring. ``tau_s`` (s): the lag
    modelling ArduCopter's velocity integrator; ``max_accel_m_s2`` bounds |A_ff|."""

    name = "ardupilot_ff"

    def __init__(self, mass_kg: float, observer: WindObserver, tau_s: float,
                 max_accel_m_s2: float) -> None:
        self.mass_kg = mass_kg
        self.observer = observer
        self.tau_s = tau_s
        self.max_accel_m_s2 = max_accel_m_s2
        self._integrated = (0.0, 0.0)
        self.feedforward_m_s2 = (0.0, 0.0)

    @property
    def wind_estimate_n(self) -> tuple[float, float]:
        return self.observer.force_n

    def reset(self) -> None:
        self.observer.reset()
        self._integrated = (0.0, 0.0)
        self.feedforward_m_s2 = (0.0, 0.0)

    def prime(self, state: VehicleState, reference: Reference) -> None:
        """Start the observer at the force the current lean holds (:func:`lean_acceleration`;
        at its equilibrium for the current velocity) and the integrator model at the same
        value: nothing is fed forward until the force changes."""
        a_x, a_y = lean_acceleration(state, reference)
        m = self.mass_kg
        v = state.velocity_ned.tolist()
        self.observer.reset((-m * a_x, -m * a_y), (v[0], v[1]))
        fx, fy = self.observer.force_n                                      # deadband applied
        self._integrated = (-fx / m, -fy / m)                               # A = −F̂/m
        self.feedforward_m_s2 = (0.0, 0.0)

    def update(self, state: VehicleState, reference: Reference, dt: float) -> Reference:
        """The target to send after a step of ``dt`` s: ``reference`` with ``A_ff`` added to
        its horizontal acceleration (``reference`` unchanged for non-finite input)."""
        if finite_inputs(state, reference, dt) is None:
            return reference
        v = state.velocity_ned.tolist()
        u_x, u_y = lean_acceleration(state, reference)
        fx, fy = self.observer.update(v[0], v[1], u_x, u_y, dt)              # eq 4.23, s = V
        m, k = self.mass_kg, lowpass_gain(dt, self.tau_s)
        wanted = (-fx / m, -fy / m)
        self._integrated = tuple(i + k * (a - i) for a, i in zip(wanted, self._integrated))
        ff_x, ff_y = (a - i for a, i in zip(wanted, self._integrated))
        norm = math.hypot(ff_x, ff_y)
        if norm > self.max_accel_m_s2:
            ff_x, ff_y = ff_x * self.max_accel_m_s2 / norm, ff_y * self.max_accel_m_s2 / norm
        self.feedforward_m_s2 = (ff_x, ff_y)
        return replace(reference, acceleration_ned=reference.acceleration_ned
                       + np.array([ff_x, ff_y, 0.0]))
