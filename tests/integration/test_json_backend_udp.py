"""The SIM_JSON backend over UDP against a fake ArduPilot speaking the protocol on loopback.

The fake does what ``SITL::JSON`` does each frame: send a servo packet (16 or 32 channels) to
the backend's port, wait for the reply on the same socket and parse the text between the last
two newlines. Every socket wait has a timeout; the backend's loop runs in a thread with an
idle timeout and is joined at the end of each test.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator

import pytest

from companion.model.params import GRAVITY_M_S2, VehicleParams
from sitl.json_backend import JsonBackend, ServoPacket, encode_servo_packet
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.world import World

RATE_HZ = 1200
WAIT_S = 2.0


class FakeArduPilot:
    """A UDP client that sends servo packets the way ArduPilot SITL does and reads replies."""

    def __init__(self, backend_address: tuple[str, int], channels: int = 16) -> None:
        self.backend_address = backend_address
        self.channels = channels
        self.frame_count = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(WAIT_S)
        self.sock.bind(("127.0.0.1", 0))

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.backend_address)

    def frame(self, servos: list[float]) -> tuple[bytes, dict]:
        """One frame: ``servos`` (µs, SERVO1 first) out, the raw reply and its state back."""
        pwm = [round(p) for p in servos] + [0] * (self.channels - len(servos))
        self.send(encode_servo_packet(ServoPacket(RATE_HZ, self.frame_count, tuple(pwm))))
        raw, _ = self.sock.recvfrom(65000)
        self.frame_count += 1
        lines = raw.split(b"\n")
        return raw, json.loads(lines[-2])  # between the last two newlines, as recv_fdm reads

    def fly(self, servos: list[float], frames: int) -> dict:
        for _ in range(frames):
            _, state = self.frame(servos)
        return state

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def serve() -> Iterator:
    """``serve(vehicle, servo_map=None)``: a backend serving in a thread, and a factory of
    :class:`FakeArduPilot` clients for it."""
    sensors = load_sensor_config(default_sensor_config_path())
    running: list[tuple[JsonBackend, threading.Thread]] = []
    clients: list[FakeArduPilot] = []

    def start(vehicle: VehicleParams, servo_map=None):
        backend = JsonBackend(lambda: World(vehicle, sensors, rate_hz=RATE_HZ), servo_map, port=0)
        thread = threading.Thread(target=backend.serve, kwargs={"timeout_s": 0.3}, daemon=True)
        thread.start()
        running.append((backend, thread))

        def client(channels: int = 16) -> FakeArduPilot:
            clients.append(FakeArduPilot(backend.address, channels))
            return clients[-1]

        return backend, client

    yield start
    for c in clients:
        c.close()
    for backend, thread in running:
        thread.join(WAIT_S)
        backend.close()
        assert not thread.is_alive()


def ap_servos(vehicle: VehicleParams, delta_us: float = 0.0) -> list[float]:
    """The vehicle's hover PWM (+ ``delta_us``) laid out on its ArduPilot SERVO channels."""
    return list(vehicle.servo_map.to_servo([p + delta_us for p in vehicle.hover_pwm_us()]))


def test_reply_framing_units_and_clock_at_rest(serve, tarot) -> None:
    _, client = serve(tarot)
    ap = client()
    stamps = []
    for _ in range(20):
        raw, state = ap.frame([1000] * 4)
        assert raw.startswith(b"\n{") and raw.endswith(b"}\n") and b" " not in raw
        stamps.append(state["timestamp"])
    assert stamps == pytest.approx([(k + 1) / RATE_HZ for k in range(20)], abs=1e-12)
    assert state["imu"]["accel_body"] == pytest.approx([0, 0, -GRAVITY_M_S2], abs=1e-9)
    assert state["imu"]["gyro"] == [0, 0, 0] and state["velocity"] == [0, 0, 0]
    assert {"position", "quaternion", "attitude", "rng_1", "rng_2"} <= state.keys()


@pytest.mark.parametrize("channels", [16, 32])
def test_more_pwm_climbs(serve, tarot, channels: int) -> None:
    _, client = serve(tarot)
    ap = client(channels)
    state = ap.fly(ap_servos(tarot, 80.0), 600)
    assert state["position"][2] < -0.05 and state["velocity"][2] < -0.1
    assert state["timestamp"] == pytest.approx(0.5)


def test_x8_on_32_channels_loses_the_motor_of_the_cut_servo(serve, x8) -> None:
    backend, client = serve(x8)  # the vehicle's own map: ArduPilot's OctaQuad X order
    ap = client(32)
    servos = ap_servos(x8, 60.0)
    servos[4] = 1000.0  # SERVO5 fails
    ap.fly(servos, 60)
    thrust = backend.world.motors().thrust_n
    assert thrust[7] == 0.0 and min(thrust[:7]) > 0.0  # our motor 8 is on SERVO5


def test_restart_and_malformed_packets(serve, tarot) -> None:
    backend, client = serve(tarot)
    ap = client()
    ap.fly(ap_servos(tarot, 80.0), 300)
    ap.send(b"not a servo packet")
    ap.send(encode_servo_packet(ServoPacket(RATE_HZ, 300, (1500,) * 16))[:-2])
    ap.frame_count = 0  # ArduPilot restarted
    _, state = ap.frame([1000] * 4)
    assert state["timestamp"] == pytest.approx(1 / RATE_HZ)
    assert state["position"] == [0.0, 0.0, 0.0]
    assert (backend.stats.bad_packets, backend.stats.resets) == (2, 1)


def test_serve_returns_after_max_frames(tarot) -> None:
    sensors = load_sensor_config(default_sensor_config_path())
    with JsonBackend(lambda: World(tarot, sensors, rate_hz=RATE_HZ), port=0) as backend:
        thread = threading.Thread(target=backend.serve, args=(5, WAIT_S))
        thread.start()
        ap = FakeArduPilot(backend.address)
        ap.fly([1000] * 4, 5)
        thread.join(WAIT_S)
        ap.close()
        assert not thread.is_alive() and backend.stats.frames == 5


def test_module_help_runs() -> None:
    out = subprocess.run([sys.executable, "-m", "sitl.json_backend", "--help"],
                         capture_output=True, text=True, timeout=30, check=True).stdout
    for option in ("--vehicle", "--instance", "--seed", "--rate"):
        assert option in out
