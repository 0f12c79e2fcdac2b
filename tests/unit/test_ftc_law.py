"""The shared FTC law (eq 3.64–3.73): frames against the physics, sign, convergence."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.control.ftc_law import (
    FtcLaw,
    SlidingGains,
    SubsystemReference,
    SubsystemState,
    drift_and_gain,
    saturation,
)
from companion.model.frames import quat_from_euler

GAINS = SlidingGains(lam=np.array([3.0, 5.0, 5.0, 4.0]), k=np.array([3.0, 4.0, 4.0, 5.0]),
                     K=np.array([6.0, 5.0, 5.0, 6.0]), eps=np.full(4, 0.15))   # eq 5.33


def _hold(h: float = 1.0) -> SubsystemReference:
    return SubsystemReference(np.array([h, 0.0, 0.0, 0.0]), np.zeros(4), np.zeros(4))


def test_subsystems_match_the_plant(x8) -> None:
    """ẍ = f + g·u of eq 3.69 (NED form) equals the rigid body's ḧ = −v̇z, ṗ, q̇, ṙ."""
    body = x8.body
    euler = (0.2, -0.15, 0.4)
    rates = (0.3, -0.5, 0.7)
    u = np.array([17.0, 0.1, -0.2, 0.03])
    s = [0.0, 0.0, -1.0, 0.0, 0.0, 0.0, *quat_from_euler(*euler), *rates]
    no_gyro = replace(body, rotor_inertia_kg_m2=0.0, drag_x=0.0, drag_y=0.0, drag_z=0.0)
    d = no_gyro.derivative(s, u, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    state = SubsystemState(np.array([1.0, *euler]), np.array([0.0, *rates]))
    f, g = drift_and_gain(state, x8.mass_kg, x8.inertia_kg_m2, body.gravity_m_s2)
    np.testing.assert_allclose(f + g * u, [-d[5], d[10], d[11], d[12]], rtol=1e-12)


def test_surface_starts_at_zero_and_integrates() -> None:
    law = FtcLaw(1.6, (0.0255, 0.0255, 0.0388), 9.80665)
    state = SubsystemState(np.array([0.8, 0.1, 0.0, 0.0]), np.zeros(4))
    first = law.update(state, _hold(), 0.01, GAINS)
    np.testing.assert_allclose(first.s, 0.0, atol=1e-15)          # eq 3.72: s(0) = 0
    second = law.update(state, _hold(), 0.01, GAINS)
    np.testing.assert_allclose(second.s, GAINS.k * first.error * 0.01)


def test_sign_of_the_correction() -> None:
    """Below the altitude target → more than hover thrust; rolled right → negative τx."""
    law = FtcLaw(1.6, (0.0255, 0.0255, 0.0388), 9.80665)
    law.update(SubsystemState(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(4)), _hold(), 0.0025,
               GAINS)
    terms = law.update(SubsystemState(np.array([0.9, 0.05, -0.05, 0.05]),
                                      np.array([-0.1, 0.2, -0.2, 0.2])), _hold(), 0.0025, GAINS)
    u = (terms.a - GAINS.K * terms.sat) / terms.g
    assert u[0] > 1.6 * 9.80665
    assert u[1] < 0.0 and u[2] > 0.0 and u[3] < 0.0


@pytest.mark.parametrize("axis", range(4))
def test_converges_on_the_ideal_subsystem(axis: int) -> None:
    """ẍ = f + g·u + d with u of eq 5.5 and a constant |d| < K: the error goes to 0."""
    law = FtcLaw(1.6, (0.0255, 0.0255, 0.0388), 9.80665)
    x = np.array([0.5, 0.0, 0.0, 0.0])
    v = np.zeros(4)
    x[axis] += 0.3
    d = np.zeros(4)
    d[axis] = 0.6 * GAINS.K[axis]
    dt = 0.0025
    for _ in range(round(15.0 / dt)):
        state = SubsystemState(x.copy(), v.copy())
        terms = law.update(state, _hold(0.5), dt, GAINS)
        u = (terms.a - GAINS.K * terms.sat) / terms.g
        f, g = drift_and_gain(state, 1.6, (0.0255, 0.0255, 0.0388), 9.80665)
        acc = f + g * u + d
        v += acc * dt
        x += v * dt
    assert abs(x[axis] - (0.5 if axis == 0 else 0.0)) < 2e-3
    assert abs(v[axis]) < 2e-3


def test_yaw_error_wraps() -> None:
    law = FtcLaw(1.6, (0.0255, 0.0255, 0.0388), 9.80665)
    ref = SubsystemReference(np.array([1.0, 0.0, 0.0, math.pi - 0.05]), np.zeros(4), np.zeros(4))
    terms = law.update(SubsystemState(np.array([1.0, 0.0, 0.0, -math.pi + 0.05]), np.zeros(4)),
                       ref, 0.01, GAINS)
    assert terms.error[3] == pytest.approx(0.1)


def test_saturation_and_gain_checks() -> None:
    np.testing.assert_allclose(saturation(np.array([-3.0, 0.5, 2.0])), [-1.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="lam"):
        SlidingGains(np.array([1.0, 1.0, math.nan, 1.0]), GAINS.k, GAINS.K, GAINS.eps)
    with pytest.raises(ValueError, match="K"):
        SlidingGains(GAINS.lam, GAINS.k, np.array([1.0, 0.0, 1.0, 1.0]), GAINS.eps)
