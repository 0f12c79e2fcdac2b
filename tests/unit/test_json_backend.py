"""The SIM_JSON backend without sockets: packet bytes ↔ our structures, replies, sequencing."""

from __future__ import annotations

import json
import math
import re
import struct

import numpy as np
import pytest

from companion.faults import Fault
from companion.model.params import GRAVITY_M_S2, VehicleParams, load_named_vehicle
from companion.model.servo_map import ServoMap
from sitl.json_backend import (
    motor_parm,
    NO_RANGE_M,
    SERVO16_MAGIC,
    SERVO32_MAGIC,
    JsonBackend,
    PacketError,
    ScenarioClock,
    ScenarioSetup,
    ServoPacket,
    decode_servo_packet,
    encode_fdm,
    encode_servo_packet,
)
from sitl.json_backend import main as json_backend_main
from sitl.physics.state import TruthState
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.wind import WindConfig
from sitl.world import World

RATE_HZ = 1200.0
AP = ("127.0.0.1", 5501)  # a source address, as recvfrom gives it


@pytest.fixture(scope="module")
def sensors():
    return load_sensor_config(default_sensor_config_path())


@pytest.fixture
def backend_for(sensors):
    """``backend_for(vehicle, **world_kwargs)``: a backend on a free port, closed afterwards."""
    backends: list[JsonBackend] = []

    def make(vehicle: VehicleParams, servo_map=None, **world: object) -> JsonBackend:
        backend = JsonBackend(lambda: World(vehicle, sensors, rate_hz=RATE_HZ, **world),
                              servo_map, port=0)
        backends.append(backend)
        return backend

    yield make
    for backend in backends:
        backend.close()


def packet(pwm, count: int, frame_rate: int = 1200, channels: int = 16) -> bytes:
    """A servo datagram with ``pwm`` on the first channels, 0 on the others."""
    values = [round(p) for p in pwm] + [0] * (channels - len(pwm))
    return encode_servo_packet(ServoPacket(frame_rate, count, tuple(values)))


def fly(backend: JsonBackend, pwm, frames: int, first: int = 0, **kwargs) -> list[dict]:
    """Send frames ``first ..`` with ``pwm`` (servo order) and return the decoded replies."""
    return [json.loads(backend.handle(packet(pwm, k, **kwargs), AP))
            for k in range(first, first + frames)]


# ---------------------------------------------------------------- servo packets


@pytest.mark.parametrize("channels, magic, size",
                         [(16, SERVO16_MAGIC, 40), (32, SERVO32_MAGIC, 72)])
def test_servo_packet_is_ardupilots_little_endian_layout(channels: int, magic: int,
                                                          size: int) -> None:
    pwm = tuple(1000 + 10 * i for i in range(channels))
    raw = struct.pack(f"<HHI{channels}H", magic, 1200, 123456, *pwm)
    assert len(raw) == size
    decoded = decode_servo_packet(raw)
    assert decoded == ServoPacket(1200, 123456, pwm)
    assert encode_servo_packet(decoded) == raw


@pytest.mark.parametrize("raw", [
    b"",
    b"\x1a",
    struct.pack("<HHI16H", 12345, 1200, 0, *[1500] * 16),        # wrong magic
    struct.pack("<HHI16H", SERVO16_MAGIC, 1200, 0, *[1500] * 16) + b"\x00",  # too long
    struct.pack("<HHI16H", SERVO32_MAGIC, 1200, 0, *[1500] * 16),  # 32-channel magic, 16 channels
    struct.pack("<HHI16H", SERVO16_MAGIC, 0, 0, *[1500] * 16),     # frame rate 0
])
def test_malformed_datagrams_are_rejected(raw: bytes) -> None:
    with pytest.raises(PacketError):
        decode_servo_packet(raw)


def test_servo_map_reads_each_motors_servo_channel() -> None:
    pwm = tuple(1000 + i for i in range(16))
    assert ServoMap((1, 6, 4, 7, 3, 8, 2, 5), 4, 1).from_servo(pwm) == (1000, 1005, 1003, 1006,
                                                                       1002, 1007, 1001, 1004)
    with pytest.raises(ValueError, match="SERVO21"):
        ServoMap((1, 2, 3, 21), 1, 1).from_servo(pwm)


def test_a_map_beyond_the_packets_channels_is_a_counted_bad_packet(backend_for, tarot) -> None:
    backend = backend_for(tarot, ServoMap((1, 2, 3, 21), 1, 1))
    assert backend.handle(packet([1500] * 4, 0), AP) is None
    assert backend.stats.bad_packets == 1


@pytest.mark.parametrize("channels", [(1, 2, 3, 3), (1, 2, 3, 33), (0, 2, 3, 4)])
def test_bad_servo_maps_are_refused(channels) -> None:
    with pytest.raises(ValueError):
        ServoMap(channels, 1, 1)


def test_a_servo_map_for_another_motor_count_is_refused(backend_for, tarot) -> None:
    with pytest.raises(ValueError, match="the vehicle has 4 motors"):
        backend_for(tarot, ServoMap((1, 2, 3), 1, 1))


# AP_MotorsMatrix (angle from the nose, clockwise, deg; True = CCW propeller) of SERVO 1, 2, ...
ARDUPILOT_FRAMES = {
    "quad_x": ((45, True), (-135, True), (-45, False), (135, False)),  # QUAD/X
    "x8": ((45, True), (-45, False), (-135, True), (135, False),        # OCTAQUAD/X
           (-45, True), (45, False), (135, True), (-135, False)),
}


def test_servo_map_drives_the_motor_on_ardupilots_arm_with_its_spin(vehicle: VehicleParams) -> None:
    channels = vehicle.servo_map.channels
    airframe = vehicle.airframe
    for channel, (angle_deg, ccw) in enumerate(ARDUPILOT_FRAMES[vehicle.frame], start=1):
        motor = channels.index(channel)
        angle = math.radians(angle_deg)
        assert np.sign(airframe.x_m[motor]) == np.sign(round(math.cos(angle), 9))
        assert np.sign(airframe.y_m[motor]) == np.sign(round(math.sin(angle), 9))
        assert airframe.yaw_sign[motor] == (1 if ccw else -1)  # +1: CCW propeller (NED)


# ---------------------------------------------------------------- replies

TRUTH = TruthState(
    t=0.5, position_ned=(1.5, -2.25, -3.0), velocity_ned=(0.1, 0.2, -0.3),
    quaternion=(0.9990482215818578, 0.0, 0.0, 0.043619387365336), rates_body=(0.01, -0.02, 0.03),
    specific_force_body=(0.1, -0.2, -9.8), on_ground=False,
)


def test_reply_is_one_compact_json_line_framed_by_newlines() -> None:
    raw = encode_fdm(0.5, TRUTH, (3.01, NO_RANGE_M), (0.0, -5.0, 0.0))
    assert raw.startswith(b"\n{") and raw.endswith(b"}\n") and raw.count(b"\n") == 2
    assert b" " not in raw
    state = json.loads(raw)
    assert state["timestamp"] == 0.5
    assert state["imu"] == {"gyro": [0.01, -0.02, 0.03], "accel_body": [0.1, -0.2, -9.8]}
    assert state["position"] == [1.5, -2.25, -3.0]
    assert state["velocity"] == [0.1, 0.2, -0.3]
    assert state["quaternion"] == list(TRUTH.quaternion)
    assert state["attitude"] == pytest.approx([0.0, 0.0, math.radians(5.0)])
    assert state["velocity_wind"] == [0.0, -5.0, 0.0]
    assert (state["rng_1"], state["rng_2"]) == (3.01, -1.0)


def ardupilot_read(line: str, section: str, key: str) -> list[float] | float:
    """SIM_JSON's ``parse_sensors`` lookup: strstr(section), skip it and one character,
    strstr(key), skip it and two characters; a vector must then read as sscanf's "[%f, %f, %f]"
    (older versions), where a space of the format matches any whitespace, including none."""
    p = line.index(section) + len(section) + 1
    p = line.index(key, p) + len(key) + 2
    number = r"\s*(-?[0-9.]+(?:[eE][-+]?[0-9]+)?)"
    vector = re.match(r"\[" + r",".join([number] * 4) + r"\]", line[p:]) or \
        re.match(r"\[" + r",".join([number] * 3), line[p:])
    if vector:
        return [float(v) for v in vector.groups()]
    return float(re.match(number, line[p:]).group(1))


def test_reply_reads_right_with_ardupilots_strstr_parser() -> None:
    raw = encode_fdm(0.5, TRUTH, (3.01, 4.02), (0.0, -5.0, 0.0))
    line = raw.decode().strip("\n")
    expected = {
        ("", "timestamp"): 0.5, ("imu", "gyro"): list(TRUTH.rates_body),
        ("imu", "accel_body"): list(TRUTH.specific_force_body),
        ("", "position"): list(TRUTH.position_ned), ("", "quaternion"): list(TRUTH.quaternion),
        ("", "velocity"): list(TRUTH.velocity_ned), ("", "velocity_wind"): [0.0, -5.0, 0.0],
        ("", "rng_1"): 3.01, ("", "rng_2"): 4.02,
    }
    for (section, key), value in expected.items():
        assert ardupilot_read(line, section, key) == pytest.approx(value), key
    assert ardupilot_read(line, "", "attitude") == pytest.approx([0.0, 0.0, math.radians(5.0)])


def test_reply_refuses_non_finite_values_and_a_seventh_rangefinder() -> None:
    with pytest.raises(ValueError):
        encode_fdm(0.5, TRUTH, (math.nan,), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        encode_fdm(0.5, TRUTH, (1.0,) * 7, (0.0, 0.0, 0.0))


# ---------------------------------------------------------------- frames through handle()


def test_at_rest_on_the_ground_the_accelerometer_reads_minus_g(backend_for, tarot) -> None:
    backend = backend_for(tarot)
    state = fly(backend, [1000] * 4, 10)[-1]
    assert state["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -GRAVITY_M_S2], abs=1e-9)
    assert state["imu"]["gyro"] == [0.0, 0.0, 0.0]
    assert state["position"] == [0.0, 0.0, 0.0] and state["velocity"] == [0.0, 0.0, 0.0]
    assert state["quaternion"] == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert (state["rng_1"], state["rng_2"]) == (0.0, 0.0)  # below minimum range, not "no data"


def test_timestamp_advances_one_world_step_per_frame(backend_for, tarot) -> None:
    backend = backend_for(tarot)
    stamps = [s["timestamp"] for s in fly(backend, tarot.hover_pwm_us(), 50)]
    assert stamps == pytest.approx([(k + 1) / RATE_HZ for k in range(50)], abs=1e-12)
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert backend.stats.frames == 50


def test_a_slower_ardupilot_frame_rate_takes_several_world_steps(backend_for, tarot) -> None:
    backend = backend_for(tarot)
    stamps = [s["timestamp"] for s in fly(backend, tarot.hover_pwm_us(), 4, frame_rate=400)]
    assert np.diff(stamps) == pytest.approx([3 / RATE_HZ] * 3)


def test_a_resent_frame_gets_the_same_reply_without_stepping(backend_for, tarot) -> None:
    backend = backend_for(tarot)
    pwm = [p + 50 for p in tarot.hover_pwm_us()]
    fly(backend, pwm, 5)
    t = backend.world.t
    again = backend.handle(packet(pwm, 4), AP)
    assert backend.world.t == t and backend.stats.duplicates == 1
    assert json.loads(again)["timestamp"] == pytest.approx(t)
    assert json.loads(backend.handle(packet(pwm, 5), AP))["timestamp"] > t


@pytest.mark.parametrize("restart", ["count back to 0", "count jumps", "new address"])
def test_another_ardupilot_run_starts_a_new_episode(backend_for, tarot, restart: str) -> None:
    backend = backend_for(tarot)
    climb = [p + 80 for p in tarot.hover_pwm_us()]
    assert fly(backend, climb, 600)[-1]["position"][2] < -0.05
    first, source = {"count back to 0": (0, AP), "count jumps": (700, AP),
                     "new address": (600, ("127.0.0.1", 5502))}[restart]
    state = json.loads(backend.handle(packet([1000] * 4, first), source))
    assert state["timestamp"] == pytest.approx(1 / RATE_HZ)
    assert state["position"] == [0.0, 0.0, 0.0]
    assert backend.stats.resets == 1


def test_bad_datagrams_are_counted_and_not_answered(backend_for, tarot) -> None:
    backend = backend_for(tarot)
    fly(backend, [1000] * 4, 3)
    for raw in (b"garbage", packet([1000] * 4, 3)[:-1], packet([1000] * 4, 3, frame_rate=0)):
        assert backend.handle(raw, AP) is None
    assert backend.stats.bad_packets == 3
    assert json.loads(backend.handle(packet([1000] * 4, 3), AP))["timestamp"] == \
        pytest.approx(4 / RATE_HZ)


HOVER_3M = {"position_ned": (0.0, 0.0, -3.0)}


def test_each_rangefinder_carries_its_own_lidar_and_faults(backend_for, tarot) -> None:
    backend = backend_for(tarot, faults=[Fault("lidar2", "offset", 1.0)],
                          pwm_us=tarot.hover_pwm_us(), **HOVER_3M)
    state = fly(backend, tarot.hover_pwm_us(), 120)[-1]
    assert state["rng_1"] == pytest.approx(3.0, abs=0.1)
    assert state["rng_2"] == pytest.approx(4.0, abs=0.1)


def test_a_lidar_dropout_in_flight_reads_no_data(backend_for, tarot) -> None:
    backend = backend_for(tarot, faults=[Fault("lidar1", "dropout", start=0.1)],
                          pwm_us=tarot.hover_pwm_us(), **HOVER_3M)
    states = fly(backend, tarot.hover_pwm_us(), 480)
    assert states[100]["rng_1"] == pytest.approx(3.0, abs=0.1)  # t = 84 ms: before the dropout
    assert states[-1]["rng_1"] == NO_RANGE_M                    # t = 0.4 s: 0.3 s without data
    assert states[-1]["rng_2"] == pytest.approx(3.0, abs=0.1)


def test_the_wind_is_ours_and_reported(backend_for, tarot) -> None:
    backend = backend_for(tarot, wind=WindConfig(steady_speed_m_s=5.0, steady_from_deg=90.0),
                          pwm_us=tarot.hover_pwm_us(), **HOVER_3M)
    state = fly(backend, tarot.hover_pwm_us(), 600)[-1]
    assert state["velocity_wind"] == pytest.approx([0.0, -5.0, 0.0], abs=1e-9)
    assert state["velocity"][1] < -0.1  # blown west by the wind from the east


def test_a_servo_channel_cut_stops_the_motor_it_is_mapped_to(backend_for, x8) -> None:
    backend = backend_for(x8)  # the vehicle's own map: ArduPilot's OctaQuad X order
    servos = list(x8.servo_map.to_servo(x8.hover_pwm_us()))
    servos[4] = 1000  # SERVO5 off
    fly(backend, servos, 30)
    thrust = backend.world.motors().thrust_n
    assert thrust[7] == 0.0  # our motor 8 (front-left, CCW) is on SERVO5
    assert min(thrust[:7]) > 0.0


# ---------------------------------------------------------------- --scenario FILE

SCENARIO_TOML = """
name = "json_scenario"
vehicle = "tarot650"
duration_s = 5.0
seed = 7
[takeoff]
altitude_m = 2.0
settle_s = 0.1
[trajectory]
kind = "hold"
[wind]
steady_speed_m_s = 4.0
steady_from_deg = 90.0
[[vehicle_faults]]
target = "lidar1"
kind = "offset"
value = 1.0
start = 0.1
"""


def test_a_scenarios_vehicle_faults_start_on_its_clock_from_the_take_off(
        sensors, tarot, tmp_path) -> None:
    """t = 0 is the first climb to 95 % of the take-off altitude plus settle_s; the lidar1
    offset starts 0.1 s later; the wind is the world's from its start."""
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO_TOML)
    setup = ScenarioSetup.load(path)
    assert (setup.vehicle, setup.seed, setup.takeoff_altitude_m, setup.settle_s) == \
        ("tarot650", 7, 2.0, 0.1)
    clock = ScenarioClock(setup.vehicle_faults, setup.takeoff_altitude_m, setup.settle_s)
    position = {"position_ned": (0.0, 0.0, 0.0)}

    def world():
        return World(tarot, sensors, rate_hz=RATE_HZ, wind=setup.wind, seed=setup.seed,
                     pwm_us=tarot.hover_pwm_us(), **position)
    backend = JsonBackend(world, port=0, scenario_clock=clock)
    try:
        idle = [1000] * 4
        states = fly(backend, idle, 120)                      # on the ground: no clock
        assert clock.t0 is None
        assert states[-1]["velocity_wind"] == pytest.approx([0.0, -4.0, 0.0], abs=1e-9)
        position["position_ned"] = (0.0, 0.0, -3.0)           # ArduPilot restarts, airborne
        states = fly(backend, tarot.hover_pwm_us(), 600, first=500)
        assert clock.t0 == pytest.approx(1 / RATE_HZ + 0.1)
        t = [s["timestamp"] for s in states]
        before = [s["rng_1"] for s, ti in zip(states, t) if 0.05 < ti < clock.t0 + 0.09]
        after = [s["rng_1"] for s, ti in zip(states, t) if ti > clock.t0 + 0.2]
        assert np.mean(before) == pytest.approx(3.0, abs=0.1)
        assert np.mean(after) == pytest.approx(4.0, abs=0.1)
        assert np.mean([s["rng_2"] for s in states[-50:]]) == pytest.approx(3.0, abs=0.1)
    finally:
        backend.close()


def test_json_backend_main_refuses_a_bad_scenario_with_exit_2(tmp_path, capsys) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO_TOML.replace('target = "lidar1"\nkind = "offset"\nvalue = 1.0',
                                          'target = "motor6"\nkind = "fail"'))
    assert json_backend_main(["--scenario", str(path), "--instance", "0"]) == 2
    assert "motor6" in capsys.readouterr().err


def _ardupilot_pwm(params: dict[str, float], thrust: float) -> float:
    """ArduPilot's PWM for a normalised thrust (AP_MotorsMulticopter::thrust_to_actuator with
    apply_thrust_curve_and_volt_scaling at lift_max 1: the inverse of (1 − e)·a + e·a²)."""
    e = params["MOT_THST_EXPO"]
    a = thrust if e == 0 else ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * thrust)) / (2 * e)
    actuator = params["MOT_SPIN_MIN"] + (params["MOT_SPIN_MAX"] - params["MOT_SPIN_MIN"]) * a
    return params["MOT_PWM_MIN"] + actuator * (params["MOT_PWM_MAX"] - params["MOT_PWM_MIN"])


def test_motor_parm_makes_ardupilots_normalised_thrust_our_thrust() -> None:
    """ArduPilot with motor_parm's parameters turns each normalised thrust t ∈ [0, 1] into the
    PWM at which our quadratic rotor gives t·f_max (within 1e-9 N), and starts its hover
    throttle at the nominal hover's F_hover / f_max; a polynomial rotor (no exact curve) is
    refused."""
    vehicle = load_named_vehicle("modulo_x8")
    params = {line.split()[0]: float(line.split()[1])
              for line in motor_parm(vehicle).splitlines() if line and not line.startswith("#")}
    rotor = vehicle.rotor
    for t in np.linspace(0.0, 1.0, 21):
        assert rotor.thrust_n(_ardupilot_pwm(params, t)) == pytest.approx(t * rotor.f_max_n,
                                                                         abs=1e-9)
    assert params["MOT_THST_HOVER"] == pytest.approx(
        float(np.mean(vehicle.hover_thrusts_n())) / rotor.f_max_n, abs=1e-4)
    with pytest.raises(ValueError, match="no exact ArduPilot thrust curve"):
        motor_parm(load_named_vehicle("tarot650"))
