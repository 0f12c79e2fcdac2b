"""The plant against physics: hover equilibrium, sign tests, free fall, wind force, ground."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.model.frames import euler_from_quat
from companion.model.params import GRAVITY_M_S2, VehicleParams
from sitl.physics.plant import Plant

RATE_HZ = 400.0


def fly(plant: Plant, pwm, seconds: float, *, effectiveness=None, stuck=None, force=(0, 0, 0),
        wind=(0, 0, 0)) -> None:
    n = plant.vehicle.n_motors
    eff = effectiveness or [1.0] * n
    stk = stuck or [False] * n
    for _ in range(round(seconds * RATE_HZ)):
        plant.step(pwm, eff, stk, wind, force)


def hover_plant(v: VehicleParams, altitude: float = 10.0) -> tuple[Plant, list[float]]:
    pwm = list(v.hover_pwm_us())
    return Plant(v, RATE_HZ, (0.0, 0.0, -altitude), 0.0, pwm), pwm


def attitude_deg(plant: Plant) -> np.ndarray:
    return np.degrees(euler_from_quat(plant.state[6:10]))


def test_hover_equilibrium_10s(vehicle: VehicleParams) -> None:
    plant, pwm = hover_plant(vehicle)
    fly(plant, pwm, 10.0)
    assert np.max(np.abs(np.subtract(plant.state[:3], (0, 0, -10.0)))) < 0.01
    assert np.max(np.abs(attitude_deg(plant))) < 0.1


def _boosted(v: VehicleParams, motors: list[int], gain: float = 1.05) -> list[float]:
    """Hover PWM with ``motors`` (0-based) given ``gain`` × their hover thrust."""
    f = v.hover_thrusts_n()
    return [v.rotor.pwm_for_thrust(fi * (gain if i in motors else 1.0)) for i, fi in enumerate(f)]


def _motors_where(v: VehicleParams, predicate) -> list[int]:
    a = v.airframe
    return [i for i in range(a.n_motors) if predicate(a.x_m[i], a.y_m[i])]


def test_more_thrust_on_rear_arms_pitches_nose_down(vehicle: VehicleParams) -> None:
    plant, _ = hover_plant(vehicle)
    fly(plant, _boosted(vehicle, _motors_where(vehicle, lambda x, y: x < 0)), 0.3)
    roll, pitch, _ = attitude_deg(plant)
    assert pitch < -0.5 and abs(roll) < 1e-6


def test_more_thrust_on_right_arms_rolls_left(vehicle: VehicleParams) -> None:
    plant, _ = hover_plant(vehicle)
    fly(plant, _boosted(vehicle, _motors_where(vehicle, lambda x, y: y > 0)), 0.3)
    roll, pitch, _ = attitude_deg(plant)
    assert roll < -0.5 and abs(pitch) < 1e-6


# SPEC §2 yaw column (thesis z-up): motor 1..8.
SPEC_X8_YAW_THESIS = (-1, +1, +1, -1, -1, +1, +1, -1)


@pytest.mark.parametrize("motor", range(1, 9))
def test_each_x8_motor_yaw_reaction_matches_spec(x8: VehicleParams, motor: int) -> None:
    """Speeding up motor i alone yaws the vehicle as the SPEC table says (NED = −thesis)."""
    plant, _ = hover_plant(x8)
    fly(plant, _boosted(x8, [motor - 1], 1.2), 0.2)
    yaw_rate_ned = plant.state[12]
    assert np.sign(yaw_rate_ned) == -SPEC_X8_YAW_THESIS[motor - 1]
    assert abs(yaw_rate_ned) > 1e-3


def test_free_fall_accelerates_at_g(vehicle: VehicleParams) -> None:
    no_drag = dataclasses.replace(vehicle, body=dataclasses.replace(
        vehicle.body, drag_x=0.0, drag_y=0.0, drag_z=0.0))
    plant = Plant(no_drag, RATE_HZ, (0, 0, -100.0), 0.0, None)
    fly(plant, [1000.0] * vehicle.n_motors, 1.0)
    assert plant.state[5] == pytest.approx(GRAVITY_M_S2, rel=1e-9)
    assert plant.state[2] == pytest.approx(-100.0 + GRAVITY_M_S2 / 2, rel=1e-9)
    assert np.allclose(plant.truth().specific_force_body, 0.0, atol=1e-9)
    # With drag, the start of the fall is still at g (drag ∝ v² is negligible at first).
    plant = Plant(vehicle, RATE_HZ, (0, 0, -100.0), 0.0, None)
    fly(plant, [1000.0] * vehicle.n_motors, 0.05)
    assert plant.state[5] / 0.05 == pytest.approx(GRAVITY_M_S2, rel=1e-3)


def test_wind_force_accelerates_hovering_vehicle_at_f_over_m(vehicle: VehicleParams) -> None:
    force = (0.8, -0.5, 0.0)
    plant, pwm = hover_plant(vehicle)
    fly(plant, pwm, 0.1, force=force)
    accel = np.array(plant.state[3:5]) / 0.1
    assert np.allclose(accel, np.array(force[:2]) / vehicle.mass_kg, rtol=1e-3)


def test_steady_wind_drags_vehicle_along(vehicle: VehicleParams) -> None:
    plant, pwm = hover_plant(vehicle)
    fly(plant, pwm, 0.05, wind=(0.0, -5.0, 0.0))  # air moving west; v² drag ≈ constant at first
    assert plant.state[4] < -0.001 and abs(plant.state[3]) < 1e-9
    expected = vehicle.wind_force_coefficient * vehicle.effective_area_m2[1] * 25 / vehicle.mass_kg
    assert plant.state[4] / 0.05 == pytest.approx(-expected, rel=0.01)


def test_rests_on_ground_then_takes_off(vehicle: VehicleParams) -> None:
    plant = Plant(vehicle, RATE_HZ)
    fly(plant, [1000.0] * vehicle.n_motors, 2.0)
    truth = plant.truth()
    assert truth.on_ground and truth.position_ned[2] == 0.0
    assert np.allclose(truth.specific_force_body, (0, 0, -GRAVITY_M_S2), atol=1e-9)
    below_hover = [p - 30 for p in vehicle.hover_pwm_us()]
    fly(plant, below_hover, 1.0)
    assert plant.truth().on_ground
    fly(plant, _boosted(vehicle, list(range(vehicle.n_motors)), 1.3), 1.0)
    assert plant.state[2] < -0.5 and not plant.truth().on_ground


def test_landing_does_not_fall_through_ground(vehicle: VehicleParams) -> None:
    plant = Plant(vehicle, RATE_HZ, (0, 0, -2.0))
    for _ in range(round(3 * RATE_HZ)):
        plant.step([1000.0] * vehicle.n_motors, [1.0] * vehicle.n_motors, [False] * vehicle.n_motors)
        assert plant.state[2] <= 0.0
    assert plant.truth().on_ground


def test_motor_lag_is_first_order(x8: VehicleParams) -> None:
    plant, pwm = hover_plant(x8)
    step = [p + 100 for p in pwm]
    fly(plant, step, x8.motor_time_constant_s)
    reached = (plant._pwm_state[0] - pwm[0]) / 100  # noqa: SLF001 - white-box check of the lag
    assert reached == pytest.approx(1 - math.exp(-1), abs=1e-9)


@pytest.mark.parametrize("level", [0.0, 0.5])
def test_failed_rotor_coasts_down_under_its_drag(x8: VehicleParams, level: float) -> None:
    """J_R·ω̇ = l·τ_h − k·ω² (plant docstring): for l = 0, ω = ω_h/(1 + t/t½) with
    t½ = J_R/(k·ω_h); the thrust is (ω/ω_h)²·f_h and settles at l·f_h; the frame's yaw torque
    (the motor's) drops at once."""
    plant, pwm = hover_plant(x8)
    fly(plant, pwm, 0.1)
    f_h, tau_h, omega_h = x8.rotor.outputs(plant._pwm_state[5])  # noqa: SLF001 - lagged command
    eff = [1.0] * 8
    eff[5] = level  # motor 6
    t_half = x8.rotor_inertia_kg_m2 / (tau_h / omega_h)
    fly(plant, pwm, t_half, effectiveness=eff)
    motors = plant.motors()
    assert motors.healthy_thrust_n[5] == pytest.approx(f_h)
    if level == 0.0:
        ratio = 1.0 / (1.0 + round(t_half * RATE_HZ) / RATE_HZ / t_half)
        assert motors.speed_rad_s[5] == pytest.approx(ratio * omega_h, rel=1e-6)
        assert motors.thrust_n[5] == pytest.approx(ratio ** 2 * f_h, rel=1e-6)
        assert ratio == pytest.approx(0.5, abs=0.01)
    assert motors.thrust_n[5] > level * f_h
    fly(plant, pwm, 20 * t_half, effectiveness=eff)
    assert plant.motors().thrust_n[5] == pytest.approx(level * f_h, abs=0.01 * f_h)


def test_stuck_motor_holds(x8: VehicleParams) -> None:
    plant, pwm = hover_plant(x8)
    stuck = [False] * 8
    stuck[0] = True
    fly(plant, [2000.0] * 8, 0.5, stuck=stuck)
    assert plant.motors().pwm_us[0] == pytest.approx(pwm[0])
    assert plant.motors().pwm_us[1] == 2000.0


def test_nan_command_stops_the_motor_instead_of_poisoning_state(x8: VehicleParams) -> None:
    plant, pwm = hover_plant(x8)
    pwm[3] = math.nan
    fly(plant, pwm, 0.1)
    assert all(math.isfinite(v) for v in plant.state)
