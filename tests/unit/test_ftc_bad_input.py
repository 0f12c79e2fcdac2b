"""Issue 4 "What must hold", bad input: an effectiveness (health) vector with NaN, ±inf, values
outside [0, 1] or fewer than four usable motors never gives a NaN motor command.

The Allocator (a library call) rejects such input with ValueError, documented in its
docstring; for valid input it always returns finite commands within the motor bounds. The
strategies (the 400 Hz inner loop, where raising would stop the motors) repair it, count the
repair and fly on (companion/control/health.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control.allocation import Allocator, AntiSaturation, effectiveness_weights
from companion.control.ftc_law import SubsystemReference
from companion.control.ftc_strategies import STRATEGIES, load_ftc_config, make_strategy
from companion.control.state import VehicleState
from companion.model.params import load_named_vehicle

X8 = load_named_vehicle("modulo_x8")
ALLOCATORS = (Allocator.from_vehicle(X8), Allocator.from_vehicle(X8, AntiSaturation(0.05, 0.9)))
F_MAX = X8.rotor.f_max_n

#: any float, with the special values and the edges of [0, 1] drawn often
ANY_FLOAT = st.one_of(st.sampled_from([0.0, 1.0, 0.5, -0.0, math.nan, math.inf, -math.inf,
                                       -1e-12, 1.0 + 1e-12, 2.0, -1.0]),
                      st.floats(-2.0, 3.0), st.floats(allow_nan=True, allow_infinity=True))
HEALTH = st.lists(ANY_FLOAT, min_size=8, max_size=8)
VALID_HEALTH = st.lists(st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0)),
                        min_size=8, max_size=8)
WRENCH = st.tuples(st.floats(-50.0, 100.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0),
                   st.floats(-1.0, 1.0))


def _valid(health: list[float]) -> bool:
    return all(0.0 <= h <= 1.0 for h in health)


@settings(max_examples=300, deadline=None)
@given(health=st.one_of(HEALTH, VALID_HEALTH), v=WRENCH, which=st.integers(0, 1),
       stsmc_weights=st.booleans())
def test_allocator_rejects_or_returns_bounded_finite_commands(health, v, which,
                                                              stsmc_weights) -> None:
    allocator = ALLOCATORS[which]
    weights = effectiveness_weights(health) if stsmc_weights and _valid(health) else None
    try:
        result = allocator.allocate(v, health, weights)
    except ValueError:
        assert not _valid(health), health          # only bad input is rejected
        return
    assert _valid(health)
    assert np.all(np.isfinite(result.commands)) and np.all(np.isfinite(result.achieved))
    assert np.all(result.commands >= 0.0) and np.all(result.commands <= F_MAX)
    dead = np.asarray(health) == 0.0
    assert np.all(result.commands[dead] == 0.0)


# --- the strategies: repaired, counted, never raised ----------------------------------------
CONFIG = load_ftc_config()
DT = 0.0025


def _ref() -> SubsystemReference:
    return SubsystemReference(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(4), np.zeros(4))


def _state(z: float = -1.0, roll: float = 0.0) -> VehicleState:
    return VehicleState(np.array([0.0, 0.0, z]), np.zeros(3), np.array([roll, 0.0, 0.0]),
                        np.zeros(3))


def _bounded(thrusts: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(thrusts)) and np.all(thrusts >= 0.0)
                and np.all(thrusts <= F_MAX))


@pytest.mark.parametrize("name", STRATEGIES)
def test_non_finite_state_repeats_the_last_commands(name: str) -> None:
    strategy = make_strategy(X8, CONFIG, name)
    first = strategy.update(_state(z=math.nan), _ref(), DT, (1.0,) * 8)   # before any: hover
    np.testing.assert_allclose(first, X8.hover_thrusts_n())
    last = strategy.update(_state(z=-0.95), _ref(), DT, (1.0,) * 8)
    for bad_dt in (math.nan, 0.0, -DT):
        np.testing.assert_array_equal(strategy.update(_state(), _ref(), bad_dt, (1.0,) * 8), last)
    np.testing.assert_array_equal(strategy.update(_state(roll=math.inf), _ref(), DT, (1.0,) * 8),
                                  last)
    assert strategy.repairs["state"] == 5


@pytest.mark.parametrize("name", STRATEGIES)
def test_absurd_state_restarts_the_law_without_a_nan_command(name: str) -> None:
    strategy = make_strategy(X8, CONFIG, name)
    strategy.update(_state(), _ref(), DT, (1.0,) * 8)
    thrusts = strategy.update(_state(z=-1e308), _ref(), DT, (1.0,) * 8)
    assert _bounded(thrusts) and strategy.repairs["virtual_input"] == 1
    assert _bounded(strategy.update(_state(), _ref(), DT, (1.0,) * 8))


@pytest.mark.parametrize("name", ("stsmc", "multiplexing"))
def test_nan_health_keeps_the_last_valid_estimate(name: str) -> None:
    strategy = make_strategy(X8, CONFIG, name)
    dead6 = (1.0,) * 5 + (0.0, 1.0, 1.0)
    strategy.update(_state(), _ref(), DT, dead6)
    thrusts = strategy.update(_state(), _ref(), DT, (math.nan,) * 5 + (math.nan, 1.0, 1.0))
    assert strategy.failed == frozenset({6}) and thrusts[5] == 0.0 and _bounded(thrusts)
    assert strategy.repairs["non_finite"] == 1


@pytest.mark.parametrize("name", ("stsmc", "multiplexing"))
def test_out_of_range_health_is_clipped(name: str) -> None:
    strategy = make_strategy(X8, CONFIG, name)
    thrusts = strategy.update(_state(), _ref(), DT, (1.02,) * 5 + (-0.01, 1.0, 1.0))
    assert strategy.failed == frozenset({6}) and thrusts[5] == 0.0 and _bounded(thrusts)
    assert strategy.repairs["out_of_range"] == 1 and not strategy.beyond_tolerance


@pytest.mark.parametrize("name", STRATEGIES)
def test_fewer_than_four_usable_motors_is_flagged_and_flown(name: str) -> None:
    strategy = make_strategy(X8, CONFIG, name)
    strategy.update(_state(), _ref(), DT, (1.0,) * 8)
    thrusts = strategy.update(_state(z=-0.9), _ref(), DT, (0.0,) * 5 + (1.0, 1.0, 1.0))
    assert strategy.beyond_tolerance and _bounded(thrusts)
    assert _bounded(strategy.update(_state(), _ref(), DT, (0.0,) * 8))


@pytest.mark.parametrize("name", STRATEGIES)
def test_a_health_vector_of_the_wrong_length_is_a_wiring_error(name: str) -> None:
    with pytest.raises(ValueError, match="8 effectiveness values"):
        make_strategy(X8, CONFIG, name).update(_state(), _ref(), DT, (1.0,) * 7)


STATE = st.tuples(st.floats(-3.0, 0.0), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
                  st.floats(-3.2, 3.2), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))


@settings(max_examples=100, deadline=None)
@given(name=st.sampled_from(STRATEGIES),
       steps=st.lists(st.tuples(HEALTH, STATE), min_size=1, max_size=6))
def test_strategies_never_raise_nor_command_nan_for_any_health(name, steps) -> None:
    strategy = make_strategy(X8, CONFIG, name)
    for health, (z, roll, pitch, yaw, vz, p) in steps:
        state = VehicleState(np.array([0.0, 0.0, z]), np.array([0.0, 0.0, vz]),
                             np.array([roll, pitch, yaw]), np.array([p, -p, 0.5 * p]))
        assert _bounded(strategy.update(state, _ref(), DT, health)), (health, state)
