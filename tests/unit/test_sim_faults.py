"""SIM_* parameters → our faults and wind (sitl/vehicle/sim_faults.py), and the small schedule /
world methods it relies on (FaultSchedule.remove, World.set_wind)."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest

from companion.faults import Fault, FaultSchedule
from companion.model.params import VehicleParams, load_named_vehicle
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.params import ParamStore
from sitl.vehicle.sim_faults import SimFaults
from sitl.wind import Gust, WindConfig
from sitl.world import World

SENSORS = load_sensor_config(default_sensor_config_path())
ORIGIN = SENSORS.origin
#: ArduPilot SITL's default home (CMAC), where the fixtures were recorded
CMAC = (-35.363262, 149.165237, 584.0)
#: the fixtures' sensor set (configs/ardupilot/ftc_sensors.parm, without its SIM_SONAR_RND):
#: a second GPS and two rangefinders are configured
FTC_SENSORS = {"SIM_GPS2_ENABLE": 1, "GPS2_TYPE": 1, "RNGFND1_TYPE": 100, "RNGFND2_TYPE": 100}
#: faults a scenario put in the schedule before SimFaults existed
SCENARIO = (Fault("gps1", "offset", (1.0, 2.0, 3.0), start=0.5),
            Fault("imu1", "gain", (1.1, 1.1, 1.1), field="accel"),
            Fault("lidar2", "dropout", start=9.0))
DT = 0.0025


def make(vehicle: VehicleParams | None = None, *, seed: int = 5, faults=SCENARIO,
         wind: WindConfig | None = None, origin=(ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m),
         overrides=FTC_SENSORS) -> tuple[ParamStore, World, SimFaults]:
    vehicle = vehicle or load_named_vehicle("tarot650")
    params = ParamStore.load(overrides=overrides)
    world = World(vehicle, SENSORS, wind=wind, faults=faults, seed=seed,
                  position_ned=(0.0, 0.0, -5.0), pwm_us=vehicle.hover_pwm_us())
    return params, world, SimFaults(params, world, vehicle.servo_map, *origin)


def spec(fault: Fault) -> tuple:
    return (fault.target, fault.kind, fault.field, fault.value)


def step(world: World, sim: SimFaults, seconds: float) -> list:
    samples = []
    for _ in range(round(seconds / world.dt)):
        samples.extend(world.step(sim.engine_pwm(world.vehicle.hover_pwm_us())))
    return samples


NOISE = 0.02 / math.sqrt(3.0)
CASES = {
    "gps2 glitch altitude": ({"SIM_GPS2_GLTCH_Z": 3.0},
                             [("gps2", "offset", "position", (0.0, 0.0, -3.0))]),
    "gps1 disabled": ({"SIM_GPS1_ENABLE": 0}, [("gps1", "dropout", "position", ())]),
    "gps2 disabled": ({"SIM_GPS2_ENABLE": 0}, [("gps2", "dropout", "position", ())]),
    "gps2 not configured": ({"GPS2_TYPE": 0}, [("gps2", "dropout", "position", ())]),
    "accel bias": ({"SIM_ACC1_BIAS_Y": 0.5}, [("imu1", "offset", "accel", (0.0, 0.5, 0.0))]),
    "gyro bias": ({"SIM_GYR2_BIAS_Z": 0.25}, [("imu2", "offset", "gyro", (0.0, 0.0, 0.25))]),
    "accel failure value": ({"SIM_ACCEL2_FAIL": 3.0},
                            [("imu2", "gain", "accel", (0.0, 0.0, 0.0)),
                             ("imu2", "offset", "accel", (3.0, 3.0, 3.0))]),
    "accel freeze imu2": ({"SIM_ACC_FAIL_MSK": 2}, [("imu2", "stuck", "accel", ())]),
    "gyro freeze imu1": ({"SIM_GYR_FAIL_MSK": 1}, [("imu1", "stuck", "gyro", ())]),
    "sonar noise": ({"SIM_SONAR_RND": 0.02}, [("lidar1", "noise", "distance", (NOISE,)),
                                              ("lidar2", "noise", "distance", (NOISE,))]),
    "no esc telemetry": ({"SIM_ESC_TELEM": 0}, [("esc", "dropout", "current", ())]),
    "rangefinder 2 offset": ({"SIM_FTC_RF2_OFS": 0.5},
                             [("lidar2", "offset", "distance", (0.5,))]),
    "rangefinder 1 failed": ({"SIM_FTC_RF1_FAIL": 1}, [("lidar1", "dropout", "distance", ())]),
    "imu1 everything, ArduPilot's order": (
        {"SIM_ACC_FAIL_MSK": 1, "SIM_ACCEL1_FAIL": 2.0, "SIM_ACC1_BIAS_X": 1.0},
        [("imu1", "offset", "accel", (1.0, 0.0, 0.0)), ("imu1", "gain", "accel", (0.0, 0.0, 0.0)),
         ("imu1", "offset", "accel", (2.0, 2.0, 2.0)), ("imu1", "stuck", "accel", ())]),
}


@pytest.mark.parametrize("case", CASES)
def test_each_parameter_adds_exactly_its_faults_and_neutral_removes_exactly_those(case) -> None:
    values, expected = CASES[case]
    params, world, sim = make()
    assert sim.faults == () and world.faults.faults == SCENARIO
    step(world, sim, 0.01)
    for name, value in values.items():
        params.set(name, value)
    assert [spec(f)[:3] for f in sim.faults] == [e[:3] for e in expected]
    assert [f.value for f in sim.faults] == [pytest.approx(e[3]) for e in expected]
    assert all(f.start == world.t and f.end == math.inf for f in sim.faults)
    ours = world.faults.faults[len(SCENARIO):]
    assert world.faults.faults[:len(SCENARIO)] == SCENARIO
    assert len(ours) == len(sim.faults) and all(a is b for a, b in zip(ours, sim.faults))
    for name in values:
        params.set(name, params.info(name).default if name not in FTC_SENSORS else 1)
    assert sim.faults == ()
    assert len(world.faults.faults) == len(SCENARIO)
    assert all(a is b for a, b in zip(world.faults.faults, SCENARIO))


def test_values_set_before_construction_apply_at_once() -> None:
    _, world, sim = make(overrides=FTC_SENSORS | {"SIM_SONAR_RND": 0.02, "SIM_GPS2_ENABLE": 0})
    assert {spec(f)[:2] for f in sim.faults} == {("gps2", "dropout"), ("lidar1", "noise"),
                                                 ("lidar2", "noise")}
    assert all(f.start == 0.0 for f in sim.faults)


def test_bias_set_after_failure_still_acts_before_it_and_unchanged_faults_are_kept() -> None:
    params, world, sim = make()
    params.set("SIM_ACCEL1_FAIL", 2.0)
    params.set("SIM_ACC1_BIAS_Z", 5.0)  # re-adds the failure behind the bias
    assert [f.kind for f in sim.faults] == ["offset", "gain", "offset"]
    x = np.array([0.1, 0.2, -9.8])
    assert np.allclose(world.faults.apply("imu1", "accel", 1.0, x), 2.0)  # every axis reads 2
    bias, gain, fail = sim.faults
    params.set("SIM_ACC_FAIL_MSK", 1)  # only appends the freeze
    assert sim.faults[:3] == (bias, gain, fail) and all(
        a is b for a, b in zip(sim.faults, (bias, gain, fail)))
    params.set("SIM_GYR_FAIL_MSK", 2)  # another group: imu1's accel faults untouched
    assert all(a is b for a, b in zip(sim.faults, (bias, gain, fail)))


def test_faults_removed_by_someone_else_do_not_break_the_next_change() -> None:
    params, world, sim = make()
    params.set("SIM_GPS1_GLTCH_X", 1e-5)
    world.faults.clear("gps1")  # console: clear gps1 (scenario's offset and ours)
    params.set("SIM_GPS1_GLTCH_X", 0.0)
    assert sim.faults == () and world.faults.faults == SCENARIO[1:]


def test_close_removes_our_faults_and_stops_listening() -> None:
    params, world, sim = make()
    params.set("SIM_ESC_TELEM", 0)
    sim.close()
    params.set("SIM_FTC_RF1_FAIL", 1)
    assert sim.faults == () and world.faults.faults == SCENARIO


# --- GPS glitch in degrees --------------------------------------------------------------------
def glitch_ned(origin, dlat: float, dlon: float, dalt: float = 0.0) -> tuple[float, ...]:
    params, _, sim = make(faults=(), origin=origin)
    for axis, value in zip("XYZ", (dlat, dlon, dalt)):
        params.set(f"SIM_GPS1_GLTCH_{axis}", value)
    (fault,) = sim.faults
    return fault.value


def test_gps_glitch_of_the_fixture_is_5_m_north_5_m_east_at_cmac() -> None:
    # ardupilot_quad_gps1_glitch.tlog: X = 4.4916e-5, Y = 5.508e-5 deg moved GPS_RAW_INT by
    # (5.08, 5.07) m N, E relative to SIMSTATE (mean over the glitch, less the 0.09 m lag error
    # before it). The fixture README's "+6.1 m east" is 5 m / cos(lat), not what ArduPilot did.
    # Parameters are float32, as ArduPilot stores them.
    north, east, down = glitch_ned(CMAC, 4.4916e-5, 5.508e-5)
    assert north == pytest.approx(5.0, abs=0.05) and east == pytest.approx(5.0, abs=0.05)
    assert down == 0.0


def test_gps_glitch_at_our_origin_follows_the_wgs84_radii() -> None:
    lat = math.radians(ORIGIN.lat_deg)
    a, e2 = 6378137.0, 6.69437999014e-3
    w = 1.0 - e2 * math.sin(lat) ** 2
    meridian, normal = a * (1.0 - e2) / w ** 1.5, a / math.sqrt(w)
    dlat, dlon = np.float32(4.4916e-5).item(), np.float32(5.508e-5).item()
    north, east, down = glitch_ned((ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.alt_m), dlat, dlon, 2.0)
    assert north == pytest.approx(meridian * math.radians(dlat), abs=0.01)
    assert east == pytest.approx(normal * math.cos(lat) * math.radians(dlon), abs=0.01)
    assert east == pytest.approx(4.00, abs=0.01)  # the same degrees are fewer metres at 49.4° N
    assert down == -2.0


# --- through a world --------------------------------------------------------------------------
def by_sensor(samples) -> dict:
    out: dict = defaultdict(list)
    for s in samples:
        out[(type(s).__name__, s.instance)].append(s)
    return out


@pytest.mark.parametrize(("name", "value", "changed"), [
    ("SIM_GPS1_GLTCH_X", 1e-5, {("GpsSample", 0)}),  # samples number instances from 0
    ("SIM_FTC_RF2_OFS", 0.7, {("RangeSample", 1)}),
    ("SIM_SONAR_RND", 0.05, {("RangeSample", 0), ("RangeSample", 1)}),
    ("SIM_ACC2_BIAS_X", 0.3, {("ImuSample", 1)}),
])
def test_only_the_target_sensor_changes_after_the_parameter_set(name, value, changed) -> None:
    _, ref_world, ref_sim = make(seed=11, faults=())
    params, world, sim = make(seed=11, faults=())
    before_ref, before = step(ref_world, ref_sim, 0.5), step(world, sim, 0.5)
    assert before_ref == before
    params.set(name, value)
    ref, got = by_sensor(step(ref_world, ref_sim, 1.0)), by_sensor(step(world, sim, 1.0))
    assert ref.keys() == got.keys() and changed <= ref.keys()
    for key in ref:
        assert (ref[key] != got[key]) == (key in changed), key


def test_engine_fail_on_servo5_stops_motor_8_of_the_x8() -> None:
    x8 = load_named_vehicle("modulo_x8")
    params, world, sim = make(x8, faults=())
    hover = (1500.0,) * 8
    assert sim.engine_pwm(hover) == hover
    params.set("SIM_ENGINE_MUL", 0.0)
    params.set("SIM_ENGINE_FAIL", 16)  # SERVO5 (bit 4) drives our motor 8 on the X8
    assert sim.engine_pwm(hover) == (1500.0,) * 7 + (1000.0,)
    params.set("SIM_ENGINE_MUL", 0.5)
    assert sim.engine_pwm(hover) == (1500.0,) * 7 + (1250.0,)
    params.set("SIM_ENGINE_FAIL", 16 | 1 << 20)  # SERVO21 drives no motor: ignored
    assert sim.engine_pwm(hover) == (1500.0,) * 7 + (1250.0,)
    params.set("SIM_ENGINE_FAIL", -1)  # every bit
    assert sim.engine_pwm(hover) == (1250.0,) * 8
    params.set("SIM_ENGINE_FAIL", 0)
    assert sim.engine_pwm(hover) == hover
    params.set("SIM_ENGINE_FAIL", 16)
    params.set("SIM_ENGINE_MUL", 0.0)
    step(world, sim, 0.05)
    assert world.motors().pwm_us[7] == 1000.0 and world.motors().thrust_n[7] < 0.1
    assert sim.faults == ()  # the PWM is changed, no fault is scheduled
    with pytest.raises(ValueError, match="8 motors"):
        sim.engine_pwm(hover[:4])


# --- wind -------------------------------------------------------------------------------------
def test_wind_from_the_east_moves_the_air_west_and_zero_is_calm_again() -> None:
    params, world, sim = make(faults=())
    assert world.wind is None
    params.set("SIM_WIND_DIR", 90.0)
    assert world.wind is None  # direction alone: still calm
    params.set("SIM_WIND_SPD", 5.0)
    step(world, sim, 0.01)
    assert world.air_velocity_ned == pytest.approx((0.0, -5.0, 0.0), abs=1e-9)
    params.set("SIM_WIND_SPD", 0.0)
    assert world.wind is None and world.air_velocity_ned == (0.0, 0.0, 0.0)


def test_sim_wind_replaces_steady_and_turbulence_and_keeps_gusts_and_force() -> None:
    gust = Gust(start_s=2.0, duration_s=1.0, amplitude_m_s=4.0, from_deg=0.0)
    scenario = WindConfig(steady_speed_m_s=3.0, steady_from_deg=45.0, turbulence_sigma_m_s=0.5,
                          turbulence_length_m=50.0, gusts=(gust,), force_n=(1.0, 0.0, 0.0))
    params, world, _ = make(faults=(), wind=scenario)
    assert world.wind.cfg == scenario  # kept until a SIM_WIND_* parameter is set
    params.set("SIM_WIND_TURB", 1.0)
    assert world.wind.cfg == WindConfig(0.0, 180.0, 1.0, 50.0, gusts=(gust,), force_n=(1.0, 0, 0))
    params.set("SIM_WIND_TURB", 0.0)
    assert world.wind is not None and world.wind.cfg.force_n == (1.0, 0.0, 0.0)


def test_wind_changes_are_reproducible() -> None:
    def air(seed: int) -> list:
        params, world, sim = make(seed=seed, faults=())
        out = []
        for k in range(200):
            if k in (20, 120):
                params.set("SIM_WIND_TURB", 1.0 + k / 100.0)
                params.set("SIM_WIND_SPD", 2.0)
            step(world, sim, DT)
            out.append(world.air_velocity_ned)
        return out

    a, b, c = air(3), air(3), air(4)
    assert a == b and a != c
    assert a[19] == (0.0, 0.0, 0.0) and a[20] != a[21]


# --- bad values -------------------------------------------------------------------------------
def test_bad_values_never_crash() -> None:
    params, world, sim = make(load_named_vehicle("modulo_x8"), faults=())
    assert params.set("SIM_GPS1_GLTCH_X", math.nan) is None  # ParamStore drops NaN/inf
    params.set("SIM_ACC_FAIL_MSK", 4 | 8 | 64)  # IMU3+ only: ignored
    params.set("SIM_GYR_FAIL_MSK", 4)
    assert sim.faults == ()
    params.set("SIM_ACC_FAIL_MSK", -1)  # INT8 −1: every bit
    assert {f.target for f in sim.faults} == {"imu1", "imu2"}
    params.set("SIM_SONAR_RND", -0.02)  # ArduPilot's ±RND noise has the same spread
    assert [f.value for f in sim.faults if f.kind == "noise"] == [pytest.approx((NOISE,))] * 2
    for name, value in (("SIM_GPS1_GLTCH_X", 1e30), ("SIM_GPS2_GLTCH_Y", -3.4e38),
                        ("SIM_ENGINE_FAIL", 2**31 - 1), ("SIM_ENGINE_MUL", -7.0),
                        ("SIM_WIND_SPD", -3.0), ("SIM_WIND_TURB", -1.0), ("SIM_WIND_DIR", 1e9),
                        ("SIM_ACCEL1_FAIL", 1e-7), ("SIM_ESC_TELEM", 99)):
        params.set(name, value)
    assert all(math.isfinite(v) for f in sim.faults for v in f.value)
    step(world, sim, 0.05)


# --- FaultSchedule.remove, World.set_wind -----------------------------------------------------
def test_schedule_remove_takes_exactly_that_object_and_its_state() -> None:
    a, b = Fault("gps1", "offset", (1.0, 0.0, 0.0)), Fault("gps1", "offset", (1.0, 0.0, 0.0))
    stuck = Fault("imu2", "stuck", field="gyro")
    motor, kf = Fault("motor3", "fail"), Fault("kf1", "covariance", (-0.1,), field="zz")
    schedule = FaultSchedule((a, b, stuck, motor, kf), np.random.default_rng(0))
    x = np.zeros(3)
    schedule.remove(b)
    assert schedule.faults == (a, stuck, motor, kf) and schedule.faults[0] is a
    assert schedule.apply("gps1", "position", 1.0, x).tolist() == [1.0, 0.0, 0.0]
    schedule.remove(a)
    assert schedule.apply("gps1", "position", 1.0, x) is x  # no-fault fast path again
    schedule.apply("imu2", "gyro", 1.0, np.ones(3))
    schedule.remove(stuck)
    schedule.add(stuck)  # re-added: holds afresh
    assert schedule.apply("imu2", "gyro", 2.0, x).tolist() == [0.0, 0.0, 0.0]
    schedule.remove(motor)
    assert schedule.motor_effectiveness(2, 1.0) == (1.0, 1.0)  # motor3 no longer counted
    schedule.remove(kf)
    assert schedule.software_faults("kf1", 1.0) == ()
    with pytest.raises(ValueError, match="not scheduled"):
        schedule.remove(kf)


def test_set_wind_none_stops_the_air() -> None:
    v = load_named_vehicle("tarot650")
    world = World(v, SENSORS, wind=WindConfig(steady_speed_m_s=4.0), seed=2, pwm_us=v.hover_pwm_us())
    world.set_wind(WindConfig(steady_speed_m_s=4.0, turbulence_sigma_m_s=2.0))
    world.step(v.hover_pwm_us())
    assert world.air_velocity_ned != (0.0, 0.0, 0.0)
    world.set_wind(None)
    world.step(v.hover_pwm_us())
    assert world.wind is None and world.air_velocity_ned == (0.0, 0.0, 0.0)


def test_an_unconfigured_rangefinder_sends_nothing() -> None:
    params, world, sim = make(faults=())
    params.set("RNGFND2_TYPE", 0)
    assert [(f.target, f.kind) for f in sim.faults] == [("lidar2", "dropout")]
    params.set("RNGFND2_TYPE", 100)
    assert sim.faults == ()
