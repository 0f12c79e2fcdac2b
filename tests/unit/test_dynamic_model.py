"""DynamicModel (companion/estimation/dynamic_model.py): eq 2.24 one step ahead of a given pose."""

from __future__ import annotations

import math

import numpy as np

from companion.estimation.dynamic_model import DynamicModel, pose_error
from companion.estimation.filter_config import load_named_filter_config
from companion.model.frames import euler_from_quat
from companion.model.params import load_named_vehicle
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.world import World

CONFIG = load_named_filter_config().dynamic_model
VEHICLE = load_named_vehicle("tarot650")
SENSORS = load_sensor_config(default_sensor_config_path())
STEPS_PER_CYCLE = 4      # 400 Hz plant, 100 Hz perception


def _pose(truth) -> np.ndarray:
    return np.array([*truth.position_ned, *euler_from_quat(truth.quaternion)])


def _perturbed_pwm(t: float) -> tuple[float, ...]:
    hover = np.array(VEHICLE.hover_pwm_us())
    pwm = hover + 20.0 * math.sin(2.0 * math.pi * 0.7 * t)
    pwm += 4.0 * math.sin(2.0 * math.pi * 1.3 * t) * np.array([-1.0, 1.0, 1.0, -1.0])   # roll
    pwm += 3.0 * math.sin(2.0 * math.pi * 0.9 * t) * np.array([1.0, -1.0, 1.0, -1.0])   # pitch
    return tuple(pwm)


def _cycles(n: int):
    """(pose, velocity, rates, pwm, next pose) of n perception cycles of a perturbed hover."""
    world = World(VEHICLE, SENSORS, seed=1, position_ned=(0, 0, -3), pwm_us=VEHICLE.hover_pwm_us())
    dt = world.dt * STEPS_PER_CYCLE
    out = []
    truth = world.truth()
    for k in range(n):
        pwm = _perturbed_pwm(k * dt)
        for _ in range(STEPS_PER_CYCLE):
            world.step(pwm)
        after = world.truth()
        out.append((_pose(truth), truth.velocity_ned, truth.rates_body, pwm, _pose(after)))
        truth = after
    return dt, out


def test_one_step_from_truth_matches_next_truth():
    dt, cycles = _cycles(300)
    dm = DynamicModel(VEHICLE, CONFIG, pwm_us=VEHICLE.hover_pwm_us())
    worst = np.zeros(6)
    for pose, velocity, rates, pwm, after in cycles:
        dm.reset(pose, velocity, rates)
        predicted = dm.predict(pose, pwm, dt)
        worst = np.maximum(worst, np.abs(pose_error(predicted, after)))
    assert worst[:3].max() < 1e-4          # m
    assert worst[3:].max() < 1e-4          # rad


def test_tracks_voted_poses_without_velocity():
    """Fed only the (true) voted poses, the own velocity and rates keep one-step errors small."""
    dt, cycles = _cycles(300)
    dm = DynamicModel(VEHICLE, CONFIG, pose=cycles[0][0], pwm_us=VEHICLE.hover_pwm_us())
    errors = []
    for pose, _, _, pwm, after in cycles:
        errors.append(np.abs(pose_error(dm.predict(pose, pwm, dt), after)))
    worst = np.max(errors[100:], axis=0)
    assert worst[:3].max() < 0.01
    assert worst[3:].max() < math.radians(0.2)


def test_hover_pwm_holds_still():
    dm = DynamicModel(VEHICLE, CONFIG, pose=(0, 0, -3, 0, 0, 0), pwm_us=VEHICLE.hover_pwm_us())
    pose = dm.pose()
    for _ in range(100):
        pose = dm.predict(pose, VEHICLE.hover_pwm_us(), 0.01)
    assert np.abs(pose_error(pose, (0, 0, -3, 0, 0, 0))).max() < 1e-3


def test_non_finite_inputs_are_rejected():
    dm = DynamicModel(VEHICLE, CONFIG, pose=(0, 0, -3, 0, 0, 0), pwm_us=VEHICLE.hover_pwm_us())
    good = dm.predict((0, 0, -3, 0, 0, 0), VEHICLE.hover_pwm_us(), 0.01)
    bad_pwm = (math.nan,) + VEHICLE.hover_pwm_us()[1:]
    assert np.array_equal(dm.predict((0, 0, -3, 0, 0, 0), bad_pwm, 0.01), good)
    assert np.array_equal(dm.predict((math.nan, 0, -3, 0, 0, 0), VEHICLE.hover_pwm_us(), 0.01), good)
    assert np.array_equal(dm.predict((0, 0, -3, 0, 0, 0), VEHICLE.hover_pwm_us(), 0.0), good)
    assert dm.rejected == 3
    assert np.isfinite(dm.velocity()).all() and np.isfinite(dm.rates()).all()


def test_reset_sets_pose_and_clears_motion():
    dm = DynamicModel(VEHICLE, CONFIG, pose=(0, 0, -3, 0, 0, 0), pwm_us=VEHICLE.hover_pwm_us())
    dm.predict((0, 0, -3, 0, 0, 0), tuple(p + 50 for p in VEHICLE.hover_pwm_us()), 0.01)
    dm.reset((1.0, 2.0, -4.0, 0.1, 0.0, 0.5))
    np.testing.assert_array_equal(dm.pose(), (1.0, 2.0, -4.0, 0.1, 0.0, 0.5))
    assert not dm.velocity().any() and not dm.rates().any()
