"""Super-twisting (STA) laws of thesis §3.4 in NED/FRD: altitude → thrust (eq 3.44–3.54),
horizontal position → desired roll/pitch (eq 3.56–3.60), attitude → torques (eq 3.55,
3.61–3.63), and the ``sta`` position controller built from them.

Frame conversion (SPEC §1): the thesis writes z up with body y to the left. Here everything
is NED (z down) / FRD and every error is "state minus desired", ``e = x − x_d`` (the form of
eq 3.41). Each axis then reads::

    s = ė + λ·e                                   (eq 3.40, 3.45)
    a = ẍ_d − λ·ė + u_STA(s)   ⇒   ṡ = u_STA(s) + w   (eq 3.41–3.42, 3.54)

with ``a`` the acceleration the actuators are asked to produce. For the altitude the thesis's
``e_z = z_d − z`` (z up) equals our ``z − z_d`` (z down): a vehicle below its target has a
positive error and gets more thrust. Its thrust ``T = m·(g − a_z)/(cosφ·cosθ)`` is eq 3.52 with
the gains scaled by ``m/(cosθ·cosφ)`` as eq 3.53 prescribes. Pitch and yaw flip sign between
the two frames, but the Euler equations keep their form in any right-handed body frame, so the
torque laws read the same in FRD.
"""

from __future__ import annotations

import math
from typing import Protocol

from companion.control.reference import Reference
from companion.control.state import NAN_COMMAND, AttitudeThrust, VehicleState, finite_inputs
from companion.model.frames import wrap_pi
from companion.model.params import GRAVITY_M_S2

#: Below this value of cosφ·cosθ (60° of tilt) the thrust is no longer boosted (eq 3.52 would
#: diverge at 90°).
MIN_TILT_COSINE = 0.5
#: Largest sine handed to asin in eq 3.60 (≈ 82°); the set-point limits clip far below anyway.
MAX_TILT_SINE = 0.99
#: The tilt of eq 3.60 is computed with at least this fraction of the weight as thrust, so a
#: thrust command near zero (free fall) cannot divide by zero.
MIN_TILT_THRUST_WEIGHTS = 0.1

class SlidingLaw(Protocol):
    """The discontinuous part of a sliding-mode law: ``u(s)`` in units of ``ṡ``."""

    def reset(self, v: float = 0.0) -> None: ...

    def update(self, s: float, dt: float) -> float: ...


class SlidingAxis:
    """One degree of freedom driven by a sliding law: ``s = ė + λe``, ``e = x − x_d``.

    :meth:`update` returns the commanded second derivative ``ẍ_d − λė + u(s)`` (eq 3.41), in
    the units of ``x`` per s² (m/s² for a position, rad/s² for an angle).
    """

    def __init__(self, lam: float, law: SlidingLaw) -> None:
        self.lam = lam
        self.law = law

    def reset(self, integral: float = 0.0) -> None:
        """Restart the law with its integral term at ``integral`` (units of ``ẍ``)."""
        self.law.reset(integral)

    def surface(self, x: float, v: float, x_d: float, v_d: float, a_d: float) -> tuple[float, float]:
        """``(s, a_d − λė)``: the sliding variable and the known part of the command."""
        de = v - v_d
        return de + self.lam * (x - x_d), a_d - self.lam * de   # eq 3.40 / 3.45

    def update(self, x: float, v: float, x_d: float, v_d: float, a_d: float, dt: float) -> float:
        s, known = self.surface(x, v, x_d, v_d, a_d)
        return known + self.law.update(s, dt)               # eq 3.41 / 3.50–3.51 / 3.59


def collective_thrust(a_z: float, mass_kg: float, roll: float, pitch: float) -> float:
    """Thrust (N) giving the vertical acceleration ``a_z`` (NED, m/s², positive down) at the
    current roll/pitch (rad): ``m·(g − a_z)/(cosφ·cosθ)`` (eq 3.52–3.53), the cosine
    floored at :data:`MIN_TILT_COSINE`."""
    c = math.cos(roll) * math.cos(pitch)
    return mass_kg * (GRAVITY_M_S2 - a_z) / (c if c > MIN_TILT_COSINE else MIN_TILT_COSINE)


def _clip_sine(x: float) -> float:
    return MAX_TILT_SINE if x > MAX_TILT_SINE else -MAX_TILT_SINE if x < -MAX_TILT_SINE else x


def tilt_for_acceleration(a_x: float, a_y: float, thrust_n: float, mass_kg: float,
                          yaw: float) -> tuple[float, float]:
    """Desired (roll, pitch) in rad so that ``thrust_n`` along −z_body produces the
    horizontal accelerations ``a_x`` (north), ``a_y`` (east), m/s², at heading ``yaw`` (rad).

    NED form of eq 3.58–3.60 (and 4.26): with ``R_nb e_z`` the body z axis in NED,
    ``a_xy = −(T/m)·(R_nb e_z)_xy``, i.e. ``u_x = m·a_x/T = −(cφ sθ cψ + sφ sψ)`` and
    ``u_y = m·a_y/T = −(cφ sθ sψ − sφ cψ)``, which invert to
    ``φ = asin(cψ u_y − sψ u_x)`` and ``θ = asin(−(cψ u_x + sψ u_y)/cφ)``. North needs a
    negative pitch (nose down), east a positive roll (right wing down).
    """
    floor = MIN_TILT_THRUST_WEIGHTS * mass_kg * GRAVITY_M_S2
    k = mass_kg / (thrust_n if thrust_n > floor else floor)
    ux, uy = k * a_x, k * a_y
    c, s = math.cos(yaw), math.sin(yaw)
    roll = math.asin(_clip_sine(c * uy - s * ux))
    pitch = math.asin(_clip_sine(-(c * ux + s * uy) / math.cos(roll)))
    return roll, pitch


def acceleration_for_tilt(roll: float, pitch: float, yaw: float, thrust_n: float,
                          mass_kg: float) -> tuple[float, float]:
    """The horizontal acceleration (m/s², north, east) that ``thrust_n`` along −z_body gives at
    the ZYX attitude (rad): ``−(T/m)·(R_nb e_z)_xy``, the exact inverse of
    :func:`tilt_for_acceleration`."""
    cr, sr = math.cos(roll), math.sin(roll)
    sp = math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    k = -thrust_n / mass_kg
    return k * (cr * sp * cy + sr * sy), k * (cr * sp * sy - sr * cy)


def hold_acceleration(state: VehicleState) -> tuple[float, float]:
    """The horizontal acceleration (m/s², north, east) the vehicle's current attitude gives
    with the thrust that holds its altitude, ``T = m·g/(cosφ·cosθ)`` (eq 3.52 with a_z = 0).

    At a hand-over (ArduCopter's take-off → our law) this is the trim the previous controller
    was holding — in steady wind, the lean that balances the drag. The position laws' ``prime``
    start their integral terms (or the observer's estimate) there, so that their first
    set-point continues that lean instead of starting level (bumpless transfer). Only the trim
    goes into the integrators: the response to the error at hand-over stays with the
    proportional terms (loading it into the integral too would hide it there, to unwind at the
    integral gain's slow rate)."""
    roll, pitch, yaw = state.euler_rad.tolist()
    c = math.cos(roll) * math.cos(pitch)
    return acceleration_for_tilt(roll, pitch, yaw, GRAVITY_M_S2 / max(c, MIN_TILT_COSINE), 1.0)


class AttitudeSta:
    """STA attitude laws giving FRD torques (N·m): roll/pitch eq 3.61–3.63, yaw eq 3.55.

    As in eq 3.63 the desired angular rates and accelerations are dropped (Assumption SMC5)
    and the Euler rates are taken as the body rates p, q, r. Each axis commands the angular
    acceleration of its :class:`SlidingAxis` (gains in rad/s², i.e. scaled by the inertia as
    eq 3.62 writes ``τ = I·(…)``), and the gyroscopic coupling is cancelled::

        τx = Ixx·a_φ − (Iyy − Izz)·q·r,  τy = Iyy·a_θ − (Izz − Ixx)·p·r,  τz = Izz·a_ψ − (Ixx − Iyy)·p·q
    """

    def __init__(self, inertia_kg_m2: tuple[float, float, float], roll: SlidingAxis,
                 pitch: SlidingAxis, yaw: SlidingAxis) -> None:
        self.inertia_kg_m2 = inertia_kg_m2
        self.roll = roll
        self.pitch = pitch
        self.yaw = yaw

    def reset(self) -> None:
        for axis in (self.roll, self.pitch, self.yaw):
            axis.reset()

    def update(self, state: VehicleState, roll_d: float, pitch_d: float, yaw_d: float,
               dt: float) -> tuple[float, float, float]:
        """Torques (τx, τy, τz) in N·m, FRD, tracking the desired Euler angles (rad)."""
        phi, theta, psi = state.euler_rad.tolist()
        p, q, r = state.rates_body_rad_s.tolist()
        ixx, iyy, izz = self.inertia_kg_m2
        a_phi = self.roll.update(phi, p, roll_d, 0.0, 0.0, dt)                    # eq 3.63
        a_theta = self.pitch.update(theta, q, pitch_d, 0.0, 0.0, dt)              # eq 3.63
        a_psi = self.yaw.update(wrap_pi(psi - yaw_d), r, 0.0, 0.0, 0.0, dt)       # eq 3.55
        return (ixx * a_phi - (iyy - izz) * q * r,
                iyy * a_theta - (izz - ixx) * p * r,
                izz * a_psi - (ixx - iyy) * p * q)


class StaPositionController:
    """Position controller ``sta``: XY STA → desired roll/pitch (eq 3.59–3.60, wind force
    taken as 0, it is what the STA must reject), altitude STA → thrust (eq 3.52–3.53), yaw
    from the reference. Output :class:`AttitudeThrust` (rad, N)."""

    name = "sta"

    def __init__(self, mass_kg: float, x: SlidingAxis, y: SlidingAxis, z: SlidingAxis) -> None:
        self.mass_kg = mass_kg
        self.x = x
        self.y = y
        self.z = z

    def reset(self) -> None:
        for axis in (self.x, self.y, self.z):
            axis.reset()

    def prime(self, state: VehicleState, reference: Reference) -> None:
        """Reset, with the x, y integral terms ``v`` at :func:`hold_acceleration` (the
        altitude's stays 0: the thrust law already carries m·g)."""
        a_x, a_y = hold_acceleration(state)
        self.x.reset(a_x)
        self.y.reset(a_y)
        self.z.reset()

    def update(self, state: VehicleState, reference: Reference, dt: float) -> AttitudeThrust:
        inputs = finite_inputs(state, reference, dt)
        if inputs is None:
            return NAN_COMMAND
        p, v, att, pd, vd, ad = inputs
        a_x = self.x.update(p[0], v[0], pd[0], vd[0], ad[0], dt)
        a_y = self.y.update(p[1], v[1], pd[1], vd[1], ad[1], dt)
        a_z = self.z.update(p[2], v[2], pd[2], vd[2], ad[2], dt)
        thrust = collective_thrust(a_z, self.mass_kg, att[0], att[1])
        yaw = reference.yaw_rad
        roll, pitch = tilt_for_acceleration(a_x, a_y, thrust, self.mass_kg, yaw)
        return AttitudeThrust(roll, pitch, yaw, thrust)
