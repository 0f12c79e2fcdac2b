"""The vehicle state a position controller reads and the set-point it returns.

Frames (SPEC §1): world NED (x north, y east, z down), body FRD, SI units, radians. Euler
angles are ZYX (roll φ, pitch θ, yaw ψ) with ``R_nb = Rz(ψ)·Ry(θ)·Rx(φ)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control.reference import Reference


@dataclass(frozen=True)
class VehicleState:
    """Estimated state at one instant.

    ``position_ned`` (m), ``velocity_ned`` (m/s), ``euler_rad`` (roll, pitch, yaw, rad) and
    ``rates_body_rad_s`` (p, q, r about FRD x, y, z, rad/s), each a numpy array of 3.
    """

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    euler_rad: np.ndarray
    rates_body_rad_s: np.ndarray

    @classmethod
    def at_rest(cls, position_ned, yaw_rad: float = 0.0) -> "VehicleState":
        """Level and motionless at ``position_ned`` (m) with heading ``yaw_rad``."""
        return cls(np.asarray(position_ned, dtype=float), np.zeros(3),
                   np.array([0.0, 0.0, yaw_rad]), np.zeros(3))


@dataclass(frozen=True, slots=True)
class AttitudeThrust:
    """Output of every position controller: desired ZYX attitude (rad, NED/FRD) and the total
    collective thrust ``thrust_n`` (N, ≥ 0, along −z_body, i.e. "up" for a level vehicle)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float


#: What a position controller returns for non-finite inputs (see :func:`finite_inputs`).
NAN_COMMAND = AttitudeThrust(math.nan, math.nan, math.nan, math.nan)

Vector = list[float]


def finite_inputs(state: VehicleState, reference: Reference, dt: float
                  ) -> tuple[Vector, Vector, Vector, Vector, Vector, Vector] | None:
    """State and reference as float lists (position, velocity, Euler angles, reference
    position, velocity, acceleration), or ``None`` if any value or ``dt`` is not finite or
    ``dt`` ≤ 0. A controller then returns :data:`NAN_COMMAND` without touching its
    integrators, and :class:`~companion.control.limits.SetpointLimits` replaces it by the
    previous set-point (a hover fallback if there is none)."""
    p = state.position_ned.tolist()
    v = state.velocity_ned.tolist()
    att = state.euler_rad.tolist()
    pd = reference.position_ned.tolist()
    vd = reference.velocity_ned.tolist()
    ad = reference.acceleration_ned.tolist()
    # One sum catches any NaN or inf (and finite values large enough to overflow: garbage too).
    total = sum(p) + sum(v) + sum(att) + sum(pd) + sum(vd) + sum(ad) + reference.yaw_rad + dt
    if not math.isfinite(total) or dt <= 0.0:
        return None
    return p, v, att, pd, vd, ad
