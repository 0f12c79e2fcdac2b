"""companion/control: the super-twisting primitive, the STA / smooth / adaptive / PID laws and
their signs in NED, the attitude torque laws, and the wind observer."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.control.adaptive_sta import AdaptiveSuperTwisting
from companion.control.controller_config import (
    CONTROLLERS, build_attitude_sta, build_position_controller, build_wind_observer,
    load_named_control_config)
from companion.control.reference import Reference
from companion.control.sta import collective_thrust, tilt_for_acceleration
from companion.control.state import VehicleState
from companion.control.super_twisting import SuperTwisting, switch
from companion.model.frames import dcm_from_euler
from companion.model.params import GRAVITY_M_S2, load_named_vehicle

CONFIG = load_named_control_config()
S500 = load_named_vehicle("dji_s500")


def sigma_run(law, s0: float, perturbation, duration_s: float, dt: float = 1e-3) -> np.ndarray:
    """Integrate ṡ = u(s) + w(t) (eq 3.42 / 4.27) with ``law``; returns s at every step."""
    s, out = s0, []
    for k in range(int(duration_s / dt)):
        s += (law.update(s, dt) + perturbation(k * dt)) * dt
        out.append(s)
    return np.array(out)


def settle_time(values: np.ndarray, tol: float, dt: float) -> float:
    """First time after which |values| stays below ``tol``."""
    bad = np.nonzero(np.abs(values) >= tol)[0]
    return 0.0 if len(bad) == 0 else (bad[-1] + 1) * dt


# ------------------------------------------------------------------ primitive and sigma dynamics

def test_switch_is_sign_without_boundary_layer_and_saturation_with() -> None:
    assert [switch(x, 0.0) for x in (-2.0, 0.0, 3.0)] == [-1.0, 0.0, 1.0]
    assert [switch(x, 0.5) for x in (-2.0, -0.25, 0.1, 3.0)] == [-1.0, -0.5, pytest.approx(0.2), 1.0]


@pytest.mark.parametrize("s0", [-3.0, -0.5, 0.2, 1.0, 4.0])
def test_sta_sigma_dynamics_converge_in_finite_time_despite_a_bounded_perturbation(s0: float) -> None:
    # Table 4.1 z gains (K1 = K2 = 4.5) against w = 1.5·sin(2t): |w| ≤ 1.5, |ẇ| ≤ 3 < K2.
    # Measured: |s| < 0.01 from 0.14–1.18 s on depending on s0 (|s| ≤ 1e-5 over the last
    # 2 s); 3 s and 0.01 asserted.
    law = SuperTwisting(4.5, 4.5)
    dt = 1e-3
    s = sigma_run(law, s0, lambda t: 1.5 * math.sin(2.0 * t), 8.0, dt)
    assert settle_time(s, 0.01, dt) < 3.0
    assert np.max(np.abs(s[-2000:])) < 0.01


def test_sta_without_its_integral_term_cannot_reject_the_perturbation() -> None:
    # K2 = 0 against w = 1.5 leaves s at (w/K1)² = 0.111 (measured): the integral rejects w.
    s = sigma_run(SuperTwisting(4.5, 0.0), 1.0, lambda t: 1.5, 8.0)
    assert np.max(np.abs(s[-2000:])) > 0.05


@pytest.mark.parametrize("s0", [-2.0, 0.5, 3.0])
def test_smooth_law_sigma_dynamics_converge_in_finite_time(s0: float) -> None:
    # eq 4.27 (disturbance cancelled) with the obs_sta gains K1 = 0.5, K2 = 0.25 and
    # exponents ⅔, ⅓. Measured: |s| < 0.01 from 5.5–10.7 s on depending on s0; 15 s asserted.
    law = SuperTwisting(0.5, 0.25, 0.0, 2.0 / 3.0, 1.0 / 3.0)
    dt = 1e-3
    s = sigma_run(law, s0, lambda t: 0.0, 30.0, dt)
    assert settle_time(s, 0.01, dt) < 15.0


def test_adaptive_sta_raises_its_gain_and_beats_the_same_sta_with_fixed_gains() -> None:
    # w = 2·sin(3t) (|ẇ| ≤ 6) against the Table 4.3 x, y law (α_max lifted to 50 here) and
    # against the fixed-gain STA it starts as (α = 0.5, β = β(0.5)). Measured: α peaks at
    # 5.1; max |s| over the last 10 s is 0.35 adaptive vs 1.12 fixed. Asserted: α > 2 and
    # adaptive below half of fixed.
    def run(law) -> tuple[np.ndarray, float]:
        s, out, peak = 2.0, [], 0.0
        for k in range(30000):
            s += (law.update(s, 1e-3) + 2.0 * math.sin(3.0 * k * 1e-3)) * 1e-3
            out.append(s)
            peak = max(peak, getattr(law, "alpha", 0.0))
        return np.abs(np.array(out[-10000:])), peak

    adaptive = AdaptiveSuperTwisting(dataclasses.replace(CONFIG.adaptive_sta.xy, alpha_max=50.0))
    fixed = SuperTwisting(adaptive.alpha, adaptive.beta)
    assert adaptive.beta == pytest.approx(2 * 0.5 * 0.5 + 1.83 + 4 * 0.25)   # β = 2εα + λ + 4ε²
    s_adaptive, peak = run(adaptive)
    s_fixed, _ = run(fixed)
    assert peak > 2.0
    assert s_adaptive.max() < 0.5 * s_fixed.max()
    adaptive.reset()
    assert adaptive.alpha == CONFIG.adaptive_sta.xy.alpha_initial


def test_adaptive_gain_never_exceeds_alpha_max() -> None:
    law = AdaptiveSuperTwisting(CONFIG.adaptive_sta.xy)
    for _ in range(20000):
        law.update(5.0, 1e-3)
    assert law.alpha == CONFIG.adaptive_sta.xy.alpha_max


# ------------------------------------------------------------------ geometry of eq 3.52, 3.60

@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_tilt_for_acceleration_is_exact_for_the_rigid_body(yaw: float) -> None:
    # The thrust along −z_body of the returned attitude gives back the requested acceleration.
    m, thrust = 1.05, 12.0
    roll, pitch = tilt_for_acceleration(2.0, -1.5, thrust, m, yaw)
    a = -thrust / m * dcm_from_euler(roll, pitch, yaw)[:, 2]
    assert a[:2] == pytest.approx([2.0, -1.5], abs=1e-12)


def test_collective_thrust_boosts_for_tilt_and_climbs_for_negative_az() -> None:
    assert collective_thrust(0.0, 1.0, 0.0, 0.0) == pytest.approx(GRAVITY_M_S2)
    assert collective_thrust(-1.0, 1.0, 0.0, 0.0) == pytest.approx(GRAVITY_M_S2 + 1.0)
    assert collective_thrust(0.0, 1.0, 0.3, 0.2) == pytest.approx(
        GRAVITY_M_S2 / (math.cos(0.3) * math.cos(0.2)))


# ------------------------------------------------------------------ signs of every controller

def command(name: str, target, yaw: float = 0.0, state_yaw: float = 0.0):
    controller = build_position_controller(name, S500, CONFIG)
    state = VehicleState.at_rest([0.0, 0.0, -2.0], yaw_rad=state_yaw)
    return controller.update(state, Reference.hold(target, yaw_rad=yaw), 0.01)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_below_the_target_gives_more_thrust_above_less(name: str) -> None:
    # NED: target at z = −3 while at z = −2 is a positive error z − z_d, the vehicle is low.
    hover = S500.weight_n
    assert command(name, [0.0, 0.0, -3.0]).thrust_n > hover * 1.01
    assert command(name, [0.0, 0.0, -1.0]).thrust_n < hover * 0.99
    assert command(name, [0.0, 0.0, -2.0]).thrust_n == pytest.approx(hover)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_north_target_pitches_nose_down_east_target_rolls_right(name: str) -> None:
    north = command(name, [1.0, 0.0, -2.0])
    assert north.pitch_rad < -1e-3 and abs(north.roll_rad) < 1e-9
    east = command(name, [0.0, 1.0, -2.0])
    assert east.roll_rad > 1e-3 and abs(east.pitch_rad) < 1e-9
    south_west = command(name, [-1.0, -1.0, -2.0])
    assert south_west.pitch_rad > 1e-3 and south_west.roll_rad < -1e-3


@pytest.mark.parametrize("name", CONTROLLERS)
def test_lean_is_rotated_by_the_heading(name: str) -> None:
    # Facing east (yaw 90°), north is on the left: roll left, no pitch.
    cmd = command(name, [1.0, 0.0, -2.0], yaw=math.pi / 2, state_yaw=math.pi / 2)
    assert cmd.roll_rad < -1e-3 and abs(cmd.pitch_rad) < 1e-6
    assert cmd.yaw_rad == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_non_finite_input_gives_a_nan_command_and_leaves_the_state_untouched(name: str) -> None:
    controller = build_position_controller(name, S500, CONFIG)
    good = VehicleState.at_rest([0.5, -0.2, -2.0])
    ref = Reference.hold([0.0, 0.0, -2.0])
    first = controller.update(good, ref, 0.01)
    controller.reset()
    bad = VehicleState(np.array([math.nan, 0.0, -2.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    assert math.isnan(controller.update(bad, ref, 0.01).thrust_n)
    assert math.isnan(controller.update(good, ref, math.inf).roll_rad)
    assert math.isnan(controller.update(good, ref, 0.0).roll_rad)
    assert controller.update(good, ref, 0.01) == first


# ------------------------------------------------------------------ attitude torque laws

def test_attitude_torques_correct_the_error_in_frd() -> None:
    law = build_attitude_sta(S500, CONFIG)
    level = VehicleState.at_rest([0.0, 0.0, -2.0])
    tx, ty, tz = law.update(level, 0.2, -0.1, 0.3, 0.01)
    # Desired roll right, pitch nose-down, yaw clockwise: positive τx, negative τy, positive τz.
    assert tx > 0.0 and ty < 0.0 and tz > 0.0
    law.reset()
    # The yaw error is wrapped: from 179° to −179° is +2°, not −358°.
    tail = VehicleState.at_rest([0.0, 0.0, -2.0], yaw_rad=math.radians(179.0))
    assert law.update(tail, 0.0, 0.0, math.radians(-179.0), 0.01)[2] > 0.0


def test_attitude_sta_converges_on_the_rigid_body() -> None:
    # Euler's equations I·ω̇ = τ − ω×Iω with small-angle kinematics, 1 kHz; from 0.3 rad of
    # error on each axis, measured |e| < 0.01 rad from 1.7 s on; 3 s asserted.
    law = build_attitude_sta(S500, CONFIG)
    inertia = np.array(S500.inertia_kg_m2)
    euler, omega, dt = np.array([0.3, -0.3, 0.3]), np.zeros(3), 1e-3
    target = np.zeros(3)
    errors = []
    for _ in range(6000):
        state = VehicleState(np.zeros(3), np.zeros(3), euler.copy(), omega.copy())
        tau = np.array(law.update(state, *target, dt))
        omega += (tau - np.cross(omega, inertia * omega)) / inertia * dt
        euler += omega * dt
        errors.append(np.max(np.abs(euler - target)))
    assert settle_time(np.array(errors), 0.01, dt) < 3.0


# ------------------------------------------------------------------ wind observer

def observer_run(force, duration_s: float, u=lambda t: 0.0, dt: float = 0.01, substeps: int = 10):
    """Point mass m with ṡ = V̇ = U + F(t)/m (V_d = 0, so s = V): the observer fed with s and U
    at 100 Hz, the mass integrated at 1 kHz. Returns (t, F true, F̂) arrays."""
    observer = build_wind_observer(S500, CONFIG)
    m = S500.mass_kg
    vel = np.zeros(2)
    t_out, f_true, f_est = [], [], []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        u_xy = np.array([u(t), -u(t)])
        f_est.append(observer.update(vel[0], vel[1], u_xy[0], u_xy[1], dt))
        f_true.append(force(t))
        t_out.append(t)
        h = dt / substeps
        for i in range(substeps):
            vel += (u_xy + np.asarray(force(t + i * h)) / m) * h
    return np.array(t_out), np.array(f_true), np.array(f_est)


@pytest.mark.parametrize("u", [lambda t: 0.0, lambda t: 0.5 * math.sin(t)])
def test_observer_converges_to_a_constant_force(u) -> None:
    # 1.5 N north, 1.0 N east applied from t = 0, Table 4.2 gains, ε = 0.01. Measured: within
    # 0.1 N of the force from 6.0 s on (both axes, with or without a known input U), within
    # 0.05 N from 6.4 s, 0.014 N after 15 s (the residual of the boundary layer; 0.0002 N
    # with ε = 0). Asserted: 7 s and 0.03 N.
    t, f, est = observer_run(lambda t: (1.5, 1.0), 30.0, u)
    err = np.max(np.abs(est - f), axis=1)
    assert settle_time(err, 0.1, 0.01) < 7.0
    assert np.max(err[t >= 15.0]) < 0.03


def test_observer_tracks_a_slowly_varying_force() -> None:
    # 1 + 0.5·sin(2πt/20) N north and 0.5·cos(2πt/20) N east. Measured: within 0.1 N from
    # 6.06 s on, worst error 0.053 N after 15 s. Asserted: 7 s and 0.08 N.
    def force(t: float):
        return (1.0 + 0.5 * math.sin(2 * math.pi * t / 20), 0.5 * math.cos(2 * math.pi * t / 20))

    t, f, est = observer_run(force, 40.0)
    err = np.max(np.abs(est - f), axis=1)
    assert settle_time(err, 0.1, 0.01) < 7.0
    assert np.max(err[t >= 15.0]) < 0.08


def test_observer_deadband_reports_small_forces_as_zero() -> None:
    # Below the 0.05 N threshold of §4.4 nothing is reported once the observer has converged:
    # for ±0.03 N the last non-zero output is at 1.3 s (measured; its transient overshoots).
    # 0.04 N is too close: the ±0.014 N residual of ε = 0.01 lifts it over 0.05 N at times.
    t, _, small = observer_run(lambda t: (0.03, -0.03), 20.0)
    assert np.all(small[t >= 2.0] == 0.0)
    _, _, seen = observer_run(lambda t: (0.1, -0.1), 20.0)
    assert seen[-1] == pytest.approx([0.1, -0.1], abs=0.02)     # within the ±0.014 N residual


def test_observer_reset_forgets_the_estimate() -> None:
    observer = build_wind_observer(S500, CONFIG)
    for _ in range(300):
        observer.update(0.0, 0.0, -1.0, 1.0, 0.01)
    assert observer.force_n[0] > 0.5
    observer.reset()
    assert observer.force_n == (0.0, 0.0)
    assert observer.update(0.0, 0.0, 0.0, 0.0, 0.01) == (0.0, 0.0)
