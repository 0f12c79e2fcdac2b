"""Adaptive-gain super-twisting comparator of thesis §4.4.1 (its ref [122]): the controller of
Y. Shtessel, M. Taleb, F. Plestan, "A novel adaptive-gain supertwisting sliding mode
controller: methodology and application", Automatica 48 (2012) 759–769, and the
``adaptive_sta`` position controller.

The law (their eq 12–14), on a sliding variable ``s`` with ``ṡ = u + w``::

    u = −α·|s|^½·sign(s) + v,          v̇ = −β·sign(s)
    α̇ = ω1·√(γ1/2)·sign(|s| − μ)   if α > α_m,   else  α̇ = η
    β = 2·ε·α + λ + 4·ε²

The gains grow while ``|s|`` stays outside the band μ and shrink inside it, so they settle
near the smallest value that keeps the sliding mode (no over-estimation of the perturbation).

Mapping of the thesis's Table 4.3 (SPEC §5) onto these parameters — the thesis does not give
it, this is our reading, chosen so that every entry has one role and the units fit:

    Table 4.3   paper   role
    λ1          —       slope of the sliding surface s = ė + λ1·e (1/s), as λ of Table 4.1
    ω           ω1      adaptation rate of α
    λ2          γ1      adaptation rate of α (α̇ = ω1·√(γ1/2))
    η           η       growth rate of α while α ≤ α_m
    λ3          λ       constant part of β
    β           ε       coupling of β to α (β = 2εα + λ + 4ε²)

Not in the table, chosen and kept in the config: μ (band, m/s), α_m (floor), the initial α
and an upper bound α_max (a flight-software safeguard the paper does not need). With the
sliding axes of :mod:`companion.control.sta` the controller is the ``sta`` structure with
adaptive gains on x, y and z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.control.sta import SlidingAxis, StaPositionController
from companion.control.super_twisting import SuperTwisting


@dataclass(frozen=True)
class AdaptiveGains:
    """One axis: Table 4.3 entries (names of the thesis) and the chosen extras (see module)."""

    lambda1: float
    omega: float
    lambda2: float
    eta: float
    lambda3: float
    beta: float
    mu: float
    alpha_min: float
    alpha_max: float
    alpha_initial: float


class AdaptiveSuperTwisting:
    """Shtessel–Taleb–Plestan adaptive STA on one sliding variable, explicit Euler; the
    :class:`SuperTwisting` primitive with gains k1 = α(t), k2 = β(t). ``boundary_layer``
    replaces ``sign`` by ``sat(s/ε)`` in the control (0 keeps ``sign``)."""

    def __init__(self, gains: AdaptiveGains, boundary_layer: float = 0.0) -> None:
        self.gains = gains
        self._rate = gains.omega * math.sqrt(gains.lambda2 / 2.0)    # ω1·√(γ1/2)
        self._sta = SuperTwisting(gains.alpha_initial, self._beta(gains.alpha_initial),
                                  boundary_layer)

    def _beta(self, alpha: float) -> float:
        eps = self.gains.beta
        return 2.0 * eps * alpha + self.gains.lambda3 + 4.0 * eps * eps     # β = 2εα + λ + 4ε²

    @property
    def alpha(self) -> float:
        return self._sta.k1

    @property
    def beta(self) -> float:
        return self._sta.k2

    def reset(self) -> None:
        self._sta.reset()
        self._sta.k1 = self.gains.alpha_initial
        self._sta.k2 = self._beta(self.gains.alpha_initial)

    def update(self, s: float, dt: float) -> float:
        g = self.gains
        alpha = self._sta.k1
        if alpha > g.alpha_min:
            alpha += self._rate * (1.0 if abs(s) > g.mu else -1.0) * dt     # α̇ = ω1√(γ1/2)·sign(|s| − μ)
        else:
            alpha += g.eta * dt                                             # α̇ = η
        alpha = min(alpha, g.alpha_max)
        self._sta.k1 = alpha
        self._sta.k2 = self._beta(alpha)
        return self._sta.update(s, dt)


class AdaptiveStaController(StaPositionController):
    """Position controller ``adaptive_sta``: the ``sta`` structure (eq 3.52–3.53, 3.59–3.60)
    whose x, y, z sliding axes (λ = Table 4.3 λ1) use :class:`AdaptiveSuperTwisting`.
    :attr:`gains` gives the current (α, β) of each axis for logging."""

    name = "adaptive_sta"

    def __init__(self, mass_kg: float, xy: AdaptiveGains, z: AdaptiveGains,
                 boundary_layer: float = 0.0) -> None:
        self._laws = {"x": AdaptiveSuperTwisting(xy, boundary_layer),
                      "y": AdaptiveSuperTwisting(xy, boundary_layer),
                      "z": AdaptiveSuperTwisting(z, boundary_layer)}
        super().__init__(mass_kg, SlidingAxis(xy.lambda1, self._laws["x"]),
                         SlidingAxis(xy.lambda1, self._laws["y"]),
                         SlidingAxis(z.lambda1, self._laws["z"]))

    @property
    def gains(self) -> dict[str, tuple[float, float]]:
        return {axis: (law.alpha, law.beta) for axis, law in self._laws.items()}
