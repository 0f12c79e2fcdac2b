"""Rotor maps: motor PWM command → rotor thrust, reaction torque and speed (SPEC §2).

Every vehicle is commanded in PWM microseconds, as ArduPilot's SERVO outputs are; a rotor map
turns the (lagged) PWM into the steady-state thrust ``f`` (N, along −z_body), the magnitude of
the reaction torque ``τ`` (N·m, its sign comes from the motor's spin direction) and the rotor
speed ``ω`` (rad/s). PWM at or below ``pwm_min_us`` means a stopped motor (0 thrust).

Two maps exist:

* :class:`QuadraticRotor` — ``f = K_f·ω²``, ``τ = K_t·ω²`` (eq 2.11, 2.19) with the rotor
  speed linear in throttle, ``ω = ω_max·(PWM − PWM_min)/(PWM_max − PWM_min)``; ``ω_max`` follows
  from the per-motor thrust limit, ``f_max = K_f·ω_max²``. (Modulo-X8, DJI S500.)
* :class:`PolynomialRotor` — the Tarot 650's identified cubic polynomials in ``u = PWM/1000``
  (eq 2.27–2.29, without the thesis's /100: SPEC §2), ``ω`` from ``f = f_max·(ω/ω_max)²``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class QuadraticRotor:
    """Rotor with ``f = K_f·ω²`` and ``τ = K_t·ω²`` and ω linear in the PWM command."""

    k_f: float            # thrust factor K_f, N·s²/rad²
    k_t: float            # drag (reaction torque) factor K_t, N·m·s²/rad²
    f_max_n: float        # thrust at full command, N
    pwm_min_us: float
    pwm_max_us: float
    omega_max_rad_s: float = field(init=False)   # ω at full command: f_max = K_f·ω_max²

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega_max_rad_s", math.sqrt(self.f_max_n / self.k_f))

    def _throttle(self, pwm_us: float) -> float:
        span = self.pwm_max_us - self.pwm_min_us
        return min(1.0, max(0.0, (pwm_us - self.pwm_min_us) / span))

    def speed_rad_s(self, pwm_us: float) -> float:
        """Rotor speed ω (rad/s) for a PWM command (µs)."""
        return self.omega_max_rad_s * self._throttle(pwm_us)

    def thrust_n(self, pwm_us: float) -> float:
        """Thrust f = K_f·ω² (eq 2.11), N."""
        omega = self.speed_rad_s(pwm_us)
        return self.k_f * omega * omega

    def torque_nm(self, pwm_us: float) -> float:
        """Reaction torque magnitude τ = K_t·ω² (eq 2.19), N·m."""
        omega = self.speed_rad_s(pwm_us)
        return self.k_t * omega * omega

    def outputs(self, pwm_us: float) -> tuple[float, float, float]:
        """(thrust N, reaction torque N·m, speed rad/s) for one PWM: the plant's per-step call."""
        omega = self.speed_rad_s(pwm_us)
        omega2 = omega * omega
        return self.k_f * omega2, self.k_t * omega2, omega

    def pwm_for_thrust(self, thrust_n: float) -> float:
        """The PWM (µs) that gives ``thrust_n`` (clamped to [0, f_max])."""
        f = min(self.f_max_n, max(0.0, thrust_n))
        throttle = math.sqrt(f / self.f_max_n)
        return self.pwm_min_us + throttle * (self.pwm_max_us - self.pwm_min_us)

    def torque_per_thrust_m(self, thrust_n: float) -> float:
        """κ = τ/f, the yaw moment arm of the reaction torque (K_t/K_f, constant here), m."""
        return self.k_t / self.k_f


def _cubic(c: tuple[float, float, float, float], u: float) -> float:
    return ((c[0] * u + c[1]) * u + c[2]) * u + c[3]


@dataclass(frozen=True, slots=True)
class PolynomialRotor:
    """Rotor identified as cubic polynomials of ``u = PWM/1000`` (Tarot 650, eq 2.27–2.29).

    ``thrust_poly`` and ``torque_poly`` are (a3, a2, a1, a0), highest power first.
    """

    thrust_poly: tuple[float, float, float, float]
    torque_poly: tuple[float, float, float, float]
    omega_max_rad_s: float
    pwm_min_us: float
    pwm_max_us: float
    f_max_n: float = field(init=False)   # thrust at full command, N

    def __post_init__(self) -> None:
        object.__setattr__(self, "f_max_n", self.thrust_n(self.pwm_max_us))

    def _u(self, pwm_us: float) -> float:
        return min(self.pwm_max_us, pwm_us) / 1000.0

    def thrust_n(self, pwm_us: float) -> float:
        """f(u) = −1.4736u³ + 11.0691u² − 16.7074u + 7.3007 (eq 2.27, SPEC §2), N; 0 when stopped."""
        if pwm_us <= self.pwm_min_us:
            return 0.0
        return max(0.0, _cubic(self.thrust_poly, self._u(pwm_us)))

    def torque_nm(self, pwm_us: float) -> float:
        """τ(u) = −0.0905u³ + 0.4771u² − 0.679u + 0.3045 (eq 2.28, SPEC §2), N·m; 0 when stopped."""
        if pwm_us <= self.pwm_min_us:
            return 0.0
        return max(0.0, _cubic(self.torque_poly, self._u(pwm_us)))

    def speed_rad_s(self, pwm_us: float) -> float:
        """ω = ω_max·√(f/f_max): rotor speed implied by the quadratic thrust law, rad/s."""
        return self.omega_max_rad_s * math.sqrt(self.thrust_n(pwm_us) / self.f_max_n)

    def outputs(self, pwm_us: float) -> tuple[float, float, float]:
        """(thrust N, reaction torque N·m, speed rad/s) for one PWM: the plant's per-step call."""
        if pwm_us <= self.pwm_min_us:
            return 0.0, 0.0, 0.0
        # _u, _cubic and max(0, ·) inlined as comparisons (the same values): the hot path
        pwm_max = self.pwm_max_us
        u = (pwm_us if pwm_us < pwm_max else pwm_max) / 1000.0
        a3, a2, a1, a0 = self.thrust_poly
        b3, b2, b1, b0 = self.torque_poly
        f = ((a3 * u + a2) * u + a1) * u + a0                    # eq 2.27
        tau = ((b3 * u + b2) * u + b1) * u + b0                  # eq 2.28
        f = f if f > 0.0 else 0.0
        tau = tau if tau > 0.0 else 0.0
        return f, tau, self.omega_max_rad_s * math.sqrt(f / self.f_max_n)

    def pwm_for_thrust(self, thrust_n: float) -> float:
        """Inverse of :meth:`thrust_n` by bisection (the cubic is monotonic on [PWM_min, PWM_max])."""
        if thrust_n <= 0.0:
            return self.pwm_min_us
        lo, hi = self.pwm_min_us, self.pwm_max_us
        if thrust_n >= self.f_max_n:
            return hi
        for _ in range(40):  # 1000 µs / 2**40: far below a microsecond
            mid = 0.5 * (lo + hi)
            if self.thrust_n(mid) < thrust_n:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def torque_per_thrust_m(self, thrust_n: float) -> float:
        """κ = τ/f at the PWM that gives ``thrust_n``, m (used to linearise B about hover)."""
        pwm = self.pwm_for_thrust(thrust_n)
        return self.torque_nm(pwm) / self.thrust_n(pwm)


RotorMap = QuadraticRotor | PolynomialRotor
