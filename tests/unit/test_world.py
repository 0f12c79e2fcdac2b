"""The world: seeded determinism, fault windows on exactly the targeted sensor, latency, ESC decay."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest

from companion.faults import Fault
from companion.model.params import VehicleParams, load_named_vehicle
from companion.samples import GpsSample, ImuSample, RangeSample
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.wind import WindConfig
from sitl.world import World

SENSORS = load_sensor_config(default_sensor_config_path())
TURBULENT = WindConfig(steady_speed_m_s=3.0, steady_from_deg=45.0, turbulence_sigma_m_s=1.0)


def make_world(vehicle: VehicleParams, seed: int = 7, faults=(), wind: WindConfig | None = TURBULENT) -> World:
    return World(vehicle, SENSORS, wind=wind, faults=faults, seed=seed,
                 position_ned=(0.0, 0.0, -5.0), pwm_us=vehicle.hover_pwm_us())


def run(world: World, seconds: float) -> tuple[list, list]:
    """Fly hover PWM for ``seconds``; return (truth states, delivered samples)."""
    pwm = world.vehicle.hover_pwm_us()
    truths, samples = [], []
    for _ in range(round(seconds / world.dt)):
        samples.extend(world.step(pwm))
        truths.append(world.truth())
    return truths, samples


def by_sensor(samples) -> dict[tuple[str, int], list]:
    out: dict[tuple[str, int], list] = defaultdict(list)
    for s in samples:
        out[(type(s).__name__, s.instance)].append(s)
    return out


def test_same_seed_is_bit_identical_and_other_seeds_differ() -> None:
    v = load_named_vehicle("tarot650")
    a = run(make_world(v, seed=3), 2.0)
    b = run(make_world(v, seed=3), 2.0)
    c = run(make_world(v, seed=4), 2.0)
    assert a == b  # dataclass equality: every float of every truth state and sample
    assert a[0] != c[0] and a[1] != c[1]


def test_world_hover_without_wind_holds_equilibrium(vehicle: VehicleParams) -> None:
    truths, _ = run(make_world(vehicle, wind=None), 10.0)
    assert np.max(np.abs(np.subtract(truths[-1].position_ned, (0, 0, -5.0)))) < 0.01


SAMPLE_KIND = {"imu": "ImuSample", "gps": "GpsSample", "mag": "MagSample", "lidar": "RangeSample",
               "baro": "BaroSample", "esc": "EscSample"}


def test_every_sensor_delivers_at_its_rate() -> None:
    v = load_named_vehicle("modulo_x8")
    world = make_world(v)
    _, samples = run(world, 2.0)
    counts = {k: len(s) for k, s in by_sensor(samples).items()}
    for sensor in world.sensors.sensors:
        kind = SAMPLE_KIND[sensor.target.rstrip("0123456789")]
        expected = (2.0 - sensor.latency_s) * sensor.rate_hz
        if kind == "EscSample":  # one sample per motor, all with instance = motor index
            measured = sum(counts[(kind, i)] for i in range(v.n_motors)) / v.n_motors
        else:
            measured = counts[(kind, sensor.instance)]
        assert abs(measured - expected) <= 1.0, sensor.target


def test_gps_is_delivered_after_its_latency_stamped_with_its_measurement_time() -> None:
    world = make_world(load_named_vehicle("tarot650"))
    gps = next(s for s in world.sensors.sensors if s.target == "gps1")
    pwm = world.vehicle.hover_pwm_us()
    delivered_at = []
    for _ in range(round(1.0 / world.dt)):
        for s in world.step(pwm):
            if isinstance(s, GpsSample) and s.instance == 0:
                delivered_at.append((world.t, s.t))
    assert delivered_at
    for t_delivered, t_measured in delivered_at:
        assert t_delivered - t_measured == pytest.approx(gps.latency_s, abs=world.dt)


FAULT_CASES = [
    # (fault, sample type, instance, accessor of the faulted quantity)
    (Fault("imu1", "offset", (0.5, 0.0, 0.0), field="accel", start=1.0, end=2.0), ImuSample, 0,
     lambda s: s.accel[0]),
    (Fault("imu2", "stuck", field="gyro", start=1.0, end=2.0), ImuSample, 1, lambda s: s.gyro[2]),
    (Fault("lidar1", "offset", -1.0, start=1.0, end=2.0), RangeSample, 0, lambda s: s.distance_m),
    (Fault("lidar2", "gain", 1.5, start=1.0, end=2.0), RangeSample, 1, lambda s: s.distance_m),
    (Fault("imu1", "drift", (0.0, 0.0, 0.1), field="gyro", start=1.0, end=2.0), ImuSample, 0,
     lambda s: s.gyro[2]),
    (Fault("imu2", "noise", (1.0, 1.0, 1.0), field="accel", start=1.0, end=2.0), ImuSample, 1,
     lambda s: s.accel[1]),
    (Fault("gps2", "offset", (5.0, 5.0, 0.0), start=1.0, end=2.0), GpsSample, 1, lambda s: s.lat_deg),
]


@pytest.mark.parametrize(("fault", "kind", "instance", "get"), FAULT_CASES,
                         ids=[f"{c[0].target}-{c[0].kind}" for c in FAULT_CASES])
def test_each_fault_changes_exactly_the_target_inside_its_window(fault, kind, instance, get) -> None:
    v = load_named_vehicle("tarot650")
    _, clean = run(make_world(v), 3.0)
    _, faulty = run(make_world(v, faults=[fault]), 3.0)
    clean_by, faulty_by = by_sensor(clean), by_sensor(faulty)
    target_key = (kind.__name__, instance)
    for key in clean_by:
        if key != target_key:
            assert clean_by[key] == faulty_by[key], f"{key} changed by a fault on {fault.target}"
    assert len(clean_by[target_key]) == len(faulty_by[target_key])
    changed = 0
    for a, b in zip(clean_by[target_key], faulty_by[target_key]):
        inside = fault.start <= a.t < fault.end
        if not inside:
            assert a == b, f"sample at t={a.t} changed outside the window"
        elif get(a) != get(b):
            changed += 1
    inside_count = sum(fault.start <= a.t < fault.end for a in clean_by[target_key])
    assert changed >= inside_count - 1  # a stuck value equals the truth at its first sample
    assert inside_count > 0


def test_dropout_removes_only_the_window() -> None:
    v = load_named_vehicle("tarot650")
    fault = Fault("gps1", "dropout", start=1.0, end=2.0)
    _, samples = run(make_world(v, faults=[fault]), 3.0)
    gps1 = [s.t for s in samples if isinstance(s, GpsSample) and s.instance == 0]
    assert gps1 and not any(1.0 <= t < 2.0 for t in gps1)
    assert any(t >= 2.0 for t in gps1) and any(t < 1.0 for t in gps1)


def test_motor_failure_drops_its_esc_current_and_rpm_in_about_a_second() -> None:
    """The reported current falls through the ESC's filter (τ = 0.3 s) while the rotor coasts
    down (plant: half speed, a quarter of the thrust, after ≈ 0.55 s)."""
    v = load_named_vehicle("modulo_x8")
    world = make_world(v, faults=[Fault("motor6", "fail", start=1.0)], wind=None)
    _, samples = run(world, 3.0)
    esc6 = [s for s in samples if type(s).__name__ == "EscSample" and s.instance == 5]
    for field, fraction in (("current_a", 0.3), ("rpm", 0.5)):
        before = np.mean([getattr(s, field) for s in esc6 if s.t < 1.0])
        below = [s.t for s in esc6 if s.t > 1.0 and getattr(s, field) < fraction * before]
        assert below and 0.3 <= below[0] - 1.0 <= 0.8, field
    current = [s.current_a for s in esc6 if s.t > 2.0]
    assert max(current) < 0.5  # A: noise (0.1 A) about 0 a second after the failure
    truth = world.motors()
    assert truth.effectiveness[5] == 0.0
    assert 0.0 < truth.thrust_n[5] < 0.05 * truth.healthy_thrust_n[5]


def test_lidar_reads_height_over_cos_tilt_in_flight() -> None:
    v = load_named_vehicle("tarot650")
    world = make_world(v, wind=None)
    _, samples = run(world, 1.0)
    lidar = [s.distance_m for s in samples if isinstance(s, RangeSample) and s.instance == 0]
    assert np.mean(lidar) == pytest.approx(5.0, abs=0.02)
    assert all(math.isfinite(d) for d in lidar)
