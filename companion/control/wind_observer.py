"""Horizontal wind-force observer of thesis §4.3 (eq 4.23, discretised as eq 4.15).

Per horizontal axis the velocity-tracking sliding variable obeys ``ṡ = U + b`` with ``U`` the
known input and ``b = F/m`` the unknown wind acceleration (eq 4.20–4.21, SPEC §5). A
second-order Levant robust differentiator driven by ``U`` estimates ``b``::

    ż0 = v0 + U,  v0 = −α0·|z0 − s|^⅔·sat((z0 − s)/ε) + z1
    ż1 = v1,      v1 = −α1·|z1 − v0|^½·sat((z1 − v0)/ε) + z2
    ż2 = −α2·sat((z2 − v1)/ε)
    F̂ = m·z1                                                      (eq 4.23)

``sat(x/ε)`` replaces the thesis's ``sign`` (eq 4.28, ε = 0 gives ``sign`` back). The five
variables are advanced together from their previous values by explicit Euler exactly as eq
4.15: ``z0(k+1) = z0(k) + (v0(k) + U(k))·Δt``, ``v0(k+1) = −α0·|z0(k) − s(k)|^⅔·… + z1(k)``
and so on, all starting at 0 (or, for a hand-over in flight, at the equilibrium of a given
force: :meth:`WindObserver.reset`). Estimates with ``|F̂| < deadband`` (0.05 N, §4.4) read as
0. Forces are in N along NED x (north) and y (east).

**Gains for an airframe** (beyond the thesis, issue 18). Eq 4.23 is Levant's second-order
robust differentiator; for a disturbance whose second derivative is bounded by ``L``
(|b̈| ≤ L, m/s⁴: the thesis's Lipschitz hypothesis on ḃ, §4.3) Levant (2003, Int. J. Control
76:924) gives ``α0 = 2·L^⅓, α1 = 1.5·L^½, α2 = 1.1·L`` (:func:`levant_gains`; Table 4.2 sits
near L ≈ 0.05–0.1). Two numbers follow from L, both measured by stepping eq 4.15
(:func:`step_response`): the lag to a step Δb of the wind acceleration, which by the error
system's homogeneity is ``T1·√(Δb/L)``, and the chattering that explicit Euler at the control
period Δt leaves in the estimate, ``c·L·Δt²`` peak to peak (Levant 2003, Theorem 5: the
accuracy of z1 is of order L·Δt²), ``c`` = :func:`unit_chattering`. The rule
(:func:`gains_for_sampling`): the fastest observer whose sampled chattering stays within a
given amplitude, ``L = chattering / (c·Δt²)``. Velocity noise adds to that chattering (of
order L^⅓·ε^⅔, ε the noise amplitude) and is measured in flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

from companion.control.super_twisting import signed_power, switch


@dataclass(frozen=True)
class ObserverGains:
    """α0, α1, α2 of eq 4.23 for one axis (Table 4.2), for s in m/s and U in m/s²."""

    alpha0: float
    alpha1: float
    alpha2: float


#: Levant's (2003) λ's of the second-order differentiator: α0, α1, α2 = λ·L^⅓, L^½, L
LEVANT_LAMBDAS = (2.0, 1.5, 1.1)
#: the lag of :func:`step_response` ends when |z1 − b| first comes within this fraction
CAUGHT_FRACTION = 0.1


def levant_gains(lipschitz_m_s4: float) -> ObserverGains:
    """α0, α1, α2 for |b̈| ≤ ``lipschitz_m_s4`` (module docstring)."""
    l0, l1, l2 = LEVANT_LAMBDAS
    return ObserverGains(l0 * lipschitz_m_s4 ** (1.0 / 3.0), l1 * math.sqrt(lipschitz_m_s4),
                         l2 * lipschitz_m_s4)


def step_response(gains: ObserverGains, step_m_s2: float, dt: float,
                  boundary_layer: float = 0.0, duration_s: float = 20.0) -> tuple[float, float]:
    """Eq 4.23 stepped as eq 4.15 every ``dt`` s from rest (U = 0) when b steps to
    ``step_m_s2``: (lag s until |z1 − b| ≤ :data:`CAUGHT_FRACTION`·step, ``inf`` if never;
    peak-to-peak of z1 − b over the second half of ``duration_s``, m/s²)."""
    d = _Differentiator(gains, boundary_layer)
    s, lag = 0.0, math.inf
    late: list[float] = []
    n = int(round(duration_s / dt))
    for k in range(1, n + 1):
        s += step_m_s2 * dt                          # ṡ = b: the velocity the step drives
        error = d.update(s, 0.0, dt) - step_m_s2
        if lag == math.inf and abs(error) <= CAUGHT_FRACTION * abs(step_m_s2):
            lag = k * dt
        if k > n // 2:
            late.append(error)
    return lag, max(late) - min(late)


@cache
def unit_chattering() -> float:
    """``c``: the peak-to-peak chattering of :func:`step_response` for ``levant_gains(1)``,
    over L·Δt² (at Δt = 10 ms)."""
    dt = 0.01
    return step_response(levant_gains(1.0), 1.0, dt)[1] / dt ** 2


def gains_for_sampling(dt: float, chattering_m_s2: float) -> ObserverGains:
    """The rule of the module docstring: Levant gains for the largest L whose chattering at
    the control period ``dt`` (s) is ``chattering_m_s2`` peak to peak (m/s²)."""
    if dt <= 0.0 or chattering_m_s2 <= 0.0:
        raise ValueError("control period and chattering must be positive")
    return levant_gains(chattering_m_s2 / (unit_chattering() * dt ** 2))


class _Differentiator:
    """Eq 4.23 on one axis, stepped as eq 4.15; ``z1`` estimates ``b = F/m`` (m/s²)."""

    def __init__(self, gains: ObserverGains, boundary_layer: float) -> None:
        self.a0, self.a1, self.a2 = gains.alpha0, gains.alpha1, gains.alpha2
        self.eps = boundary_layer
        self.reset()

    def reset(self, b: float = 0.0, s: float = 0.0) -> None:
        """Start at the equilibrium of eq 4.23 for ``ṡ = U + b`` with ``s`` at rest:
        ``z0 = s``, ``z1 = v0 = b``, ``z2 = v1 = 0`` (all 0 by default)."""
        self.z0, self.z1, self.v0 = s, b, b
        self.z2 = self.v1 = 0.0

    def update(self, s: float, u: float, dt: float) -> float:
        z0, z1, z2, v0, v1 = self.z0, self.z1, self.z2, self.v0, self.v1
        eps = self.eps
        self.z0 = z0 + (v0 + u) * dt                                             # eq 4.15 line 1
        self.v0 = -self.a0 * signed_power(z0 - s, 2.0 / 3.0, eps) + z1           # line 2
        self.z1 = z1 + v1 * dt                                                   # line 3
        self.v1 = -self.a1 * signed_power(z1 - v0, 0.5, eps) + z2                # line 4
        self.z2 = z2 - self.a2 * switch(z2 - v1, eps) * dt                       # line 5
        return self.z1


class WindObserver:
    """Estimate of the horizontal wind force (N, NED x/y) from the sliding variables and the
    known inputs of both axes (eq 4.23). ``mass_kg`` turns ``z1`` into a force."""

    def __init__(self, mass_kg: float, x: ObserverGains, y: ObserverGains,
                 boundary_layer: float, deadband_n: float) -> None:
        self.mass_kg = mass_kg
        self.deadband_n = deadband_n
        self._x = _Differentiator(x, boundary_layer)
        self._y = _Differentiator(y, boundary_layer)
        self.force_n = (0.0, 0.0)

    def reset(self, force_n: tuple[float, float] = (0.0, 0.0),
              s: tuple[float, float] = (0.0, 0.0)) -> None:
        """Forget the estimate, or start from ``force_n`` (N, NED x/y) with the sliding
        variables at ``s`` (m/s): the differentiators at their equilibrium, so that the first
        updates keep ``force_n`` if it is right (a bumpless hand-over)."""
        m = self.mass_kg
        self._x.reset(force_n[0] / m, s[0])
        self._y.reset(force_n[1] / m, s[1])
        self.force_n = (self._deadband(force_n[0] / m), self._deadband(force_n[1] / m))

    def _deadband(self, b: float) -> float:
        f = self.mass_kg * b                                                     # F̂ = m·z1
        return 0.0 if abs(f) < self.deadband_n else f                            # §4.4 threshold

    def update(self, s_x: float, s_y: float, u_x: float, u_y: float, dt: float) -> tuple[float, float]:
        """Advance one control period ``dt`` (s) with the sliding variables ``s`` (m/s) and the
        known inputs ``u`` (m/s², the ``U`` of eq 4.21); returns and stores :attr:`force_n`."""
        self.force_n = (self._deadband(self._x.update(s_x, u_x, dt)),
                        self._deadband(self._y.update(s_y, u_y, dt)))
        return self.force_n
