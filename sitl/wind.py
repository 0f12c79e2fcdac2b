"""The simulator's wind (SPEC §3): steady wind, Dryden turbulence, 1−cos gusts and a direct force.

This module owns the air mass the plant flies through. A scenario or world file gives it as a
``[wind]`` table (read by :func:`load_wind`); :class:`WindModel` turns it, once per plant step,
into the air velocity at the vehicle (NED, m/s; the plant's drag uses ``v_air = v − v_wind``,
SPEC §2) and an external force (NED, N) added to the rigid body as ``F_wind``.

Steady wind, meteorological direction (``steady_from_deg`` is where the wind comes *from*,
0 = from the north, 90 = from the east), so the air moves towards the opposite bearing::

    v_s = −V_s · [cos χ_from, sin χ_from, 0]                       (NED)

Gusts (SPEC §3, 1−cos shape), each horizontal with its own direction, for t0 ≤ t < t0 + d::

    v_g = A/2 · (1 − cos(2π (t − t0)/d)) · (−[cos χ_from, sin χ_from, 0])

so the gust is zero at its edges and reaches ``A`` at mid-gust.

Turbulence (SPEC §3, Dryden form of MIL-F-8785C; MIL-HDBK-1797 writes the same spectra with
2·L_v, 2·L_w in place of this file's L_v, L_w). With Ω the spatial frequency (rad/m) and the
frozen-turbulence hypothesis ω = V·Ω, the components along the mean-wind axes (u along the
direction the mean wind blows, v horizontal to its right, w down) have the spectra::

    Φ_u(Ω) = σ² · (2L_u/π) · 1 / (1 + (L_u Ω)²)
    Φ_v(Ω) = σ² · (L_v/π) · (1 + 3(L_v Ω)²) / (1 + (L_v Ω)²)²     (Φ_w: same with L_w)

i.e. the shaping filters ``H_u = 1/(1 + τ_u s)`` (first order) and ``H_v = (1 + √3 τ_v s)/(1 +
τ_v s)²`` (second order) with ``τ = L/V``, each scaled so that the output's standard deviation
is σ. The intensity σ = ``turbulence_sigma_m_s`` applies to all three components. Length scales:
``turbulence_length_m`` when given (L_u = L_v = L_w, the form MIL-F-8785C uses above 2000 ft);
otherwise the low-altitude model of MIL-F-8785C from the altitude above ground h (in feet,
clamped to the model's range [10, 1000] ft)::

    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2

The filter's airspeed is ``V = max(airspeed, V_s, turbulence_min_airspeed_m_s)``: a hovering
multirotor in calm air has no airspeed, and V → 0 would freeze the turbulence (τ → ∞).

Discretisation (exact, so the statistics do not depend on the plant step dt). Realise H_v as
two cascaded first-order lags driven by white noise, ``x1 = 1/(1+τs)·n``, ``x2 = 1/(1+τs)·x1``,
output ``(√3·x1 + (1 − √3)·x2)/√2``; with the noise intensity chosen so that var(x1) = 1 the
stationary state covariance is ``P∞ = [[1, ½], [½, ½]]`` whatever τ, and the output variance is
1. Over one step with h = dt/τ the exact transition is ``Φ = e^(−h)·[[1, 0], [h, 1]]`` and the
exact process-noise covariance is ``Q = P∞ − Φ P∞ Φᵀ``::

    Q11 = 1 − e^(−2h),   Q12 = (1 − e^(−2h)(1 + 2h))/2,
    det Q = e^(−2h)·(sinh h − h)·(sinh h + h)

sampled through its Cholesky factor with unit normal draws. H_u is the first state alone
(``x1``, a first-order Gauss–Markov process). V (and, for the low-altitude model, L) are taken
as constant over a step; because P∞ does not depend on τ, a change of airspeed or altitude
leaves the turbulence statistically stationary. The state starts drawn from P∞, so the output
is stationary from t = 0. Normal draws come in pre-generated blocks from the ``rng`` the model
is given, so a seed fixes the whole wind history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import ConfigTable

_FT_M = 0.3048
_LOW_ALTITUDE_FT = (10.0, 1000.0)
_SQRT3 = math.sqrt(3.0)
_LATERAL_X1 = _SQRT3 / math.sqrt(2.0)
_LATERAL_X2 = (1.0 - _SQRT3) / math.sqrt(2.0)
_NOISE_BLOCK_STEPS = 4096
# below this h the series of sinh h − h is exact to rounding (truncation ~ h^13/13!)
_SINH_SERIES_MAX_H = 0.5


@dataclass(frozen=True)
class Gust:
    """A horizontal 1−cos gust: starts at ``start_s`` (s), lasts ``duration_s`` (s), peaks at
    ``amplitude_m_s`` (m/s) at mid-gust, blowing from ``from_deg`` (meteorological, deg)."""

    start_s: float
    duration_s: float
    amplitude_m_s: float
    from_deg: float


@dataclass(frozen=True)
class WindConfig:
    """The ``[wind]`` table of a scenario or world (module docstring for the model).

    ``turbulence_length_m = None`` selects the MIL-F-8785C low-altitude length scales from the
    altitude. ``force_n`` is a direct external force in NED (N), ramped linearly from zero at
    t = 0 to its full value at ``force_ramp_s`` (0 = applied at once). The defaults are calm air.
    """

    steady_speed_m_s: float = 0.0
    steady_from_deg: float = 0.0
    turbulence_sigma_m_s: float = 0.0
    turbulence_length_m: float | None = None
    turbulence_min_airspeed_m_s: float = 1.0
    gusts: tuple[Gust, ...] = ()
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force_ramp_s: float = 0.0


_CALM = WindConfig()


def load_wind(table: ConfigTable) -> WindConfig:
    """Read a ``[wind]`` table; any bad or unknown key raises a ConfigError naming it.

    Keys (all optional): ``steady_speed_m_s`` [0, 50], ``steady_from_deg`` [0, 360],
    ``turbulence_sigma_m_s`` [0, 20], ``turbulence_length_m`` (0, 2000],
    ``turbulence_min_airspeed_m_s`` (0, 50], ``force_n`` = [Fx, Fy, Fz] each in [-100, 100],
    ``force_ramp_s`` [0, 3600], and ``[[wind.gusts]]`` tables with ``start_s`` ≥ 0,
    ``duration_s`` (0, 3600], ``amplitude_m_s`` [0, 50], ``from_deg`` [0, 360].
    """
    gusts = []
    for g in table.tables("gusts"):
        gusts.append(Gust(
            start_s=g.number("start_s", 0.0),
            duration_s=g.number("duration_s", 0.0, 3600.0, lo_open=True),
            amplitude_m_s=g.number("amplitude_m_s", 0.0, 50.0),
            from_deg=g.number("from_deg", 0.0, 360.0),
        ))
        g.finish()
    length = (table.number("turbulence_length_m", 0.0, 2000.0, lo_open=True)
              if table.has("turbulence_length_m") else None)
    cfg = WindConfig(
        steady_speed_m_s=table.number("steady_speed_m_s", 0.0, 50.0,
                                      default=_CALM.steady_speed_m_s),
        steady_from_deg=table.number("steady_from_deg", 0.0, 360.0,
                                     default=_CALM.steady_from_deg),
        turbulence_sigma_m_s=table.number("turbulence_sigma_m_s", 0.0, 20.0,
                                          default=_CALM.turbulence_sigma_m_s),
        turbulence_length_m=length,
        turbulence_min_airspeed_m_s=table.number(
            "turbulence_min_airspeed_m_s", 0.0, 50.0, lo_open=True,
            default=_CALM.turbulence_min_airspeed_m_s),
        gusts=tuple(gusts),
        force_n=table.vector("force_n", 3, -100.0, 100.0, default=_CALM.force_n),
        force_ramp_s=table.number("force_ramp_s", 0.0, 3600.0, default=_CALM.force_ramp_s),
    )
    table.finish()
    return cfg


def _toward_unit(from_deg: float) -> tuple[float, float]:
    """Horizontal NED unit vector the air moves along when the wind comes from ``from_deg``."""
    rad = math.radians(from_deg)
    return -math.cos(rad), -math.sin(rad)


def low_altitude_lengths_m(altitude_m: float) -> tuple[float, float]:
    """MIL-F-8785C low-altitude length scales (L_u = L_v, L_w) in m at ``altitude_m`` AGL."""
    h_ft = min(max(altitude_m / _FT_M, _LOW_ALTITUDE_FT[0]), _LOW_ALTITUDE_FT[1])
    return h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * _FT_M, h_ft * _FT_M


def _step_coefficients(h: float) -> tuple[float, float, float, float]:
    """Exact one-step coefficients ``(e^-h, L11, L21, L22)`` (Cholesky of Q) over h = dt/τ.

    See the module docstring; L22 = sqrt(det Q / Q11) with det Q in its product form, and
    sinh h − h from its Taylor series for small h, so no term loses precision for h → 0.
    """
    a = math.exp(-h)
    q11 = -math.expm1(-2.0 * h)
    q12 = 0.5 * (q11 - 2.0 * h * a * a)
    if h < _SINH_SERIES_MAX_H:
        h2 = h * h
        sinh_minus_h = h * h2 / 6.0 * (1.0 + h2 / 20.0 * (1.0 + h2 / 42.0 * (
            1.0 + h2 / 72.0 * (1.0 + h2 / 110.0))))
    else:
        sinh_minus_h = math.sinh(h) - h
    det = a * a * sinh_minus_h * (sinh_minus_h + 2.0 * h)
    l11 = math.sqrt(q11)
    return a, l11, q12 / l11, math.sqrt(det / q11)


class _Dryden:
    """Unit-variance Dryden shaping filters along the mean-wind axes (module docstring)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._rows = iter(())
        n = self._draw()
        # stationary start: x1 ~ N(0, 1), x2 | x1 from P∞ = [[1, ½], [½, ½]]
        self._u = n[0]
        self._v1, self._v2 = n[1], 0.5 * n[1] + 0.5 * n[2]
        self._w1, self._w2 = n[3], 0.5 * n[3] + 0.5 * n[4]

    def _draw(self) -> list[float]:
        """Five unit normal draws for one step (refilling the pre-generated block)."""
        try:
            return next(self._rows)
        except StopIteration:
            self._rows = iter(self._rng.standard_normal((_NOISE_BLOCK_STEPS, 5)).tolist())
            return next(self._rows)

    def step(self, h_uv: float, h_w: float) -> tuple[float, float, float]:
        """Advance one step (h = dt·V/L per axis group) and return unit-variance (u, v, w)."""
        n_u, n_v1, n_v2, n_w1, n_w2 = self._draw()
        a, l11, l21, l22 = _step_coefficients(h_uv)
        self._u = a * self._u + l11 * n_u
        v1 = self._v1
        self._v1 = a * v1 + l11 * n_v1
        self._v2 = a * (h_uv * v1 + self._v2) + l21 * n_v1 + l22 * n_v2
        if h_w != h_uv:
            a, l11, l21, l22 = _step_coefficients(h_w)
        w1 = self._w1
        self._w1 = a * w1 + l11 * n_w1
        self._w2 = a * (h_w * w1 + self._w2) + l21 * n_w1 + l22 * n_w2
        return (self._u,
                _LATERAL_X1 * self._v1 + _LATERAL_X2 * self._v2,
                _LATERAL_X1 * self._w1 + _LATERAL_X2 * self._w2)


class WindModel:
    """The wind of one run: steady + Dryden turbulence + gusts as air velocity, plus a force.

    ``dt_s`` is the plant step: every :meth:`step` call advances the turbulence by ``dt_s``;
    ``t`` (s) places the gusts and the force ramp. Deterministic for a given ``rng`` state.
    """

    def __init__(self, cfg: WindConfig, rng: np.random.Generator, dt_s: float) -> None:
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        self.cfg = cfg
        self._dt = dt_s
        ux, uy = _toward_unit(cfg.steady_from_deg)
        self._steady = (cfg.steady_speed_m_s * ux, cfg.steady_speed_m_s * uy)
        # mean-wind axes: u along the mean wind (its bearing even when calm), v to its right
        self._axis_u = (ux, uy)
        self._axis_v = (-uy, ux)
        self._gusts = tuple((g.start_s, g.start_s + g.duration_s, 2.0 * math.pi / g.duration_s,
                             0.5 * g.amplitude_m_s, *_toward_unit(g.from_deg))
                            for g in cfg.gusts)
        self._force = tuple(cfg.force_n)
        self._zero_force = (0.0, 0.0, 0.0)
        self._turbulence = _Dryden(rng) if cfg.turbulence_sigma_m_s > 0.0 else None

    def step(self, t: float, altitude_m: float, airspeed_m_s: float
             ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Air velocity at the vehicle (NED, m/s) and the external force (NED, N) at ``t`` (s).

        ``altitude_m`` is the height above ground (m, up), used by the low-altitude length
        scales; ``airspeed_m_s`` the vehicle's speed relative to the air (m/s), used by the
        turbulence filters.
        """
        cfg = self.cfg
        vn, ve = self._steady
        vd = 0.0
        for t0, t1, omega, half_amplitude, gx, gy in self._gusts:
            if t0 <= t < t1:
                speed = half_amplitude * (1.0 - math.cos(omega * (t - t0)))
                vn += speed * gx
                ve += speed * gy
        if self._turbulence is not None:
            if cfg.turbulence_length_m is None:
                l_uv, l_w = low_altitude_lengths_m(altitude_m)
            else:
                l_uv = l_w = cfg.turbulence_length_m
            distance = self._dt * max(airspeed_m_s, cfg.steady_speed_m_s,
                                      cfg.turbulence_min_airspeed_m_s)
            u, v, w = self._turbulence.step(distance / l_uv, distance / l_w)
            sigma = cfg.turbulence_sigma_m_s
            vn += sigma * (u * self._axis_u[0] + v * self._axis_v[0])
            ve += sigma * (u * self._axis_u[1] + v * self._axis_v[1])
            vd += sigma * w
        return (vn, ve, vd), self._force_at(t)

    def _force_at(self, t: float) -> tuple[float, float, float]:
        ramp = self.cfg.force_ramp_s
        if ramp <= 0.0 or t >= ramp:
            return self._force
        if t <= 0.0:
            return self._zero_force
        k = t / ramp
        fx, fy, fz = self._force
        return (k * fx, k * fy, k * fz)
