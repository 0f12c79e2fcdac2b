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
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.control.super_twisting import signed_power, switch


@dataclass(frozen=True)
class ObserverGains:
    """α0, α1, α2 of eq 4.23 for one axis (Table 4.2), for s in m/s and U in m/s²."""

    alpha0: float
    alpha1: float
    alpha2: float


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
