"""Frames and rotations: unit quaternions, ZYX Euler angles, NED/FRD and the thesis's z-up frame.

Conventions (SPEC §1): world NED, body FRD; the quaternion ``q = (w, x, y, z)`` rotates body
vectors into NED, ``v_ned = R_nb(q) · v_body`` with ``R_nb = Rz(ψ)·Ry(θ)·Rx(φ)`` (ZYX Euler:
yaw ψ, pitch θ, roll φ, radians). The thesis writes its equations z-up with body y to the left:
converting, roll keeps its sign, pitch and yaw (angles and torques) flip sign, and the altitude
is ``h = -z``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Quaternion = tuple[float, float, float, float]


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quaternion:
    """Unit quaternion (w, x, y, z) of the ZYX Euler angles (rad), body FRD → NED."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in rad of a unit quaternion (w, x, y, z).

    Pitch is clamped to ±π/2 at the gimbal-lock singularity; yaw is in (−π, π].
    """
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def dcm_rows_from_quat(q: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """The rows of R_nb (3×3) of the unit quaternion q = (w, x, y, z) as plain floats
    (v_ned = R_nb · v_body): for code on scalars, where a numpy 3×3 costs more than its use."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def dcm_from_quat(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix R_nb (3×3) of the unit quaternion q = (w, x, y, z): v_ned = R_nb · v_body."""
    return np.array(dcm_rows_from_quat(q))


def dcm_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_nb = Rz(ψ)·Ry(θ)·Rx(φ), written out from the three elementary rotations (SPEC §1)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quaternion:
    """Hamilton product a ⊗ b (rotation b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_normalize(q: Sequence[float]) -> Quaternion:
    """q / |q|; raises ValueError for a zero or non-finite quaternion."""
    w, x, y, z = q
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"cannot normalise quaternion {tuple(q)!r}")
    return (w / norm, x / norm, y / norm, z / norm)


def rotate_body_to_ned(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """R_nb(q) · v for a body FRD vector v (the same rotation as :func:`dcm_from_quat`)."""
    w, x, y, z = q
    vx, vy, vz = v
    return (
        (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - w * z) * vy + 2 * (x * z + w * y) * vz,
        2 * (x * y + w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z - w * x) * vz,
        2 * (x * z - w * y) * vx + 2 * (y * z + w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
    )


def rotate_ned_to_body(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """R_nb(q)ᵀ · v for a NED vector v: :func:`rotate_body_to_ned` of the conjugate quaternion,
    written out (the transpose of :func:`dcm_from_quat`; the same floats, negation is exact)."""
    w, x, y, z = q
    vx, vy, vz = v
    return (
        (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
        2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
        2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
    )


def thesis_to_ned_angles(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Thesis z-up (body y left) Euler angles or torques → NED/FRD: roll kept, pitch/yaw negated."""
    return roll, -pitch, -yaw


def wrap_pi(angle: float) -> float:
    """Angle wrapped to (−π, π]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped
