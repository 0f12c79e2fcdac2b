"""Control allocation (eq 3.74–3.80, 5.28): exactness, bounds, failed motors, weights, solver path."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from companion.control import allocation
from companion.control.allocation import (Allocator, AntiSaturation, effectiveness_weights)
from companion.model.airframe import weighted_min_norm
from companion.model.params import VehicleParams


@pytest.fixture
def alloc(x8: VehicleParams) -> Allocator:
    return Allocator.from_vehicle(x8)


def hover(x8: VehicleParams) -> np.ndarray:
    return np.array([x8.weight_n, 0.0, 0.0, 0.0])


def brute_force(b: np.ndarray, v: np.ndarray, penalty: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Reference for eq 3.79 with bounds: every motor free, at lo or at hi; best exact one."""
    n = b.shape[1]
    best, best_cost = None, np.inf
    for pattern in itertools.product((0, 1, 2), repeat=n):
        u = np.array([lo if p == 1 else hi if p == 2 else 0.0 for p in pattern])
        free = np.array(pattern) == 0
        if free.any():
            u[free] = weighted_min_norm(b[:, free], v - b[:, ~free] @ u[~free], 1.0 / penalty[free])
        if np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9) and np.allclose(b @ u, v, atol=1e-9):
            cost = float(u @ (penalty * u))
            if cost < best_cost:
                best, best_cost = u, cost
    assert best is not None
    return best


def test_closed_form_is_eq_3_80(alloc: Allocator) -> None:
    """G·Bᵀ(B·G·Bᵀ)⁻¹·v written out, against the shared closed form (pinv-based)."""
    gains = np.linspace(0.5, 2.0, 8)
    v = np.array([14.0, 0.3, -0.2, 0.05])
    g = np.diag(gains)
    explicit = g @ alloc.b.T @ np.linalg.solve(alloc.b @ g @ alloc.b.T, v)
    assert np.allclose(weighted_min_norm(alloc.b, v, gains), explicit, rtol=1e-12, atol=1e-12)


def test_feasible_demand_is_reproduced_exactly_within_bounds(alloc: Allocator, x8: VehicleParams) -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        v = hover(x8) + rng.uniform([-4, -0.5, -0.5, -0.05], [4, 0.5, 0.5, 0.05])
        r = alloc.allocate(v)
        assert r.feasible and not r.saturated
        assert np.allclose(r.achieved, v, rtol=1e-9, atol=1e-12)
        assert np.all(r.commands >= 0.0) and np.all(r.commands <= x8.rotor.f_max_n)


def test_bounded_solver_reaches_demand_with_minimum_norm(alloc: Allocator, x8: VehicleParams) -> None:
    """A large roll demand drives the closed form past 0 N; the bounded solution is the optimum."""
    v = hover(x8) + np.array([0.0, 2.2, 0.4, 0.05])
    assert np.any(weighted_min_norm(alloc.b, v) < 0.0)
    r = alloc.allocate(v)
    assert r.saturated and r.feasible
    assert np.allclose(r.achieved, v, rtol=1e-9, atol=1e-12)
    assert np.all(r.commands >= 0.0) and np.all(r.commands <= x8.rotor.f_max_n)
    ref = brute_force(alloc.b, v, np.ones(8), 0.0, x8.rotor.f_max_n)
    assert np.allclose(r.commands, ref, atol=1e-9)


def test_unattainable_demand_is_reported_and_bounded(alloc: Allocator, x8: VehicleParams) -> None:
    full = 8 * 0.9 * x8.rotor.f_max_n
    r = alloc.allocate([full + 5.0, 0.0, 0.0, 0.0])
    assert r.saturated and not r.feasible
    assert np.allclose(r.commands, x8.rotor.f_max_n)          # closest wrench: everything full
    assert r.achieved[0] == pytest.approx(full)
    r = alloc.allocate(hover(x8) + [0.0, 0.0, 0.0, 1.0])      # far beyond the yaw authority
    assert not r.feasible
    assert np.all(r.commands >= 0.0) and np.all(r.commands <= x8.rotor.f_max_n + 1e-12)


def test_failed_motors_get_zero_and_the_rest_compensate(alloc: Allocator, x8: VehicleParams) -> None:
    for failed in ([0], [1, 4], [2, 5, 7]):
        l = np.ones(8)
        l[failed] = 0.0
        v = hover(x8) + np.array([0.0, 0.1, -0.1, 0.01])
        r = alloc.allocate(v, effectiveness=l)
        assert np.all(r.commands[failed] == 0.0)
        assert r.feasible and np.allclose(r.achieved, v, rtol=1e-9, atol=1e-12)
        r = alloc.allocate(v, effectiveness=l, weights=np.ones(8) * 3.0)
        assert np.all(r.commands[failed] == 0.0)


def test_partial_effectiveness_is_folded_into_b(alloc: Allocator, x8: VehicleParams) -> None:
    l = np.array([0.5, 1, 1, 1, 1, 0.7, 1, 1])
    r = alloc.allocate(hover(x8), effectiveness=l)
    assert np.allclose(alloc.b @ (l * r.commands), hover(x8), rtol=1e-12)
    assert np.allclose(r.achieved, hover(x8), rtol=1e-12)
    nominal = alloc.allocate(hover(x8)).commands
    assert r.commands[0] < nominal[0]            # W = I: the weak motor's command shrinks (×l)


def test_weights_penalise(alloc: Allocator, x8: VehicleParams) -> None:
    v = hover(x8)
    base = alloc.allocate(v).commands
    w = np.ones(8)
    w[2] = 4.0
    heavy = alloc.allocate(v, weights=w).commands
    assert heavy[2] < base[2] - 0.1
    assert np.allclose(alloc.b @ heavy, v, rtol=1e-12)
    # uniform scaling of W changes nothing
    assert np.allclose(alloc.allocate(v, weights=np.full(8, 7.0)).commands, base, rtol=1e-12)
    # the bounded path honours the weights too (motor 8 is off its bounds there)
    v2 = v + np.array([0.0, 2.2, 0.4, 0.05])
    w = np.ones(8)
    w[7] = 4.0
    r = alloc.allocate(v2, weights=w)
    assert r.saturated and r.commands[7] < alloc.allocate(v2).commands[7] - 0.5
    assert np.allclose(r.commands, brute_force(alloc.b, v2, w, 0.0, x8.rotor.f_max_n), atol=1e-9)


def test_stsmc_weights() -> None:
    w = effectiveness_weights([1.0, 0.5, 0.0, 0.25])
    assert w[0] == 1.0 and w[1] == 2.0 and np.isinf(w[2]) and w[3] == 4.0


def test_stsmc_weights_with_a_failed_motor(alloc: Allocator, x8: VehicleParams) -> None:
    l = np.array([1.0, 0.0, 1.0, 1.0, 0.6, 1.0, 1.0, 1.0])
    r = alloc.allocate(hover(x8), effectiveness=l, weights=effectiveness_weights(l))
    assert r.commands[1] == 0.0 and r.feasible
    assert np.allclose(r.achieved, hover(x8), rtol=1e-12)


def test_bounded_solver_engages_only_when_needed(alloc: Allocator, x8: VehicleParams,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = allocation.lsq_linear

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(allocation, "lsq_linear", spy)
    assert not alloc.allocate(hover(x8) + [1.0, 0.2, 0.1, 0.02]).saturated
    assert calls == []
    assert alloc.allocate(hover(x8) + [0.0, 2.2, 0.4, 0.05]).saturated
    assert calls == [1]


def test_anti_saturation_factors_eq_5_28() -> None:
    anti = AntiSaturation(eta1=0.1, eta2=0.8)
    xi = anti.factors(np.array([1.0, 4.0, 4.5]), np.full(3, 5.0))
    assert xi[0] == 1.0                                   # below η2·u_max = 4
    assert xi[1] == 1.0                                   # at the threshold
    assert xi[2] == pytest.approx(4.5 * 1.1 / 4.0)
    with pytest.raises(ValueError):
        AntiSaturation(eta1=0.1, eta2=1.5)


def test_anti_saturation_unloads_the_motor_near_its_limit(x8: VehicleParams) -> None:
    v = hover(x8) + np.array([6.0, 0.5, 0.5, 0.05])      # motor 8 (front-left top) > 4 N
    plain = Allocator.from_vehicle(x8).allocate(v)
    anti = Allocator.from_vehicle(x8, AntiSaturation(eta1=0.05, eta2=0.8)).allocate(v)
    hot = plain.commands > 0.8 * x8.rotor.f_max_n
    assert hot.any()
    assert np.all(anti.commands[hot] < plain.commands[hot])
    assert anti.feasible and np.allclose(anti.achieved, v, rtol=1e-9)


def test_rejects_bad_input(alloc: Allocator) -> None:
    with pytest.raises(ValueError):
        alloc.allocate([1.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        alloc.allocate([1.0, 0.0, 0.0, 0.0], effectiveness=[1.2] * 8)
    with pytest.raises(ValueError):
        alloc.allocate([1.0, 0.0, 0.0, 0.0], weights=[0.0] * 8)
    with pytest.raises(ValueError):
        Allocator(alloc.b, 1.0, 5.0)
    with pytest.raises(ValueError):
        Allocator(alloc.b[:, :3], 0.0, 5.0)


def test_no_usable_motor(alloc: Allocator) -> None:
    r = alloc.allocate([10.0, 0.0, 0.0, 0.0], effectiveness=np.zeros(8))
    assert not r.feasible and np.all(r.commands == 0.0)
