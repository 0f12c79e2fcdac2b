"""Our physics as the physics backend of real ArduPilot SITL's JSON interface (``--model JSON``).

This module owns the SIM_JSON wire protocol (servo packets in, one JSON state per frame out),
the frame sequencing (duplicates, ArduPilot restarts), the mapping of SERVO channels to our
motors and the UDP loop. The physics, wind, faults and sensors are the world's
(:class:`sitl.world.World`), so ArduPilot flies our vehicles — the X8 with its per-motor
failures, our wind, our per-rangefinder faults — exactly as ``ftc sitl`` does.

Protocol, as checked in ArduPilot's source (``libraries/SITL/SIM_JSON.h``, ``SIM_JSON.cpp``,
``libraries/SITL/examples/JSON/readme.md``, ``libraries/AP_HAL_SITL/SITL_cmdline.cpp``,
``libraries/AP_RangeFinder/AP_RangeFinder_SITL.cpp``, ``RangeFinder.cpp``; master and 4.x):

* Transport: UDP. ArduPilot sends to ``127.0.0.1:9002`` (``SIM_OUT_PORT = 9002``, and ``-I N``
  adds ``N * 10``) and we reply to the packet's source address. ``JSON::recv_fdm`` blocks
  until a reply arrives, re-sending the same servo packet (same frame count) after each
  second without one.
* Servo packet, little endian, no padding: ``struct servo_packet_16 { uint16_t magic = 18458;
  uint16_t frame_rate; uint32_t frame_count; uint16_t pwm[16]; }`` (40 bytes), or
  ``servo_packet_32`` with ``magic = 29569`` and ``pwm[32]`` (72 bytes, ``SERVO_32_ENABLE 1``).
  ``frame_rate`` is ArduPilot's ``rate_hz`` (``SIM_RATE_HZ``, 1200 by default for copters);
  ``frame_count`` counts the frames ArduPilot accepted (``frame_counter++`` at the end of a
  successful ``recv_fdm``) and restarts with ArduPilot ("this count will be reset when SITL is
  re-started allowing the physics backend to reset the vehicle", readme). PWM is in µs.
* Reply: one JSON object framed by ``"\\n"`` before and after (``recv_fdm`` turns ``\\n`` into
  NUL and parses the text between the last two). The parser is ``strstr`` based: each key is
  found by its *first* occurrence, then ``strlen(key) + 2`` characters are skipped (the
  ``":``), so there must be no space before a value (older versions ``sscanf("[%f, %f,
  %f]")`` right there). Hence compact separators, and ``velocity`` is written before
  ``velocity_wind``. Required: ``timestamp`` (s, physics time: ArduPilot advances its clock by
  its increments, takes ``1/Δt`` as its frame rate when ``0 < Δt < 0.1``, and prints "Detected
  physics reset" when it goes back), ``imu.gyro`` (rad/s, body), ``imu.accel_body`` (m/s²,
  body, specific force), ``velocity`` (NED, m/s), and ``attitude`` [roll, pitch, yaw] (rad)
  or ``quaternion`` [w, x, y, z] (used when both come); ``position`` (NED, m from home).
  Optional: ``rng_1`` .. ``rng_6`` (m, read by ``RNGFNDn_TYPE 100``; a negative distance means
  no data), ``velocity_wind`` (NED, m/s; without it ArduPilot takes the wind as zero —
  ``wind_ef.zero()`` "wind is not supported yet for JSON sim"), ``airspeed``, ``windvane``.

Choices this module makes:

* Both ``attitude`` and ``quaternion`` are sent. Since ``latitude``/``longitude``/``altitude``
  entered the key table, ``RNG_1`` is bit 10 but the copy loop still reads bits 7..12 ("update
  range finder distances": ``for (i=7; i<13; i++) if (bitmask & 1 << i) rangefinder_m[i-7] =
  state.rng[i-7]``), so ``rng_1`` reaches ArduPilot only when ``attitude`` (bit 7) is present,
  ``rng_2`` when ``quaternion`` (bit 8) is. With both, ``rng_1``/``rng_2`` get through in
  every version; the quaternion still sets the attitude.
* Time step: each ArduPilot frame advances the world by ``n = round(world rate / frame_rate)``
  steps (at least 1), fixed at the first frame of an episode. ArduPilot adopts the time step we
  report (``adjust_frame_time(1.0 / deltat)``), so the world's own fixed rate is what counts:
  run the world at ``SIM_RATE_HZ`` (1200 Hz) for one step per frame, or at a multiple of it.
* IMU values are the plant's truth: ArduPilot's SITL IMU layer adds its own noise, biases and
  ``SIM_ACC*``/``SIM_GYR*`` faults to what the backend reports (``AP_InertialSensor_SITL``).
* Rangefinders ``rng_1``, ``rng_2``, ... are our lidar samples (instance 0, 1, ...) with their
  noise and per-rangefinder faults. A lidar that delivered nothing for ``range_timeout_s``
  (dropout, out of range, beam off the ground) reads −1 (ArduPilot: no data) — except while
  the vehicle rests on the ground, where it reads 0 m, below any minimum range, as a real one
  does: "No Data" would fail ArduPilot's pre-arm check (``RangeFinder::prearm_healthy``),
  "out of range low" does not.
* Frame sequencing: the count of the last answered frame again from the same address is a
  re-send (our reply was lost): it gets the same reply, without stepping. Any other count than
  the next one, or a new source address, is another ArduPilot run: the world is rebuilt by the
  factory (a new episode from the same seed) and its clock restarts at 0.
* Bad datagrams (length, magic, zero frame rate, a mapped channel beyond a 16-channel packet)
  are counted in :attr:`JsonBackend.stats` and ignored, never answered.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import socket
import struct
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from companion.config import ConfigError, load_toml
from companion.faults import Fault, FaultError, faults_from_tables
from companion.faults.vocabulary import motor_index
from companion.model.frames import euler_from_quat
from companion.model.params import VehicleParams, config_dir, load_named_vehicle
from companion.model.rotors import QuadraticRotor
from companion.model.servo_map import ServoMap
from companion.samples import RangeSample, Sample
from sitl.physics.state import TruthState
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.wind import WindConfig, load_wind
from sitl.world import World

log = logging.getLogger(__name__)

SERVO16_MAGIC = 18458
SERVO32_MAGIC = 29569
_CHANNELS = {SERVO16_MAGIC: 16, SERVO32_MAGIC: 32}
#: ``<HHI16H`` (40 bytes) and ``<HHI32H`` (72 bytes): magic, frame_rate, frame_count, pwm[]
_PACKETS = {magic: struct.Struct(f"<HHI{n}H") for magic, n in _CHANNELS.items()}
_MAGIC_BY_CHANNELS = {n: magic for magic, n in _CHANNELS.items()}

#: ArduPilot's SIM_OUT_PORT, and the port step per SITL instance (``-I N``)
DEFAULT_PORT = 9002
PORT_STEP = 10
#: ArduPilot's SIM_RATE_HZ default for copters
DEFAULT_RATE_HZ = 1200.0
#: rng_1 .. rng_6
MAX_RANGEFINDERS = 6
#: a rangefinder distance meaning "no data" to ArduPilot
NO_RANGE_M = -1.0

_RECV_BYTES = 2048
#: where ``--scenario NAME`` looks for ``NAME.toml``
SCENARIOS_DIR = config_dir() / "scenarios"


class PacketError(ValueError):
    """A datagram is not a servo packet this backend can use."""


@dataclass(frozen=True, slots=True)
class ServoPacket:
    """One ArduPilot frame: its rate (Hz), its count, and 16 or 32 servo outputs (µs)."""

    frame_rate: int
    frame_count: int
    pwm_us: tuple[int, ...]


def decode_servo_packet(data: bytes) -> ServoPacket:
    """The :class:`ServoPacket` of a datagram; :class:`PacketError` when it is not one."""
    if len(data) < 2:
        raise PacketError(f"{len(data)}-byte datagram")
    (magic,) = struct.unpack_from("<H", data)
    layout = _PACKETS.get(magic)
    if layout is None:
        raise PacketError(f"magic {magic}, expected {SERVO16_MAGIC} or {SERVO32_MAGIC}")
    if len(data) != layout.size:
        raise PacketError(f"{len(data)} bytes with magic {magic}, expected {layout.size}")
    _, frame_rate, frame_count, *pwm = layout.unpack(data)
    if frame_rate == 0:
        raise PacketError("frame rate 0")
    return ServoPacket(frame_rate, frame_count, tuple(pwm))


def encode_servo_packet(packet: ServoPacket) -> bytes:
    """The datagram ArduPilot sends for ``packet`` (16 or 32 channels): what a client sends."""
    magic = _MAGIC_BY_CHANNELS.get(len(packet.pwm_us))
    if magic is None:
        raise PacketError(f"{len(packet.pwm_us)} channels, expected 16 or 32")
    return _PACKETS[magic].pack(magic, packet.frame_rate, packet.frame_count, *packet.pwm_us)


def encode_fdm(timestamp_s: float, truth: TruthState, ranges_m: Sequence[float],
               wind_ned: Sequence[float]) -> bytes:
    """The reply datagram: ``"\\n{...}\\n"``, compact JSON in SIM_JSON's keys and units.

    ``ranges_m`` are rng_1, rng_2, ... (m, negative: no data); ``wind_ned`` the air velocity
    (NED, m/s). Raises ValueError for a non-finite value rather than send one.
    """
    if len(ranges_m) > MAX_RANGEFINDERS:
        raise ValueError(f"{len(ranges_m)} rangefinders, SIM_JSON has "
                         f"rng_1..rng_{MAX_RANGEFINDERS}")
    state = {
        "timestamp": timestamp_s,
        "imu": {"gyro": truth.rates_body, "accel_body": truth.specific_force_body},
        "position": truth.position_ned,
        "attitude": euler_from_quat(truth.quaternion),
        "quaternion": truth.quaternion,
        "velocity": truth.velocity_ned,
        "velocity_wind": tuple(wind_ned),
        **{f"rng_{i + 1}": float(r) for i, r in enumerate(ranges_m)},
    }
    return b"\n" + json.dumps(state, separators=(",", ":"), allow_nan=False).encode() + b"\n"


class SimWorld(Protocol):
    """What the backend needs of a world (:class:`sitl.world.World` is one)."""

    vehicle: VehicleParams
    dt: float
    air_velocity_ned: tuple[float, float, float]

    @property
    def t(self) -> float: ...

    def step(self, pwm_us: Sequence[float]) -> Sequence[Sample]: ...

    def truth(self) -> TruthState: ...


@dataclass
class BackendStats:
    """What the backend did: frames stepped, re-sends answered, datagrams ignored, new episodes."""

    frames: int = 0
    duplicates: int = 0
    bad_packets: int = 0
    resets: int = 0


def port_for_instance(instance: int) -> int:
    """ArduPilot's JSON port of SITL instance ``instance`` (``-I N``): 9002 + 10·N."""
    if instance < 0:
        raise ValueError(f"instance {instance} must be ≥ 0")
    return DEFAULT_PORT + PORT_STEP * instance


@dataclass(frozen=True)
class ScenarioSetup:
    """What the backend takes from a scenario file (configs/scenarios/README.md): its vehicle,
    seed, take-off, ``[wind]`` and ``[[vehicle_faults]]``. Read here with the companion's TOML
    reader and fault vocabulary (the simulator never imports ``companion.app``); the other
    keys are the companion's (``ftc run`` validates the whole file)."""

    vehicle: str
    seed: int
    takeoff_altitude_m: float
    settle_s: float
    wind: WindConfig | None
    vehicle_faults: tuple[Fault, ...]

    @classmethod
    def load(cls, path: str | Path) -> ScenarioSetup:
        path = Path(path)
        if not path.is_file() and (SCENARIOS_DIR / f"{path}.toml").is_file():
            path = SCENARIOS_DIR / f"{path}.toml"
        root = load_toml(path)
        takeoff = root.section("takeoff")
        wind = root.table("wind", optional=True)
        return cls(vehicle=root.string("vehicle"),
                   seed=root.integer("seed", 0, 2 ** 32 - 1, default=1),
                   takeoff_altitude_m=takeoff.number("altitude_m", 0.5, 100),
                   settle_s=takeoff.number("settle_s", 0, 120, default=5.0),
                   wind=None if wind is None else load_wind(wind),
                   vehicle_faults=faults_from_tables(root.tables("vehicle_faults")))


class ScenarioClock:
    """A scenario's ``[[vehicle_faults]]`` on the scenario's clock for a JSON world.

    ArduPilot, not the companion, flies a JSON world, so the backend finds the scenario's
    τ = 0 itself, as the companion would (``companion/app/core.py``): the first time the
    vehicle climbs to ``takeoff_reached`` × the take-off altitude after leaving the ground
    (the first armed take-off), plus ``settle_s``. Then each fault goes into the world's fault
    schedule at τ = its start (world time ``t0 + start``). Wind is the world's from its start,
    as in ``ftc sitl --scenario`` (configs/scenarios/README.md: wind times count from the
    simulator's start). :meth:`reset` starts over (a new ArduPilot run)."""

    def __init__(self, faults: Sequence[Fault], takeoff_altitude_m: float, settle_s: float,
                 takeoff_reached: float = 0.95) -> None:
        self.faults = tuple(faults)
        self.altitude_m = takeoff_reached * takeoff_altitude_m
        self.settle_s = settle_s
        self.t0: float | None = None


    def reset(self) -> None:
        self.t0 = None

    def update(self, world: World, truth: TruthState) -> None:
        """After a world step: find τ = 0, then schedule the faults (once)."""
        if self.t0 is not None or -float(truth.position_ned[2]) < self.altitude_m:
            return
        self.t0 = world.t + self.settle_s
        log.info("take-off reached at %.2f s: scenario t = 0 at %.2f s", world.t, self.t0)
        for fault in self.faults:
            world.faults.add(replace(fault, start=fault.start + self.t0,
                                     end=fault.end + self.t0))


class JsonBackend:
    """Serves one world to ArduPilot SITL over SIM_JSON (see the module docstring).

    ``world_factory`` builds a fresh world (one per episode; the first at construction);
    ``servo_map`` says which SERVO channel drives each of our motors (default: the vehicle's,
    ``[ardupilot] servo_channels`` of its config: ArduPilot's OctaQuad X order for the X8);
    ``n_rangefinders`` lidar instances are sent as rng_1..; the socket binds ``host`` (loopback
    only) on ``port``, default ArduPilot's port of ``instance`` (0 picks a free port).
    :meth:`handle` is the protocol without sockets; :meth:`serve` is the UDP loop.
    """

    def __init__(
        self,
        world_factory: Callable[[], SimWorld],
        servo_map: ServoMap | None = None,
        *,
        instance: int = 0,
        host: str = "127.0.0.1",
        port: int | None = None,
        n_rangefinders: int = 2,
        range_timeout_s: float = 0.2,
        scenario_clock: ScenarioClock | None = None,
    ) -> None:
        if not ipaddress.ip_address(host).is_loopback:
            raise ValueError(f"bind address {host} is not a loopback address")
        if not 0 <= n_rangefinders <= MAX_RANGEFINDERS:
            raise ValueError(f"n_rangefinders {n_rangefinders} is outside 0..{MAX_RANGEFINDERS}")
        self._factory = world_factory
        self.world = world_factory()
        self.scenario_clock = scenario_clock
        n_motors = self.world.vehicle.n_motors
        self.servo_map = self.world.vehicle.servo_map if servo_map is None else servo_map
        if len(self.servo_map.channels) != n_motors:
            raise ValueError(f"servo map {self.servo_map.channels} has "
                             f"{len(self.servo_map.channels)} channels, the vehicle has "
                             f"{n_motors} motors")
        self.range_timeout_s = range_timeout_s
        self.stats = BackendStats()
        self._n_rangefinders = n_rangefinders
        self._ranges: list[tuple[float, float] | None] = [None] * n_rangefinders
        self._steps_per_frame = 0  # 0: set by the episode's first frame
        self._last: tuple[object, int] | None = None  # (source, frame count) of the last reply
        self._last_reply = b""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port_for_instance(instance) if port is None else port))
        except OSError:
            self._sock.close()
            raise

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) the backend listens on."""
        host, port = self._sock.getsockname()
        return host, port

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> JsonBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def serve(self, max_frames: int | None = None, timeout_s: float | None = None) -> BackendStats:
        """Answer ArduPilot until ``max_frames`` replies were sent or no datagram came for
        ``timeout_s`` s (``None``: no limit); returns :attr:`stats`."""
        self._sock.settimeout(timeout_s)
        replies = 0
        while max_frames is None or replies < max_frames:
            try:
                data, source = self._sock.recvfrom(_RECV_BYTES)
            except TimeoutError:
                break
            except ConnectionError as exc:  # an ICMP error of an earlier reply (Windows)
                log.debug("socket error: %s", exc)
                continue
            reply = self.handle(data, source)
            if reply is not None:
                self._sock.sendto(reply, source)
                replies += 1
        return self.stats

    def _motor_pwm(self, packet: ServoPacket) -> tuple[float, ...]:
        """Our motors' PWM (µs, our motor order) from a servo packet."""
        try:
            return self.servo_map.from_servo(packet.pwm_us)
        except ValueError as exc:
            raise PacketError(f"{exc} (set SERVO_32_ENABLE 1)") from None

    def handle(self, data: bytes, source: object) -> bytes | None:
        """The reply to one datagram from ``source``, or ``None`` for a bad one (counted)."""
        try:
            packet = decode_servo_packet(data)
            pwm = self._motor_pwm(packet)
        except PacketError as exc:
            self.stats.bad_packets += 1
            log.debug("ignored datagram from %s: %s", source, exc)
            return None
        if self._last == (source, packet.frame_count):
            self.stats.duplicates += 1
            return self._last_reply
        if self._last is not None and self._last != (source, (packet.frame_count - 1) & 0xFFFFFFFF):
            log.info("frame %d from %s after frame %d from %s: ArduPilot restarted, new episode",
                     packet.frame_count, source, self._last[1], self._last[0])
            self._new_episode()
        if self._steps_per_frame == 0:
            self._steps_per_frame = self._steps_for(packet.frame_rate)
        self._last = (source, packet.frame_count)
        self._last_reply = self._step(pwm)
        self.stats.frames += 1
        return self._last_reply

    def _new_episode(self) -> None:
        self.world = self._factory()
        self.stats.resets += 1
        self._ranges = [None] * self._n_rangefinders
        self._steps_per_frame = 0
        if self.scenario_clock is not None:
            self.scenario_clock.reset()

    def _steps_for(self, frame_rate: int) -> int:
        world_rate = 1.0 / self.world.dt
        steps = max(1, round(world_rate / frame_rate))
        if abs(steps * frame_rate - world_rate) > 0.01 * world_rate:
            log.warning("ArduPilot runs at %d Hz, the world at %g Hz: %d step(s) of %g s per "
                        "frame, which ArduPilot adopts as its frame time", frame_rate,
                        world_rate, steps, self.world.dt)
        return steps

    def _step(self, pwm: Sequence[float]) -> bytes:
        world = self.world
        for _ in range(self._steps_per_frame):
            for sample in world.step(pwm):
                if isinstance(sample, RangeSample) and sample.instance < self._n_rangefinders:
                    self._ranges[sample.instance] = (sample.distance_m, world.t)
        truth = world.truth()
        if self.scenario_clock is not None:
            self.scenario_clock.update(world, truth)
        return encode_fdm(world.t, truth, [self._range_m(r, truth) for r in self._ranges],
                          world.air_velocity_ned)

    def _range_m(self, latest: tuple[float, float] | None, truth: TruthState) -> float:
        if latest is not None and self.world.t - latest[1] <= self.range_timeout_s:
            return latest[0]
        return 0.0 if truth.on_ground else NO_RANGE_M


def motor_parm(vehicle: VehicleParams) -> str:
    """ArduPilot's motor output stage for our rotor model (a parameter file's text): the thrust
    linearisation that makes its mixer's normalised thrust commands our thrusts.

    ArduPilot turns a motor's normalised thrust t ∈ [0, 1] into the actuator
    ``a = SPIN_MIN + (SPIN_MAX − SPIN_MIN)·c(t)`` with the thrust curve
    ``c⁻¹(a) = (1 − e)·a + e·a²``, e = MOT_THST_EXPO (``AP_MotorsMulticopter::thrust_to_actuator``,
    ``apply_thrust_curve_and_volt_scaling``), then PWM = ``MOT_PWM_MIN + a·(MOT_PWM_MAX −
    MOT_PWM_MIN)``. Our quadratic rotor (:class:`~companion.model.rotors.QuadraticRotor`) gives
    ``f = f_max·a²`` with a linear in PWM over its range: e = 1, SPIN_MIN = SPIN_ARM = 0,
    SPIN_MAX = 1 and our PWM range make ArduPilot's t exactly ``f / f_max``; MOT_THST_HOVER
    starts at the nominal hover's ``F_hover / f_max`` (ArduPilot learns it in flight). Without
    this (copter-octaquad.parm: MOT_THST_EXPO 0) ArduPilot takes our thrust as linear in the
    command, and an allocation that doubles a motor's thrust saturates it. ValueError for
    another rotor map (a polynomial rotor has no exact ArduPilot curve)."""
    rotor = vehicle.rotor
    if not isinstance(rotor, QuadraticRotor):
        raise ValueError(f"{vehicle.name}: rotor map {type(rotor).__name__} has no exact "
                         "ArduPilot thrust curve (only the quadratic map)")
    hover = float(np.mean(vehicle.hover_thrusts_n())) / rotor.f_max_n
    return "\n".join([
        f"# {vehicle.name}'s motors as our physics models them (sitl/json_backend.py motor_parm):",
        "# f = f_max * a^2, a linear in PWM over [MOT_PWM_MIN, MOT_PWM_MAX].",
        "MOT_THST_EXPO 1",
        "MOT_SPIN_ARM 0",
        "MOT_SPIN_MIN 0",
        "MOT_SPIN_MAX 1",
        f"MOT_PWM_MIN {rotor.pwm_min_us:g}",
        f"MOT_PWM_MAX {rotor.pwm_max_us:g}",
        f"MOT_THST_HOVER {hover:.4f}",
    ]) + "\n"


def _check_motors(faults: Sequence[Fault], vehicle: VehicleParams) -> None:
    for fault in faults:
        if fault.target.startswith("motor") and motor_index(fault.target) >= vehicle.n_motors:
            raise FaultError("vehicle_faults.target", f"{fault.target!r}: the {vehicle.name} has "
                             f"{vehicle.n_motors} motors, allowed motor1..motor{vehicle.n_motors}")


def _servo_map_arg(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of "
                                         "SERVO numbers") from None


def main(argv: Sequence[str] | None = None) -> int:
    """Serve a vehicle to ArduPilot SITL (``arducopter --model JSON``); returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m sitl.json_backend",
        description="Physics backend for ArduPilot SITL's JSON interface: start this, then "
                    "ArduPilot with --model JSON (same -I instance).")
    parser.add_argument("--vehicle", default=None,
                        help="configs/vehicles/NAME.toml (default: the scenario's, else "
                             "tarot650)")
    parser.add_argument("--instance", type=int, default=0,
                        help="ArduPilot SITL instance -I N: listen on UDP 9002 + 10·N "
                             "(default: %(default)s)")
    parser.add_argument("--seed", type=int, default=None,
                        help="world seed (default: the scenario's, else 0)")
    parser.add_argument("--scenario", default=None, metavar="FILE",
                        help="fly in this scenario's [wind] (from the start) and inject its "
                             "[[vehicle_faults]] on its clock, t = 0 at the first take-off to "
                             "its altitude plus its settle time (its vehicle unless --vehicle)")
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                        help="physics rate, Hz: ArduPilot's SIM_RATE_HZ or a multiple "
                             "(default: %(default)s)")
    parser.add_argument("--servo-map", type=_servo_map_arg, default=None,
                        help="SERVO number (1-based) driving each of our motors, in our motor "
                             "order, e.g. 1,6,4,7,3,8,2,5 (default: ArduPilot's QUAD/X or "
                             "OCTAQUAD/X order for the vehicle's frame)")
    parser.add_argument("--motor-parm", default=None, metavar="FILE",
                        help="write ArduPilot's motor parameters for the vehicle's rotor model "
                             "(motor_parm: MOT_THST_EXPO, MOT_SPIN_*, MOT_PWM_*) to FILE, for "
                             "arducopter --defaults")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        wind, clock, seed = None, None, args.seed
        if args.scenario is not None:
            setup = ScenarioSetup.load(args.scenario)
            args.vehicle = args.vehicle or setup.vehicle
            wind = setup.wind
            clock = ScenarioClock(setup.vehicle_faults, setup.takeoff_altitude_m, setup.settle_s)
            seed = setup.seed if seed is None else seed
        seed = 0 if seed is None else seed
        vehicle = load_named_vehicle(args.vehicle or "tarot650")
        if clock is not None:
            _check_motors(clock.faults, vehicle)
        if args.motor_parm is not None:
            Path(args.motor_parm).write_text(motor_parm(vehicle), encoding="utf-8")
        sensors = load_sensor_config(default_sensor_config_path())
        servo_map = vehicle.servo_map
        if args.servo_map is not None:
            servo_map = ServoMap(args.servo_map, servo_map.frame_class, servo_map.frame_type)
        backend = JsonBackend(lambda: World(vehicle, sensors, seed=seed, rate_hz=args.rate,
                                            wind=wind),
                              servo_map, instance=args.instance, scenario_clock=clock)
    except (ConfigError, FaultError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with backend:
        host, port = backend.address
        log.info("%s at %g Hz on udp %s:%d, servo map %s%s", vehicle.name, args.rate, host, port,
                 ",".join(str(c) for c in backend.servo_map.channels),
                 "" if clock is None else f", scenario {args.scenario}: "
                 f"{len(clock.faults)} vehicle fault(s), wind {'on' if wind else 'off'}")
        try:
            backend.serve()
        except KeyboardInterrupt:
            pass
    log.info("%s", backend.stats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
