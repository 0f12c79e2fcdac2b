"""The adaptive STA's discrete safeguards, and why Table 4.3's gains limit-cycle behind a lag.

The plant is ``ë = a_act``, with the commanded acceleration ``a = −λė + u(s)`` (the ``sta``
structure, s = ė + λe) reaching it through a first-order lag τ and a pure delay d, the law
sampled at 25 Hz as the companion runs it, the command clipped to ±g·tan 30°. See
:mod:`companion.control.adaptive_sta` for the finding these numbers support.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.adaptive_sta import AdaptiveSuperTwisting
from companion.control.controller_config import load_named_control_config
from companion.control.super_twisting import SuperTwisting

CONFIG = load_named_control_config()
A_MAX = 9.80665 * math.tan(math.radians(30.0))


def peak_error(law, lam: float, tau: float, delay: float, t_end: float = 40.0,
               bounds: bool = False) -> float:
    """Peak |e| over the last 10 s, from e = 1 m at rest (plant at 1 kHz, law at 25 Hz)."""
    dt, every = 1e-3, 40
    e, v, a, cmd = 1.0, 0.0, 0.0, 0.0
    lag = int(round(delay / dt))
    past = [(e, v)] * (lag + 1)
    out = []
    for k in range(int(t_end / dt)):
        if k % every == 0:
            e_m, v_m = past[0]
            s = v_m + lam * e_m
            known = -lam * v_m
            u = (law.update(s, every * dt, known, (-A_MAX, A_MAX)) if bounds
                 else law.update(s, every * dt))
            cmd = min(A_MAX, max(-A_MAX, known + u))
        a += (cmd - a) * (dt / tau if tau > 0 else 1.0)
        v += a * dt
        e += v * dt
        past.append((e, v))
        past.pop(0)
        out.append(e)
    return float(np.max(np.abs(out[-int(10.0 / dt):])))


def table_4_3_fixed(alpha: float) -> SuperTwisting:
    """Table 4.3 x, y mapped onto the paper's law, α frozen: β = 2εα + λ + 4ε²."""
    g = CONFIG.adaptive_sta.xy
    return SuperTwisting(alpha, 2.0 * g.beta * alpha + g.lambda3 + 4.0 * g.beta ** 2)


def test_table_4_3_gains_converge_without_lag_and_limit_cycle_behind_one() -> None:
    # Measured: ideal 0.02 m; τ = 0.2 s, d = 0.1 s: 0.57 m (α = 0.5) and 0.67 m (α = 3), while
    # Table 4.1's STA (λ 0.2, K1 0.5, K2 0.25) stays at 0.03 m.
    lam = CONFIG.adaptive_sta.xy.lambda1
    assert peak_error(table_4_3_fixed(0.5), lam, 0.0, 0.0) < 0.05
    lagged = [peak_error(table_4_3_fixed(alpha), lam, 0.2, 0.1) for alpha in (0.5, 3.0)]
    sta = CONFIG.sta.xy
    assert min(lagged) > 0.4, lagged
    assert peak_error(SuperTwisting(sta.k1, sta.k2), sta.lam, 0.2, 0.1) < 0.1


def test_alpha_never_leaves_its_band_in_one_euler_step() -> None:
    # α = 0.06 just above α_m = 0.05 with |s| < μ: one 25 Hz step of α̇ = −3.24 would give −0.07.
    law = AdaptiveSuperTwisting(CONFIG.adaptive_sta.xy)
    law._sta.k1 = 0.06
    law.update(0.0, 0.04)
    assert law.alpha == CONFIG.adaptive_sta.xy.alpha_min


@pytest.mark.parametrize("s_sign", [1.0, -1.0])
def test_conditional_integration_freezes_v_and_alpha_only_while_pushing_out(s_sign: float) -> None:
    g = CONFIG.adaptive_sta.xy
    law = AdaptiveSuperTwisting(g)
    bounds = (-1.0, 1.0)
    # the known part alone is beyond the bound on the side v̇ = −β·sign(s) pushes towards
    law.update(s_sign, 0.04, -s_sign * 5.0, bounds)
    assert (law.alpha, law._sta.v) == (g.alpha_initial, 0.0)
    assert law.saturated_steps == 1
    # beyond the other bound v is integrated (it pulls the command back inside)
    law.update(s_sign, 0.04, s_sign * 5.0, bounds)
    assert law._sta.v == pytest.approx(-s_sign * law.beta * 0.04, rel=0.1)
    assert law.alpha > g.alpha_initial
