"""Isolation of lidar, accelerometer and gyro faults against a held reference, the stale path,
and the RMS residual statistic (detector.py, held_reference.py, dynamic_model.py; issue 13's
confusion matrix: the DM, one step ahead of the vote, sided with the drifting branch)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config import ConfigError
from companion.estimation.detector import FaultDetector, ResidualFilter
from companion.estimation.dynamic_model import DynamicModel
from companion.estimation.filter_config import load_named_filter_config
from companion.estimation.held_reference import HeldReference
from companion.estimation.perception import Perception
from companion.estimation.perception_config import (QUANTITIES, load_named_perception_config,
                                                    load_perception_config)
from companion.estimation.voter import Agreement
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import config_dir, load_named_vehicle
from companion.samples import ImuSample

DEFAULT = load_named_perception_config("default").detector
N = DEFAULT.confirm_cycles
DT = 0.02                                   # the 50 Hz perception cycle, s
OK = {q: Agreement(1.0, 1.0, 1.0) for q in QUANTITIES}
HEALTHY = {"gps": (0.3, -0.2), "mag": 0.01, "lidar": 0.05, "accel": (0.0, 0.0),
           "gyro": (0.0, 0.0)}


def test_held_reference_names_the_sensor_that_stepped() -> None:
    """A step of 1.0 m on sensor 1 of a pair that read the same true height, which climbs at
    0.2 m/s (the predicted change): pass when, 10 cycles after the step, sensor 1's deviation
    is 1.0 ± 1e-9 m and sensor 2's 0 ± 1e-9 m (the step is not half in the reference)."""
    held = HeldReference(threshold=0.5, tau_s=0.0, hold_fraction=0.5, max_hold_s=10.0, rms=False)
    height = 3.0
    for i in range(50):
        step = 1.0 if i >= 40 else 0.0
        d1, d2 = held.update(i * DT, np.array([height + step]), np.array([height]),
                             np.array([0.2 * DT]))
        height += 0.2 * DT
    assert held.held
    assert d1 == pytest.approx(1.0, abs=1e-9) and d2 == pytest.approx(0.0, abs=1e-9)


def test_held_reference_follows_a_drift_on_one_sensor_only() -> None:
    """Sensor 2 drifts at 0.3 m/s from t = 0 while both see a constant truth (no predicted
    change): pass when, at 5 s, sensor 2's deviation exceeds 1.0 m and is more than 4× sensor
    1's — the sensors' mean, which the DM's one-step pose sits on, is 0.75 m from both."""
    held = HeldReference(threshold=0.5, tau_s=0.0, hold_fraction=0.5, max_hold_s=10.0, rms=False)
    for i in range(int(5.0 / DT) + 1):
        d1, d2 = held.update(i * DT, np.array([3.0]), np.array([3.0 + 0.3 * i * DT]), np.zeros(1))
    assert d2 > 1.0 and d2 > 4.0 * d1, (d1, d2)


def test_held_reference_gives_up_after_max_hold() -> None:
    """Pass: deviations are finite while held up to max_hold_s (1 s) and NaN after it; finite
    again once the sensors agree."""
    held = HeldReference(threshold=0.5, tau_s=0.0, hold_fraction=0.5, max_hold_s=1.0, rms=False)
    held.update(0.0, np.array([3.0]), np.array([3.0]), np.zeros(1))
    assert all(math.isfinite(d) for d in held.update(0.5, np.array([4.0]), np.array([3.0]),
                                                     np.zeros(1)))
    assert all(math.isnan(d) for d in held.update(1.6, np.array([4.0]), np.array([3.0]),
                                                  np.zeros(1)))
    assert all(math.isfinite(d) for d in held.update(1.7, np.array([3.0]), np.array([3.0]),
                                                     np.zeros(1)))


def test_rms_statistic_sees_a_zero_mean_noise_the_mean_averages_away() -> None:
    """A zero-mean Gaussian residual of σ = 0.05 per axis on two axes (seed 0), 10 s at 50 Hz,
    τ = 1 s: pass when the RMS statistic is within 25 % of σ√2 = 0.0707 and the mean's norm is
    below a third of it (the gyro threshold, 0.0175 rad/s, lies between them)."""
    rng = np.random.default_rng(0)
    mean, rms = ResidualFilter(1.0, rms=False), ResidualFilter(1.0, rms=True)
    for i in range(500):
        r = rng.normal(0.0, 0.05, 2)
        m, s = mean.update(i * DT, r), rms.update(i * DT, r)
    assert s == pytest.approx(0.05 * math.sqrt(2.0), rel=0.25)
    assert m < s / 3.0 and m < 0.0175 < s


def test_rms_statistic_of_a_constant_is_its_norm() -> None:
    """Pass: a constant residual (3, 4) gives 5 ± 1e-9 with either statistic."""
    for rms in (False, True):
        f = ResidualFilter(1.0, rms)
        for i in range(200):
            value = f.update(i * DT, (3.0, 4.0))
        assert value == pytest.approx(5.0, abs=1e-9)


def _run(detector: FaultDetector, cycles: int, residuals: dict, deviations: dict,
         ages: dict | None = None) -> list:
    events = []
    for i in range(cycles):
        events += detector.step(i * DT, OK, {**HEALTHY, **residuals}, deviations, None, None,
                                ages)
    return events


@pytest.mark.parametrize("kind,residual,deviations,sensor", [
    ("gyro", (0.06, 0.0), {"gyro1": 0.058, "gyro2": 0.004}, "imu1"),
    ("accel", (1.2, 0.4), {"accel1": 0.03, "accel2": 1.25}, "imu2"),
    ("lidar", 0.9, {"lidar1": 0.1, "lidar2": 0.8}, "lidar2"),
])
def test_residual_path_isolates_imu_and_lidar_by_their_held_deviations(
        kind, residual, deviations, sensor) -> None:
    """A confirmed accelerometer, gyro or lidar residual with one sensor far from its held
    reference: pass when the events are detected, isolated, identified hardware on that
    sensor's branch, after N cycles, once (before: IMU faults never took this path)."""
    events = _run(FaultDetector(DEFAULT), 4 * N, {kind: residual}, deviations)
    assert [e.kind for e in events] == ["detected", "isolated", "identified"]
    assert events[2].sensor == sensor and events[2].fault == "hardware"
    assert events[2].branch == ("B1" if sensor.endswith("1") else "B2")


def test_a_pair_whose_one_sensor_is_identified_blames_not_the_other() -> None:
    """lidar1 already identified (condemned, e.g. stuck), then the pair's residual confirmed
    with lidar2 the farther from the held reference (the vehicle climbs; the stuck lidar1
    stays near a reference held level). Pass: no event at all — the disagreement is the
    identified twin's fault (perception_lidar1_stuck, seed 3, named the healthy lidar2 0.9 s
    into its climb without this rule)."""
    det = FaultDetector(DEFAULT)
    det.condemned.add("lidar1")
    events = _run(det, 4 * N, {"lidar": 0.9}, {"lidar1": 0.1, "lidar2": 0.8})
    assert events == []


def test_the_dm_isolation_waits_for_a_held_decision() -> None:
    """s12 = 0 on pitch with the DM siding with B1 (s13 = 1, s23 = 0) while the accelerometer
    residual is confirmed and the held reference cannot yet tell (0.3 vs 0.28 m/s²): pass when
    no branch is isolated for 4N cycles, then — once accel2 leaves the reference — imu2 is
    identified (the DM's verdict would have named imu1)."""
    det = FaultDetector(DEFAULT)
    pitch = {**OK, "pitch": Agreement(0.0, 1.0, 0.0)}
    residuals = {**HEALTHY, "accel": (0.6, 0.0)}
    events = []
    for i in range(4 * N):
        events += det.step(i * DT, pitch, residuals, {"accel1": 0.3, "accel2": 0.28})
    assert [e.kind for e in events] == ["detected"], events
    for i in range(4 * N, 6 * N):
        events += det.step(i * DT, pitch, residuals, {"accel1": 0.05, "accel2": 0.9})
    identified = [e for e in events if e.kind == "identified"]
    assert [(e.branch, e.sensor) for e in identified] == [("B2", "imu2")]


def test_stale_path_names_the_silent_sensor_once() -> None:
    """IMU2 silent while IMU1 reported for 0.6 s (limit 0.5 s): pass when imu2 is identified
    hardware on B2 exactly once; 0.4 s, or the stale path off: nothing."""
    events = _run(FaultDetector(DEFAULT), 3 * N, {}, {}, {"imu2": 0.6})
    assert [(e.kind, e.branch, e.sensor) for e in events] == [
        ("detected", None, None), ("isolated", "B2", None), ("identified", "B2", "imu2")]
    assert _run(FaultDetector(DEFAULT), 3 * N, {}, {}, {"imu2": 0.4}) == []
    assert _run(FaultDetector(replace(DEFAULT, stale_after_s={})), 3 * N, {}, {},
                {"imu2": 0.6}) == []


def _perception() -> Perception:
    vehicle = load_named_vehicle("tarot650")
    return Perception(vehicle, load_named_perception_config(), load_named_filter_config(),
                      GeodeticOrigin(49.4, 2.8, 40.0), 0.0, pose=(0.0, 0.0, -3.0, 0.0, 0.0, 0.0),
                      pwm_us=vehicle.hover_pwm_us(), settle_s=0.0)


def _imu(t: float, instance: int) -> ImuSample:
    return ImuSample(t, instance, (0.0, 0.0, -9.80665), (0.0, 0.0, 0.0))


def test_perception_names_an_imu_that_falls_silent() -> None:
    """Both IMUs at 50 Hz for 1 s, then IMU2 silent while IMU1 goes on for 1 s: pass when
    imu2 is identified hardware on B2, once, between 0.5 s and 0.6 s after its last sample
    (the 0.5 s limit plus a cycle)."""
    perception, t = _perception(), 0.0
    for _ in range(50):
        perception.step([_imu(t, 0), _imu(t, 1)], t)
        t += DT
    last = t - DT
    for _ in range(50):
        perception.step([_imu(t, 0)], t)
        t += DT
    identified = [e for e in perception.events if e.kind == "identified"]
    assert [(e.branch, e.fault, e.sensor) for e in identified] == [("B2", "hardware", "imu2")]
    assert 0.5 < identified[0].t - last <= 0.6 + 1e-9


def test_a_gap_of_the_whole_link_is_no_sensor_fault() -> None:
    """Both IMUs at 50 Hz, then 2 s of nothing, then IMU1 back one call before IMU2 (a real
    log's 3 s gap, tests/fixtures/ardupilot_quad_wind.tlog): pass when nothing is
    identified."""
    perception, t = _perception(), 0.0
    for _ in range(50):
        perception.step([_imu(t, 0), _imu(t, 1)], t)
        t += DT
    t += 2.0
    perception.step([_imu(t, 0)], t)
    perception.step([_imu(t + 0.001, 1)], t + 0.001)
    t += DT
    for _ in range(25):
        perception.step([_imu(t, 0), _imu(t, 1)], t)
        t += DT
    assert [e for e in perception.events if e.kind == "identified"] == []


def test_dm_reports_its_own_specific_force_and_angular_acceleration() -> None:
    """The Tarot at hover PWM, level, at rest, 10 steps of 20 ms: pass when its specific force
    is (0, 0, −g) within 0.3 m/s² (hover PWM holds the weight to the rotor map's rounding) and
    its angular acceleration is 0 within 1e-6 rad/s² (a symmetric command has no torque)."""
    vehicle = load_named_vehicle("tarot650")
    pwm = vehicle.hover_pwm_us()
    dm = DynamicModel(vehicle, load_named_filter_config().dynamic_model,
                      (0.0, 0.0, -3.0, 0.0, 0.0, 0.0), pwm)
    pose = dm.pose()
    for _ in range(10):
        pose = dm.predict(pose, pwm, DT)
    f = dm.specific_force()
    assert abs(f[0]) < 1e-6 and abs(f[1]) < 1e-6
    assert f[2] == pytest.approx(-vehicle.body.gravity_m_s2, abs=0.3)
    assert np.abs(dm.angular_acceleration()).max() < 1e-6


@pytest.mark.parametrize("line,key", [
    ("hold_fraction = 0.0", "hold_fraction"), ("residual_rms = 1", "residual_rms"),
])
def test_bad_new_detector_keys_name_file_key_and_range(tmp_path, line, key) -> None:
    """Pass: a bad value of each new [detector] key fails to load with an error naming the
    file and the key."""
    text = (config_dir() / "perception" / "default.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(_set(text, key, line))
    with pytest.raises(ConfigError) as err:
        load_perception_config(path)
    assert "bad.toml" in str(err.value) and key in str(err.value)


def _set(text: str, key: str, line: str) -> str:
    """``text`` with the line assigning ``key`` replaced by ``line``."""
    lines = text.splitlines()
    index = next(i for i, s in enumerate(lines) if s.startswith(f"{key} ="))
    lines[index] = line
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("table,line,bad", [
    ("stale_after_s", "imu = 0.5", "imu = 0.0"),
    ("max_hold_s", "lidar = 10.0", "lidar = -1.0"),
])
def test_bad_per_kind_limits_name_their_key(tmp_path, table, line, bad) -> None:
    """Pass: a stale limit of 0 s or a negative hold time fails to load with an error naming
    the file and the table's key."""
    text = (config_dir() / "perception" / "default.toml").read_text()
    header = f"[detector.{table}]\n"
    assert header + line in text or line in text.split(header, 1)[1]
    head, tail = text.split(header, 1)
    path = tmp_path / "bad.toml"
    path.write_text(head + header + tail.replace(line, bad, 1))
    with pytest.raises(ConfigError) as err:
        load_perception_config(path)
    message = str(err.value)
    assert "bad.toml" in message and table in message and bad.split()[0] in message, message
