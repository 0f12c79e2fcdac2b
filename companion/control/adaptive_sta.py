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

Two safeguards of the discrete, actuator-limited implementation (beyond the paper, which is
continuous and unconstrained), both found diverging in the lockstep closed loop (3 m hover in
3 m/s wind: RMS 4.5 m, α pinned at α_max on every axis):

* **α stays in [α_m, α_max]**: one explicit-Euler step of ``α̇ = −ω1√(γ1/2)`` (0.13 per 25 Hz
  step on x, y) crosses α_m and went to α = −0.07, a destabilising negative gain;
* **conditional integration** (clamping anti-windup): while the commanded acceleration
  ``a = a_d − λė + u`` lies outside what the set-point limits let through (tilt: |a_xy| ≤
  g·tan θ_max; thrust range on z) and ``v̇ = −β·sign(s)`` would push it further out, neither
  ``v`` nor α integrates. Without it the tilt limit holds |s| > μ, α and β only grow, ``v``
  winds up, and the hover became a growing 0.2 Hz oscillation of ±8 m.

What remains is not a bug: with Table 4.3 mapped as above, β ≥ λ + 4ε² = 2.83 m/s³ on x, y
(Table 4.1's fixed STA has K2 = 0.25) even at the smallest α, and a super-twisting law with that
integral gain limit-cycles when the acceleration it commands arrives late (ArduCopter's attitude
loop, ATC_INPUT_TC 0.15 s, plus the estimation and 25 Hz sampling). On ``ṡ = u`` behind a
first-order lag τ and a delay d, sampled at 25 Hz
(``tests/unit/test_adaptive_sta_lag.py``),
the peak |e| after 30 s is ≈ 0 ideal but 0.35–0.9 m for τ = 0.2–0.3 s, d = 0–0.2 s, while Table
4.1's STA stays below 0.12 m. The adaptation cannot bring α down in that cycle (|s| never stays
inside μ), so in our loop the law flies a ≈ 0.4–0.9 m limit cycle where the thesis's ideal
simulation had none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.control.sta import SlidingAxis, StaPositionController
from companion.control.super_twisting import SuperTwisting, switch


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
        self.saturated_steps = 0     # updates with the integration frozen (diagnostics)

    def _beta(self, alpha: float) -> float:
        eps = self.gains.beta
        return 2.0 * eps * alpha + self.gains.lambda3 + 4.0 * eps * eps     # β = 2εα + λ + 4ε²

    @property
    def alpha(self) -> float:
        return self._sta.k1

    @property
    def beta(self) -> float:
        return self._sta.k2

    def reset(self, v: float = 0.0) -> None:
        """Initial gains again, the integral state ``v`` at the given value (default 0)."""
        self._sta.reset(v)
        self.saturated_steps = 0
        self._sta.k1 = self.gains.alpha_initial
        self._sta.k2 = self._beta(self.gains.alpha_initial)

    def update(self, s: float, dt: float, bias: float = 0.0,
               bounds: tuple[float, float] = (-math.inf, math.inf)) -> float:
        """The control ``u`` for ``s`` after ``dt`` s. ``bias`` is the rest of the commanded
        quantity (``a = bias + u``) and ``bounds`` what the actuators will let through: while
        ``a`` lies outside them neither ``v`` nor ``α`` integrates (conditional integration,
        see the module docstring); α is kept within [α_m, α_max]."""
        g = self.gains
        sta = self._sta
        sw = switch(s, sta.boundary_layer)
        u = -sta.k1 * abs(s) ** sta.exponent * sw + sta.v
        a = bias + u
        if (a > bounds[1] and sw < 0.0) or (a < bounds[0] and sw > 0.0):   # v̇ = −β·sw pushes out
            self.saturated_steps += 1
            return u
        alpha = sta.k1
        if alpha > g.alpha_min:
            alpha += self._rate * (1.0 if abs(s) > g.mu else -1.0) * dt     # α̇ = ω1√(γ1/2)·sign(|s| − μ)
        else:
            alpha += g.eta * dt                                             # α̇ = η
        alpha = min(max(alpha, g.alpha_min), g.alpha_max)   # one Euler step may cross α_m
        sta.k1 = alpha
        sta.k2 = self._beta(alpha)
        return sta.update(s, dt)


class BoundedAxis(SlidingAxis):
    """A :class:`SlidingAxis` whose adaptive law knows the bounds (m/s²) of the command
    ``a = a_d − λė + u`` that the set-point limits let through, for conditional integration."""

    def __init__(self, lam: float, law: AdaptiveSuperTwisting,
                 bounds: tuple[float, float]) -> None:
        super().__init__(lam, law)
        self.bounds = bounds

    def update(self, x: float, v: float, x_d: float, v_d: float, a_d: float, dt: float) -> float:
        s, known = self.surface(x, v, x_d, v_d, a_d)
        return known + self.law.update(s, dt, known, self.bounds)


class AdaptiveStaController(StaPositionController):
    """Position controller ``adaptive_sta``: the ``sta`` structure (eq 3.52–3.53, 3.59–3.60)
    whose x, y, z sliding axes (λ = Table 4.3 λ1) use :class:`AdaptiveSuperTwisting`.
    ``xy_limit_m_s2`` bounds each horizontal acceleration (the tilt limit: g·tan θ_max) and
    ``z_bounds_m_s2`` the vertical one (NED, from the thrust range); :attr:`gains` gives the
    current (α, β) of each axis for logging."""

    name = "adaptive_sta"

    def __init__(self, mass_kg: float, xy: AdaptiveGains, z: AdaptiveGains,
                 boundary_layer: float = 0.0, xy_limit_m_s2: float = math.inf,
                 z_bounds_m_s2: tuple[float, float] = (-math.inf, math.inf)) -> None:
        self._laws = {"x": AdaptiveSuperTwisting(xy, boundary_layer),
                      "y": AdaptiveSuperTwisting(xy, boundary_layer),
                      "z": AdaptiveSuperTwisting(z, boundary_layer)}
        xy_bounds = (-xy_limit_m_s2, xy_limit_m_s2)
        super().__init__(mass_kg, BoundedAxis(xy.lambda1, self._laws["x"], xy_bounds),
                         BoundedAxis(xy.lambda1, self._laws["y"], xy_bounds),
                         BoundedAxis(z.lambda1, self._laws["z"], z_bounds_m_s2))

    @property
    def gains(self) -> dict[str, tuple[float, float]]:
        return {axis: (law.alpha, law.beta) for axis, law in self._laws.items()}
