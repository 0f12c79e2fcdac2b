"""The simulator's wind (SPEC §3): steady direction, Dryden statistics, gusts, force, config."""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

import numpy as np
import pytest

from companion.config import ConfigError, load_toml
from sitl.wind import Gust, WindConfig, WindModel, load_wind, low_altitude_lengths_m

SIGMA = 1.5
LENGTH_M = 5.0
MEAN_SPEED = 10.0                  # from the east: the air moves west, along −y
TAU_S = LENGTH_M / MEAN_SPEED      # correlation time of the shaping filters, τ = L/V
DURATION_S = 2000 * TAU_S          # T = 2000 τ
TURBULENT = WindConfig(steady_speed_m_s=MEAN_SPEED, steady_from_deg=90.0,
                       turbulence_sigma_m_s=SIGMA, turbulence_length_m=LENGTH_M)


def run(cfg: WindConfig, seed: int, dt: float, steps: int) -> np.ndarray:
    """Air velocities (steps × 3, NED) of a hovering vehicle (no airspeed of its own)."""
    model = WindModel(cfg, np.random.default_rng(seed), dt)
    return np.array([model.step(k * dt, 3.0, 0.0)[0] for k in range(steps)])


@lru_cache(maxsize=None)
def turbulence(dt: float) -> np.ndarray:
    """Turbulent part of TURBULENT over DURATION_S, rotated back to mean-wind axes (u, v, w).

    The mean wind blows towards −y, so u = −east, v (to its right) = north, w = down.
    """
    air = run(TURBULENT, 7, dt, round(DURATION_S / dt))
    air[:, 1] += MEAN_SPEED
    return np.column_stack([-air[:, 1], air[:, 0], air[:, 2]])


def rho_longitudinal(lag_s: float) -> float:
    """Normalised autocorrelation of the first-order Dryden component."""
    return math.exp(-abs(lag_s) / TAU_S)


def rho_lateral(lag_s: float) -> float:
    """Normalised autocorrelation of the second-order Dryden component (MIL-F-8785C)."""
    x = abs(lag_s) / TAU_S
    return (1.0 - x / 2.0) * math.exp(-x)


def test_steady_wind_from_the_east_moves_the_air_west() -> None:
    model = WindModel(WindConfig(steady_speed_m_s=4.0, steady_from_deg=90.0),
                      np.random.default_rng(0), 0.0025)
    (vn, ve, vd), force = model.step(0.0, 3.0, 0.0)
    assert ve == pytest.approx(-4.0) and vn == pytest.approx(0.0, abs=1e-12) and vd == 0.0
    assert force == (0.0, 0.0, 0.0)
    (vn, ve, _), _ = WindModel(WindConfig(steady_speed_m_s=4.0, steady_from_deg=0.0),
                               np.random.default_rng(0), 0.0025).step(0.0, 3.0, 0.0)
    assert vn == pytest.approx(-4.0) and ve == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("dt", [0.0025, 0.02])
def test_turbulence_std_matches_sigma_independent_of_dt(dt: float) -> None:
    """Sample std of each component within 4 standard errors of σ.

    For a stationary Gaussian process of autocovariance R over a record of length T ≫ τ,
    Var(s²) ≈ (2/T)·∫R(t)² dt, so the relative standard error of s is ½·sqrt(Var(s²))/σ²:
    longitudinal R = σ² e^(−|t|/τ) gives ∫R² = σ⁴τ, i.e. sqrt(τ/(2T)); lateral/vertical
    R = σ² (1 − |t|/(2τ)) e^(−|t|/τ) gives ∫R² = (5/8) σ⁴τ, i.e. sqrt(5τ/(16T)).
    With T = 2000 τ these are 1.6 % and 1.25 %.
    """
    std = turbulence(dt).std(axis=0)
    errors = (math.sqrt(TAU_S / (2 * DURATION_S)),) + (math.sqrt(5 * TAU_S / (16 * DURATION_S)),) * 2
    for component, rel_error in zip(std, errors):
        assert abs(component / SIGMA - 1.0) < 4 * rel_error


def bartlett_std(rho: Callable[[float], float], lag: int, dt: float, n: int) -> float:
    """Bartlett's standard error of the sample autocorrelation at ``lag`` steps."""
    m = np.arange(-round(20 * TAU_S / dt), round(20 * TAU_S / dt) + 1)
    r = np.vectorize(rho)
    rk = rho(lag * dt)
    terms = (r(m * dt) ** 2 + r((m + lag) * dt) * r((m - lag) * dt)
             - 4 * rk * r(m * dt) * r((m - lag) * dt) + 2 * rk**2 * r(m * dt) ** 2)
    return math.sqrt(terms.sum() / n)


@pytest.mark.parametrize("dt", [0.0025, 0.02])
def test_turbulence_spectra_along_mean_wind_axes(dt: float) -> None:
    """At lag τ the longitudinal autocorrelation is e^-1, the lateral/vertical e^-1/2 (the
    Dryden shapes), which also checks the rotation of the components to NED."""
    x = turbulence(dt)
    lag = round(TAU_S / dt)
    for axis, rho in ((0, rho_longitudinal), (1, rho_lateral), (2, rho_lateral)):
        c = x[:, axis] - x[:, axis].mean()
        sample = float(np.dot(c[:-lag], c[lag:]) / np.dot(c, c))
        assert abs(sample - rho(TAU_S)) < 4 * bartlett_std(rho, lag, dt, len(c))


def test_same_seed_repeats_other_seed_differs() -> None:
    cfg = WindConfig(turbulence_sigma_m_s=1.0)      # low-altitude length scales
    a, b, c = (run(cfg, seed, 0.0025, 5000) for seed in (3, 3, 4))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_low_altitude_length_scales() -> None:
    l_uv, l_w = low_altitude_lengths_m(1000 * 0.3048)
    assert l_uv == pytest.approx(1000 * 0.3048) and l_w == pytest.approx(1000 * 0.3048)
    l_uv, l_w = low_altitude_lengths_m(50 * 0.3048)
    assert l_w == pytest.approx(50 * 0.3048)
    assert l_uv == pytest.approx(50 / (0.177 + 0.000823 * 50) ** 1.2 * 0.3048)
    assert low_altitude_lengths_m(0.0) == low_altitude_lengths_m(10 * 0.3048)
    assert low_altitude_lengths_m(1e4) == low_altitude_lengths_m(1000 * 0.3048)


def test_gust_is_one_minus_cosine_inside_its_window_only() -> None:
    model = WindModel(WindConfig(gusts=(Gust(start_s=2.0, duration_s=4.0, amplitude_m_s=6.0,
                                              from_deg=0.0),)),
                      np.random.default_rng(0), 0.01)

    def north(t: float) -> float:
        return model.step(t, 3.0, 0.0)[0][0]

    assert north(4.0) == pytest.approx(-6.0)            # peak = amplitude at mid-gust
    assert north(3.0) == pytest.approx(-3.0)            # A/2 (1 − cos(π/2))
    assert north(2.0) == pytest.approx(0.0)             # starts from zero
    for t in (0.0, 1.99, 6.0, 9.0):
        assert north(t) == 0.0


def test_force_ramps_in_linearly() -> None:
    cfg = WindConfig(force_n=(0.2, -5.0, 0.0), force_ramp_s=2.0)
    model = WindModel(cfg, np.random.default_rng(0), 0.01)
    assert model.step(0.0, 3.0, 0.0)[1] == (0.0, 0.0, 0.0)
    assert model.step(1.0, 3.0, 0.0)[1] == pytest.approx((0.1, -2.5, 0.0))
    assert model.step(2.0, 3.0, 0.0)[1] == (0.2, -5.0, 0.0)
    assert model.step(30.0, 3.0, 0.0)[1] == (0.2, -5.0, 0.0)
    immediate = WindModel(WindConfig(force_n=(0.2, 0.0, 0.0)), np.random.default_rng(0), 0.01)
    assert immediate.step(0.0, 3.0, 0.0) == ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0))


def test_load_wind_reads_every_key(write_toml) -> None:
    path = write_toml("""
[wind]
steady_speed_m_s = 3.0
steady_from_deg = 270
turbulence_sigma_m_s = 0.5
turbulence_length_m = 30
turbulence_min_airspeed_m_s = 2.0
force_n = [0.2, 0, 0]
force_ramp_s = 1.5

[[wind.gusts]]
start_s = 5
duration_s = 2
amplitude_m_s = 4
from_deg = 45
""")
    cfg = load_wind(load_toml(path).table("wind"))
    assert cfg == WindConfig(3.0, 270.0, 0.5, 30.0, 2.0, (Gust(5.0, 2.0, 4.0, 45.0),),
                             (0.2, 0.0, 0.0), 1.5)
    assert load_wind(load_toml(write_toml("[wind]\n", "calm.toml")).table("wind")) == WindConfig()


@pytest.mark.parametrize(("body", "key", "fragment"), [
    ("turbulence_sigma_m_s = -0.5", "wind.turbulence_sigma_m_s", "allowed [0.0, 20.0]"),
    ("steady_speed_m_s = -1", "wind.steady_speed_m_s", "allowed [0.0, 50.0]"),
    ("steady_from_deg = 400", "wind.steady_from_deg", "allowed [0.0, 360.0]"),
    ("turbulence_length_m = 0", "wind.turbulence_length_m", "allowed (0.0, 2000.0]"),
    ("steady_speed = 3", "wind.steady_speed", "unknown key"),
    ("force_n = [1, 2]", "wind.force_n", "expected 3"),
    ("[[wind.gusts]]\nstart_s = 1\nduration_s = 0\namplitude_m_s = 1\nfrom_deg = 0",
     "wind.gusts[0].duration_s", "allowed (0.0, 3600.0]"),
    ("[[wind.gusts]]\nstart_s = 1\nduration_s = 2\namplitude_m_s = 1",
     "wind.gusts[0].from_deg", "missing"),
])
def test_bad_wind_config_names_file_key_and_range(write_toml, body: str, key: str,
                                                  fragment: str) -> None:
    path = write_toml(f"[wind]\n{body}\n")
    with pytest.raises(ConfigError) as err:
        load_wind(load_toml(path).table("wind"))
    assert err.value.source == str(path) and err.value.key == key
    assert fragment in str(err.value)


def test_bad_step_rejected() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        WindModel(WindConfig(), np.random.default_rng(0), 0.0)
