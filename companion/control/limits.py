"""Set-point limits: the last stage before a command leaves the companion.

:meth:`SetpointLimits.limit` always returns a finite :class:`AttitudeThrust` inside the limits:

* tilt: the vector (roll, pitch) is scaled so that ``√(φ² + θ²) ≤ max_tilt``. This bounds the
  combined tilt of the thrust axis, ``acos(cosφ·cosθ) ≤ √(φ² + θ²) ≤ max_tilt`` (the
  spherical hypotenuse is shorter than the flat one), and, the set being a disc, any point
  between two allowed commands is allowed too (the rate limit below stays inside);
* thrust in ``[thrust_min_n, thrust_max_n]``; yaw wrapped to (−π, π];
* rate: the (roll, pitch) vector moves by at most ``max_tilt_rate_rad_s·dt`` per call and the
  thrust by at most ``max_thrust_rate_n_s·dt`` (relative to ``previous``; none without it).

Bad input never leaves: a NaN or infinite value in the command or in ``dt`` (or a negative
``dt``) holds ``previous`` (a level hover at ``hover_thrust_n`` if there is none); a
non-finite ``previous`` is treated as absent. Each such call adds one to :attr:`rejected`.
"""

from __future__ import annotations

import math

from companion.control.state import AttitudeThrust
from companion.model.frames import wrap_pi

#: Scale factor margin so that rounding cannot leave a scaled tilt a few ulps outside.
_INSIDE = 1.0 - 1e-12


def _finite(cmd: AttitudeThrust) -> bool:
    return all(math.isfinite(x) for x in (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n))


class SetpointLimits:
    """Tilt (rad), thrust (N) and rate (rad/s, N/s) limits of the attitude/thrust set-point.

    Rates may be ``math.inf`` (no rate limit). Raises ``ValueError`` for inconsistent values.
    """

    def __init__(self, hover_thrust_n: float, thrust_min_n: float, thrust_max_n: float,
                 max_tilt_rad: float = math.radians(30.0),
                 max_tilt_rate_rad_s: float = math.inf,
                 max_thrust_rate_n_s: float = math.inf) -> None:
        if not 0.0 <= thrust_min_n <= hover_thrust_n <= thrust_max_n < math.inf:
            raise ValueError("need 0 ≤ thrust_min_n ≤ hover_thrust_n ≤ thrust_max_n < inf, got "
                             f"{thrust_min_n}, {hover_thrust_n}, {thrust_max_n}")
        if not 0.0 < max_tilt_rad < math.pi / 2.0:
            raise ValueError(f"max_tilt_rad {max_tilt_rad} outside (0, π/2)")
        if not (max_tilt_rate_rad_s > 0.0 and max_thrust_rate_n_s > 0.0):
            raise ValueError("rate limits must be > 0 (math.inf for none)")
        self.hover_thrust_n = hover_thrust_n
        self.thrust_min_n = thrust_min_n
        self.thrust_max_n = thrust_max_n
        self.max_tilt_rad = max_tilt_rad
        self.max_tilt_rate_rad_s = max_tilt_rate_rad_s
        self.max_thrust_rate_n_s = max_thrust_rate_n_s
        self.rejected = 0

    def hover(self, yaw_rad: float = 0.0) -> AttitudeThrust:
        """Level hover at ``yaw_rad`` (0 if not finite): the fallback set-point."""
        return AttitudeThrust(0.0, 0.0, wrap_pi(yaw_rad) if math.isfinite(yaw_rad) else 0.0,
                              self.hover_thrust_n)

    def _clip(self, cmd: AttitudeThrust) -> AttitudeThrust:
        roll, pitch = cmd.roll_rad, cmd.pitch_rad
        tilt = math.hypot(roll, pitch)
        if tilt > self.max_tilt_rad:
            k = self.max_tilt_rad / tilt * _INSIDE
            roll, pitch = roll * k, pitch * k
        thrust = min(max(cmd.thrust_n, self.thrust_min_n), self.thrust_max_n)
        return AttitudeThrust(roll, pitch, wrap_pi(cmd.yaw_rad), thrust)

    def _rate_limit(self, cmd: AttitudeThrust, prev: AttitudeThrust, dt: float) -> AttitudeThrust:
        roll, pitch, thrust = cmd.roll_rad, cmd.pitch_rad, cmd.thrust_n
        if math.isfinite(self.max_tilt_rate_rad_s):
            step = self.max_tilt_rate_rad_s * dt
            d_roll, d_pitch = roll - prev.roll_rad, pitch - prev.pitch_rad
            moved = math.hypot(d_roll, d_pitch)
            if moved > step:
                k = step / moved
                roll, pitch = prev.roll_rad + d_roll * k, prev.pitch_rad + d_pitch * k
        if math.isfinite(self.max_thrust_rate_n_s):
            step = self.max_thrust_rate_n_s * dt
            thrust = min(max(thrust, prev.thrust_n - step), prev.thrust_n + step)
        return AttitudeThrust(roll, pitch, cmd.yaw_rad, thrust)

    def limit(self, cmd: AttitudeThrust, previous: AttitudeThrust | None,
              dt: float) -> AttitudeThrust:
        """``cmd`` made safe: clipped to the limits and rate-limited from ``previous`` over
        ``dt`` seconds (see the module docstring for bad input)."""
        bad = False
        if previous is not None and not _finite(previous):
            bad, previous = True, None
        if previous is not None:
            previous = self._clip(previous)
        if not (_finite(cmd) and math.isfinite(dt) and dt >= 0.0):
            self.rejected += 1
            return previous if previous is not None else self.hover(cmd.yaw_rad)
        out = self._clip(cmd)
        if previous is not None:
            out = self._clip(self._rate_limit(out, previous, dt))
        if bad:
            self.rejected += 1
        return out
