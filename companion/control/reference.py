"""The reference a position controller tracks at one instant: position, velocity and
acceleration feed-forward in local NED (m, m/s, m/s²) and the yaw (rad, NED: 0 = north,
positive clockwise seen from above)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _zeros() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class Reference:
    """Desired state at one instant (local NED, SI)."""

    position_ned: np.ndarray
    velocity_ned: np.ndarray = field(default_factory=_zeros)
    acceleration_ned: np.ndarray = field(default_factory=_zeros)
    yaw_rad: float = 0.0

    @classmethod
    def hold(cls, position_ned, yaw_rad: float = 0.0) -> "Reference":
        """A set-point: hold `position_ned` with zero velocity and acceleration."""
        return cls(np.asarray(position_ned, dtype=float), yaw_rad=yaw_rad)
