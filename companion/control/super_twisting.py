"""The super-twisting primitive (Levant's STA, thesis §3.4.2.2, eq 3.41–3.43) and the signed
power / saturation helpers shared by every sliding-mode law and the wind observer.

Standard form, the relative-degree-one control of a sliding variable ``s``::

    u = −K1·|s|^½·sat(s/ε) + v ,   v̇ = −K2·sat(s/ε)                 (eq 3.41, 3.43)

``sat`` is eq 4.28; ε = 0 gives the discontinuous ``sign`` of the thesis. The exponents are
parameters so that the smooth second-order law of ch4 (``|s|^⅔`` and ``|s|^⅓``, eq 4.24–4.27)
reuses the same primitive. ``v`` integrates the gain with the switching term, so the gains may
change between steps (the adaptive STA does): with constant gains ``v = −K2·∫sat(s/ε)dt``.
The units of ``u`` are those of ``ṡ``.
"""

from __future__ import annotations


def switch(x: float, boundary_layer: float) -> float:
    """``sat(x/ε)`` of eq 4.28 with ε = ``boundary_layer`` (clipped to ±1); ``sign(x)`` when
    ε = 0 (``sign(0) = 0``)."""
    if boundary_layer > 0.0:
        r = x / boundary_layer
        return 1.0 if r > 1.0 else -1.0 if r < -1.0 else r
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0


def signed_power(x: float, exponent: float, boundary_layer: float) -> float:
    """``|x|^exponent · sat(x/ε)`` (``sign`` when ε = 0)."""
    return abs(x) ** exponent * switch(x, boundary_layer)


class SuperTwisting:
    """``u = −k1·|s|^p·sat(s/ε) + v``, ``v̇ = −k2·|s|^q·sat(s/ε)`` (explicit Euler).

    Defaults p = ½, q = 0 are Levant's STA (eq 3.41–3.43). ``k1``, ``k2`` may be reassigned
    between updates. ``v`` is the integral state (units of ``u``); ε = ``boundary_layer``
    (units of ``s``).
    """

    def __init__(self, k1: float, k2: float, boundary_layer: float = 0.0,
                 exponent: float = 0.5, integral_exponent: float = 0.0) -> None:
        self.k1 = k1
        self.k2 = k2
        self.boundary_layer = boundary_layer
        self.exponent = exponent
        self.integral_exponent = integral_exponent
        self.v = 0.0

    def reset(self, v: float = 0.0) -> None:
        """Set the integral state to ``v`` (units of ``u``; default: forget it)."""
        self.v = v

    def update(self, s: float, dt: float) -> float:
        """The control ``u`` for the sliding variable ``s`` after a step of ``dt`` seconds."""
        sw = switch(s, self.boundary_layer)
        a = abs(s)
        u = -self.k1 * a ** self.exponent * sw + self.v                       # eq 3.43 ζ̇1
        self.v -= self.k2 * a ** self.integral_exponent * sw * dt          # eq 3.43 ζ̇2
        return u
