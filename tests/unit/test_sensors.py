"""Simulated sensors (sitl.sensors) and the shared ESC current model (companion.model.esc).

Statistical tolerances are computed from the sample count: a mean of N values is within
Z·σ/√N, a variance estimate of N zero-mean normals within Z·√(2/N) (relative), with Z = 5.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from companion.config import ConfigError
from companion.model.esc import expected_current_a
from companion.model.frames import quat_from_euler, rotate_body_to_ned, wrap_pi
from companion.samples import EscSample, GpsSample, ImuSample, MagSample, RangeSample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Sensor
from sitl.sensors.barometer import Barometer, isa_pressure_pa
from sitl.sensors.esc import EscTelemetry
from sitl.sensors.gps import Gps
from sitl.sensors.imu import Imu
from sitl.sensors.magnetometer import Magnetometer, earth_field_ned
from sitl.sensors.noise import GaussMarkov, RandomWalk
from sitl.sensors.rangefinder import Rangefinder
from sitl.sensors.suite import SensorSuite, default_sensor_config_path, load_sensor_config

Z = 5.0
G = 9.80665
F_MAX_N = 6.37
CONFIG = load_sensor_config(default_sensor_config_path())
DEFAULT_TEXT = default_sensor_config_path().read_text()


def truth(t: float = 0.0, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
          q=(1.0, 0.0, 0.0, 0.0)) -> TruthState:
    return TruthState(t=t, position_ned=tuple(position), velocity_ned=tuple(velocity),
                      quaternion=tuple(q), rates_body=(0.0, 0.0, 0.0),
                      specific_force_body=(0.0, 0.0, -G), on_ground=False)


def motors(effectiveness=(1.0, 1.0, 1.0, 1.0), thrust_n: float = 4.0,
           speed_rad_s: float = 500.0) -> MotorTruth:
    n = len(effectiveness)
    return MotorTruth(pwm_us=(1700.0,) * n, healthy_thrust_n=(thrust_n,) * n,
                      thrust_n=tuple(e * thrust_n for e in effectiveness),
                      effectiveness=tuple(effectiveness), speed_rad_s=(speed_rad_s,) * n)


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def run(suite: SensorSuite, duration_s: float, dt: float = 0.0025) -> dict[str, list]:
    """World-like loop: every due sensor measures; returns the fields per target."""
    out: dict[str, list] = {s.target: [] for s in suite.sensors}
    m = motors()
    for k in range(round(duration_s / dt)):
        t = k * dt
        tr = truth(t, position=(1.0, 2.0, -3.0 - 0.1 * t))
        for sensor in suite.sensors:
            if sensor.due(t):
                out[sensor.target].append(sensor.measure(tr, m))
    return out


# --- suite, config and interface -------------------------------------------------------------

def test_default_suite_has_the_duplicated_sensor_set() -> None:
    suite = SensorSuite(CONFIG, 4, F_MAX_N, seed=1)
    targets = [s.target for s in suite.sensors]
    assert targets == ["imu1", "imu2", "gps1", "gps2", "mag1", "mag2", "lidar1", "lidar2",
                       "baro", "esc"]
    rates = {s.target: s.rate_hz for s in suite.sensors}
    assert rates["imu1"] >= 200.0 and 5.0 <= rates["gps1"] <= 10.0
    assert all(isinstance(s, Sensor) and s.latency_s >= 0.0 for s in suite.sensors)
    assert [s.instance for s in suite.sensors] == [0, 1, 0, 1, 0, 1, 0, 1, 0, 0]


def test_fields_and_samples_of_every_sensor() -> None:
    suite = SensorSuite(CONFIG, 4, F_MAX_N, seed=1)
    shapes = {"imu1": {"accel": 3, "gyro": 3}, "gps1": {"position": 3, "velocity": 3},
              "mag1": {"field": 3}, "lidar1": {"distance": 1}, "baro": {"pressure": 1},
              "esc": {"current": 4, "rpm": 4}}
    kinds = {"imu1": ImuSample, "gps1": GpsSample, "mag1": MagSample, "lidar1": RangeSample,
             "esc": EscSample}
    for sensor in suite.sensors:
        if sensor.target not in shapes:
            continue
        fields = sensor.measure(truth(position=(0.0, 0.0, -3.0)), motors())
        assert {k: v.shape for k, v in fields.items()} == {
            k: (n,) for k, n in shapes[sensor.target].items()}
        assert all(v.dtype == np.float64 for v in fields.values())
        samples = sensor.to_samples(0.5, fields)
        assert all(s.t == 0.5 for s in samples)
        if sensor.target in kinds:
            assert all(type(s) is kinds[sensor.target] for s in samples)
        if sensor.target == "esc":
            assert [s.instance for s in samples] == [0, 1, 2, 3]


def test_same_seed_is_bit_identical_and_another_seed_differs() -> None:
    a = run(SensorSuite(CONFIG, 4, F_MAX_N, seed=7), 1.0)
    b = run(SensorSuite(CONFIG, 4, F_MAX_N, seed=7), 1.0)
    c = run(SensorSuite(CONFIG, 4, F_MAX_N, seed=8), 1.0)
    for target in a:
        assert len(a[target]) > 0
        for fa, fb, fc in zip(a[target], b[target], c[target]):
            for key in fa:
                assert fa[key].tobytes() == fb[key].tobytes(), target
        assert any(not np.array_equal(fa[key], fc[key])
                   for fa, fc in zip(a[target], c[target]) for key in fa), target


def test_a_sensors_stream_does_not_depend_on_the_other_sensors() -> None:
    with_imu3 = replace(CONFIG, imus=CONFIG.imus + (replace(CONFIG.imus[0], target="imu3"),))
    base = run(SensorSuite(CONFIG, 4, F_MAX_N, seed=3), 0.5)
    more = run(SensorSuite(with_imu3, 4, F_MAX_N, seed=3), 0.5)
    assert len(more["imu3"]) == len(more["imu1"])
    for target, readings in base.items():
        for fa, fb in zip(readings, more[target]):
            assert all(np.array_equal(fa[k], fb[k]) for k in fa), target


@pytest.mark.parametrize("dt", [0.001, 0.0025, 0.003])
def test_sample_times_are_k_over_rate_without_drift(dt: float) -> None:
    suite = SensorSuite(CONFIG, 4, F_MAX_N, seed=1)
    duration = 20.0
    times: dict[str, list[float]] = {s.target: [] for s in suite.sensors}
    t = 0.0
    for _ in range(round(duration / dt)):  # accumulated clock, as a world may keep it
        for sensor in suite.sensors:
            if sensor.due(t):
                times[sensor.target].append(t)
        t += dt
    for sensor in suite.sensors:
        got = np.array(times[sensor.target])
        period = 1.0 / sensor.rate_hz
        k = np.arange(len(got))
        if period >= dt:
            assert len(got) == round(duration * sensor.rate_hz)
            # each sample is taken at the first step at or after its time k/rate
            assert np.all(got >= k * period - 1e-9) and np.all(got < k * period + dt - 1e-9)
        else:  # sensor faster than the world: one sample per step
            assert len(got) == round(duration / dt)


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    assert old in DEFAULT_TEXT
    path = tmp_path / "sensors.toml"
    path.write_text(DEFAULT_TEXT.replace(old, new, 1))
    return path


@pytest.mark.parametrize(("old", "new", "key", "detail"), [
    ("gyro_noise_rad_s_rthz = 1.75e-4", "gyro_noise_rad_s_rthz = -1.75e-4",
     "imu.gyro_noise_rad_s_rthz", "out of range, allowed [0.0, 0.1]"),
    ("[imu.imu2]\n", "[imu.imu2]\naccel_noise_m_s2_rthz = -0.1\n",
     "imu.imu2.accel_noise_m_s2_rthz", "out of range, allowed [0.0, 1.0]"),
    ("noise_m = 0.025", "noise_m = -0.025", "lidar.noise_m", "out of range, allowed [0.0, 1.0]"),
    ("[imu]\n", "[imu]\ngyro_noize = 1.0\n", "imu.gyro_noize", "unknown key"),
    ("[lidar.lidar2]\n", "[lidar.lidar2]\n[lidar.lidar3]\n", "lidar.lidar3", "unknown key"),
    ("rate_hz = 400.0", "rate_hz = 100.0", "imu.rate_hz", "out of range, allowed [200.0, 8000.0]"),
    ("rate_hz = 5.0", "rate_hz = 50.0", "gps.rate_hz", "out of range, allowed [1.0, 20.0]"),
    ("rate_hz = 10.0", "rate_hz = 0.0", "esc.rate_hz", "out of range, allowed [1.0, 100.0]"),
    ("min_m = 0.2", "min_m = 50.0", "lidar.min_m", "out of range, allowed [0.0, 10.0]"),
    ("max_m = 40.0", "max_m = 0.1", "lidar.max_m", "must be greater than min_m 0.2"),
    ("[gps.gps2]\n", "", "gps.gps2", "missing (required)"),
    ("hdop = 0.9", 'hdop = "low"', "gps.hdop", "is not a number"),
])
def test_config_errors_name_file_key_and_range(tmp_path: Path, old: str, new: str, key: str,
                                               detail: str) -> None:
    path = _edit(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        load_sensor_config(path)
    assert err.value.source == str(path)
    assert err.value.key == key
    assert detail in str(err.value) and str(path) in str(err.value)


def test_instance_tables_override_shared_values(tmp_path: Path) -> None:
    path = _edit(tmp_path, "[gps.gps2]\n", "[gps.gps2]\noffset_ned_m = [1.0, -2.0, 0.5]\n")
    config = load_sensor_config(path)
    assert config.gps[0].offset_ned_m == (0.0, 0.0, 0.0)
    assert config.gps[1].offset_ned_m == (1.0, -2.0, 0.5)
    assert config.mags[0].hard_iron_gauss != config.mags[1].hard_iron_gauss


# --- noise processes ------------------------------------------------------------------------

def test_random_walk_std_grows_as_sqrt_of_steps() -> None:
    n = 2000
    walk = RandomWalk(rng(), np.zeros(n), np.full(n, 0.1), rows=64)  # several refills
    values = np.array([walk.next() for _ in range(400)])
    for k in (4, 100, 400):
        var = np.mean(values[k - 1] ** 2)
        assert var == pytest.approx(0.01 * k, rel=Z * math.sqrt(2.0 / n))


def test_gauss_markov_is_stationary_with_the_right_correlation() -> None:
    n, std, tau, dt = 2000, 2.0, 10.0, 1.0
    process = GaussMarkov(rng(), np.full(n, std), tau, dt)
    values = np.array([process.next().copy() for _ in range(50)])
    for k in (0, 49):
        assert math.sqrt(np.mean(values[k] ** 2)) == pytest.approx(std, rel=Z * math.sqrt(0.5 / n))
    rho = math.exp(-dt / tau)
    corr = np.mean(values[1:] * values[:-1]) / np.mean(values**2)
    assert corr == pytest.approx(rho, abs=Z * (1.0 - rho**2) / math.sqrt(n))


# --- IMU --------------------------------------------------------------------------------------

def quiet_imu(**changes: float):
    zero = dict(accel_bias_m_s2=0.0, accel_bias_walk_m_s3_rthz=0.0, gyro_bias_rad_s=0.0,
                gyro_bias_walk_rad_s2_rthz=0.0)
    return replace(CONFIG.imus[0], **{**zero, **changes})


def test_imu_at_rest_reads_gravity_with_the_configured_white_noise() -> None:
    config = quiet_imu()
    imu = Imu(config, rng(4))
    n = 20000
    readings = [imu.measure(truth(), motors()) for _ in range(n)]
    accel = np.array([r["accel"] for r in readings])
    gyro = np.array([r["gyro"] for r in readings])
    root_rate = math.sqrt(config.rate_hz)
    for data, truth_value, sigma in (
        (accel, [0.0, 0.0, -G], config.accel_noise_m_s2_rthz * root_rate),
        (gyro, [0.0, 0.0, 0.0], config.gyro_noise_rad_s_rthz * root_rate),
    ):
        assert np.all(np.abs(data.mean(axis=0) - truth_value) < Z * sigma / math.sqrt(n))
        assert np.all(np.abs(data.std(axis=0) / sigma - 1.0) < Z / math.sqrt(2.0 * n))


def test_gyro_bias_random_walk_grows_as_sqrt_t() -> None:
    walk = 1.0e-3
    config = quiet_imu(gyro_noise_rad_s_rthz=0.0, gyro_bias_walk_rad_s2_rthz=walk)
    n_imus, steps = 60, 4000
    gyro = np.empty((steps, n_imus, 3))
    at_rest, m = truth(), motors()
    for j in range(n_imus):
        imu = Imu(config, rng(100 + j))
        for k in range(steps):
            gyro[k, j] = imu.measure(at_rest, m)["gyro"]
    tolerance = Z * math.sqrt(2.0 / (3 * n_imus))
    for k in (40, 400, 4000):  # 0.1 s, 1 s, 10 s
        t = k / config.rate_hz
        var = np.mean(gyro[k - 1] ** 2)
        assert var == pytest.approx(walk**2 * t, rel=tolerance)


def test_imu_turn_on_bias_is_constant_without_walk() -> None:
    config = replace(quiet_imu(accel_bias_m_s2=0.05), accel_noise_m_s2_rthz=0.0)
    imu = Imu(config, rng(5))
    first = imu.measure(truth(), motors())["accel"]
    assert np.any(first != [0.0, 0.0, -G])
    for _ in range(100):
        assert np.array_equal(imu.measure(truth(), motors())["accel"], first)


# --- GPS --------------------------------------------------------------------------------------

def test_gps_ned_geodetic_roundtrip_with_noise_zeroed() -> None:
    offset = (1.0, -2.0, 0.5)
    config = replace(CONFIG.gps[1], position_white_m=(0.0,) * 3, position_gm_m=(0.0,) * 3,
                     velocity_white_m_s=(0.0,) * 3, offset_ned_m=offset)
    origin = CONFIG.origin
    gps = Gps(config, origin, rng())
    position, velocity = (123.4, -56.7, -8.9), (1.5, -0.5, 0.2)
    [sample] = gps.to_samples(2.0, gps.measure(truth(position=position, velocity=velocity),
                                               motors()))
    assert isinstance(sample, GpsSample) and sample.instance == 1
    back = pymap3d.geodetic2ned(sample.lat_deg, sample.lon_deg, sample.alt_m,
                                origin.lat_deg, origin.lon_deg, origin.alt_m)
    assert np.allclose(back, np.add(position, offset), rtol=0.0, atol=1e-3)
    assert sample.vel_ned == velocity
    assert (sample.fix_type, sample.satellites, sample.hdop) == (3, 14, 0.9)


def test_gps_position_error_has_white_plus_gauss_markov_std() -> None:
    config = replace(CONFIG.gps[0], velocity_white_m_s=(0.0,) * 3)
    n = 400
    first_errors = np.array([Gps(config, CONFIG.origin, rng(j)).measure(truth(), motors())
                             ["position"] for j in range(n)])
    expected = np.hypot(config.position_white_m, config.position_gm_m)
    assert np.all(np.abs(first_errors.std(axis=0) / expected - 1.0) < Z / math.sqrt(2.0 * n))


# --- rangefinder ------------------------------------------------------------------------------

def test_lidar_reads_height_over_cos_tilt_and_nothing_outside_its_range() -> None:
    config = replace(CONFIG.rangefinders[0], noise_m=0.0)
    lidar = Rangefinder(config, rng())

    def read(height: float, roll_deg: float = 0.0, pitch_deg: float = 0.0) -> list:
        q = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), 0.3)
        return lidar.to_samples(0.0, lidar.measure(truth(position=(0.0, 0.0, -height), q=q),
                                                   motors()))

    [sample] = read(3.0, 20.0, -15.0)
    cos_tilt = math.cos(math.radians(20.0)) * math.cos(math.radians(15.0))
    assert sample.distance_m == pytest.approx(3.0 / cos_tilt, abs=1e-12)
    assert (sample.min_m, sample.max_m) == (config.min_m, config.max_m)
    assert read(config.max_m + 1.0) == []
    assert read(0.5 * config.min_m) == []
    assert read(config.max_m * 0.9, roll_deg=35.0) == []   # slant distance beyond max
    assert read(3.0, roll_deg=config.max_tilt_deg + 1.0) == []
    assert read(3.0, roll_deg=180.0) == []                  # upside down

    mounted = Rangefinder(replace(config, mount_height_m=0.1), rng())
    fields = mounted.measure(truth(position=(0.0, 0.0, -3.0)), motors())
    assert fields["distance"][0] == pytest.approx(3.1, abs=1e-12)


def test_lidar_noise_has_the_configured_std() -> None:
    config = CONFIG.rangefinders[0]
    lidar = Rangefinder(config, rng(2))
    n = 5000
    d = np.array([lidar.measure(truth(position=(0.0, 0.0, -5.0)), motors())["distance"][0]
                  for _ in range(n)])
    assert abs(d.mean() - 5.0) < Z * config.noise_m / math.sqrt(n)
    assert abs(d.std() / config.noise_m - 1.0) < Z / math.sqrt(2.0 * n)


# --- magnetometer -----------------------------------------------------------------------------

def test_mag_heading_follows_yaw_plus_declination() -> None:
    config = replace(CONFIG.mags[0], noise_gauss=0.0, hard_iron_gauss=(0.0, 0.0, 0.0))
    origin = CONFIG.origin
    mag = Magnetometer(config, origin, rng())
    declination = math.radians(origin.declination_deg)
    for yaw_deg in range(-180, 180, 15):
        yaw = math.radians(yaw_deg)
        bx, by, bz = mag.measure(truth(q=quat_from_euler(0.0, 0.0, yaw)), motors())["field"]
        magnetic_heading = math.atan2(-by, bx)
        assert wrap_pi(magnetic_heading + declination - yaw) == pytest.approx(0.0, abs=1e-12)
        assert math.degrees(math.atan2(bz, math.hypot(bx, by))) == pytest.approx(
            origin.inclination_deg, abs=1e-9)
        assert math.sqrt(bx * bx + by * by + bz * bz) == pytest.approx(origin.field_gauss)


def test_mag_rotates_the_earth_field_into_the_body_and_adds_hard_iron() -> None:
    hard_iron = (0.01, -0.02, 0.03)
    config = replace(CONFIG.mags[0], noise_gauss=0.0, hard_iron_gauss=hard_iron)
    mag = Magnetometer(config, CONFIG.origin, rng())
    q = quat_from_euler(0.4, -0.3, 2.0)
    body = mag.measure(truth(q=q), motors())["field"] - hard_iron
    assert np.allclose(rotate_body_to_ned(q, body), earth_field_ned(CONFIG.origin), atol=1e-12)


# --- barometer --------------------------------------------------------------------------------

def test_baro_reads_isa_pressure_at_origin_altitude_plus_height() -> None:
    assert isa_pressure_pa(0.0) == 101325.0
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=0.5)  # ISA table value
    config = replace(CONFIG.baro, noise_pa=0.0, drift_pa_rts=0.0)
    baro = Barometer(config, CONFIG.origin.alt_m, rng())
    [sample] = baro.to_samples(1.0, baro.measure(truth(position=(0.0, 0.0, -10.0)), motors()))
    assert sample.pressure_pa == isa_pressure_pa(CONFIG.origin.alt_m + 10.0)
    assert sample.temperature_c == config.temperature_c


# --- ESC --------------------------------------------------------------------------------------

def test_expected_current_model() -> None:
    idle, full = 0.5, 10.0
    assert expected_current_a(0.0, F_MAX_N, idle, full) == 0.0      # stopped motor
    assert expected_current_a(-1.0, F_MAX_N, idle, full) == 0.0
    assert expected_current_a(F_MAX_N, F_MAX_N, idle, full) == pytest.approx(full)
    assert expected_current_a(2 * F_MAX_N, F_MAX_N, idle, full) == pytest.approx(full)
    half = expected_current_a(F_MAX_N / 2, F_MAX_N, idle, full)
    assert isinstance(half, float) and half == pytest.approx(idle + (full - idle) * 0.5**1.5)
    many = expected_current_a([0.0, 1.0, 2.0, 3.0], F_MAX_N, idle, full)
    assert many.shape == (4,) and np.all(np.diff(many) > 0)


def quiet_esc() -> EscTelemetry:
    config = replace(CONFIG.esc, current_noise_a=0.0, rpm_noise=0.0)
    return EscTelemetry(config, 4, F_MAX_N, rng())


def test_esc_current_falls_below_5_percent_within_0p6_to_1p5_s_of_a_failure() -> None:
    esc = quiet_esc()
    t_fail = 3.05
    currents, times = [], []
    for k in range(80):  # 8 s at 10 Hz
        t = k / esc.rate_hz
        effectiveness = (1.0, 1.0, 1.0, 0.0 if t >= t_fail else 1.0)
        currents.append(esc.measure(truth(t), motors(effectiveness))["current"][3])
        times.append(t)
    currents, times = np.array(currents), np.array(times)
    before = currents[times < t_fail][-1]
    expected = expected_current_a(4.0, F_MAX_N, CONFIG.esc.idle_current_a,
                                  CONFIG.esc.max_current_a)
    assert before == pytest.approx(expected)
    first_low = times[(times > t_fail) & (currents < 0.05 * before)][0]
    assert 0.6 <= first_low - t_fail <= 1.5
    assert currents[-1] < 1e-6


def test_esc_lag_is_exact_at_the_telemetry_rate() -> None:
    # a linear load ramp from steady state: the lag's output is known in closed form
    esc = quiet_esc()
    tau = CONFIG.esc.current_time_constant_s
    full = expected_current_a(4.0, F_MAX_N, CONFIG.esc.idle_current_a, CONFIG.esc.max_current_a)
    slope = 0.2  # effectiveness per second
    for k in range(30):
        t = k / esc.rate_hz
        current = esc.measure(truth(t), motors((1.0, 1.0, 1.0, 1.0 - slope * t)))["current"][3]
        exact = full * (1.0 - slope * t) + full * slope * tau * (1.0 - math.exp(-t / tau))
        assert current == pytest.approx(exact, rel=1e-12)


def test_esc_half_effectiveness_gives_half_current_and_rpm_from_speed() -> None:
    esc = EscTelemetry(CONFIG.esc, 4, F_MAX_N, rng(9))
    n = 50
    readings = [esc.measure(truth(k / esc.rate_hz), motors((1.0, 0.5, 1.0, 1.0)))
                for k in range(10 + n)][10:]  # 1 s to settle
    current = np.mean([r["current"] for r in readings], axis=0)
    rel = Z * CONFIG.esc.current_noise_a / math.sqrt(n) * math.sqrt(1.0 + 0.25) / current[0]
    assert current[1] / current[0] == pytest.approx(0.5, abs=rel)
    rpm = np.mean([r["rpm"] for r in readings], axis=0)
    assert np.allclose(rpm, 500.0 * 60.0 / (2.0 * math.pi),
                       atol=Z * CONFIG.esc.rpm_noise / math.sqrt(n))
    [first, *_] = esc.to_samples(1.0, readings[0])
    assert (first.voltage_v, first.temperature_c) == (CONFIG.esc.voltage_v,
                                                      CONFIG.esc.temperature_c)
