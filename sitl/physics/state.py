"""The simulator's ground truth at one instant: what sensors measure and what logs score against.

Frames: position and velocity in NED about the home origin (m, m/s); attitude as the unit
quaternion (w, x, y, z) rotating body FRD into NED; rates in body FRD (rad/s); specific force
in body FRD (m/s², what an ideal accelerometer reads: ≈ [0, 0, -9.81] at rest).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TruthState:
    """Rigid-body truth after a simulator step (see module docstring for frames and units)."""

    t: float
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    rates_body: tuple[float, float, float]
    specific_force_body: tuple[float, float, float]
    on_ground: bool


@dataclass(frozen=True, slots=True)
class MotorTruth:
    """Per-motor truth (index 0 = motor 1 of the vehicle's own numbering).

    ``pwm_us`` is the commanded PWM, ``healthy_thrust_n`` what a healthy motor would give for its
    lagged command, ``effectiveness`` the motor's l_i (SPEC §6, 0 = complete failure: the
    fraction of the healthy drive torque and current it gives), ``thrust_n`` what the rotor
    gives and ``speed_rad_s`` its actual speed (a failed rotor coasts down, see
    :mod:`sitl.physics.plant`).
    """

    pwm_us: tuple[float, ...]
    healthy_thrust_n: tuple[float, ...]
    thrust_n: tuple[float, ...]
    effectiveness: tuple[float, ...]
    speed_rad_s: tuple[float, ...]
