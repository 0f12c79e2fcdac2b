"""Our simulated vehicle against real ArduCopter 4.7 SITL, on the ground and in a hover: what a
client sees.

The session's quad (``conftest.py``) and ``ftc sitl``'s vehicle (in lockstep, the Tarot) are
each asked, over MAVLink, for the streams the companion requests
(:data:`companion.app.live.STREAMS`, at their rates). Pass criteria on the ground, disarmed:

* identity: HEARTBEAT from ArduPilot; ``GPS2_TYPE`` = 1 (our ``ftc_sensors.parm`` took);
* both send the same set of the requested messages (ESC telemetry included: in these SITL
  builds it carries no information, but it is sent);
* each message's rate (on the autopilot's clock) within ±20 % of the requested rate, on both;
  DISTANCE_SENSOR per rangefinder id (0 and 1), each at the requested rate;
* field ranges a client relies on: DISTANCE_SENSOR min 20 cm, max 4000 cm, current_distance
  *below* the minimum on the ground (ArduPilot: 1 cm), orientation 25 (down), on both.

In a hover at :data:`HOVER_M` (GUIDED, MAV_CMD_NAV_TAKEOFF, 2 autopilot seconds to settle, then 4
s recorded), on both: the same message set at the requested rates (±20 %), and every field the
companion decodes where a client relies on its value (:func:`_check_hover`: the rangefinders read
the height, the IMUs one g, GPS a 3-D fix, LOCAL_POSITION_NED the height, SERVO_OUTPUT_RAW the
motors at a level, symmetric hover). Fields that differ between the two and are not checked are
printed (MEASURED) and listed in README.md with the reason.
The measured numbers are in README.md.
"""

from __future__ import annotations

import time
from collections import defaultdict

from pymavlink import mavutil

from companion.app.live import streams_for
from companion.model.params import load_named_vehicle
from sitl.lockstep import LockstepLink
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.vehicle import SimVehicle
from sitl.world import World
from tests.mavlink_wire import LockstepClient

from .conftest import land_and_disarm, take_off

STREAMS = streams_for(4)
RATE_TOLERANCE = 0.2
#: the hover's height above the take-off point (m)
HOVER_M = 3.0
#: fields that differ between ArduPilot SITL and ours, printed beside each other (see README)
DIFFERING = {"GPS_RAW_INT": ("fix_type", "eph", "epv", "h_acc", "v_acc"),
             "RAW_IMU": ("temperature",), "DISTANCE_SENSOR[0]": ("type",),
             "ESC_TELEMETRY_1_TO_4": ("rpm", "current", "voltage")}


def _key(msg) -> str:
    kind = msg.get_type()
    return f"{kind}[{msg.id}]" if kind == "DISTANCE_SENSOR" else kind


def _profile(stamped: list[tuple[float, object]]) -> tuple[dict[str, float], dict[str, object]]:
    """(rate Hz per key over the autopilot's time span, last message per key)."""
    times: dict[str, list[float]] = defaultdict(list)
    last: dict[str, object] = {}
    for t, msg in stamped:
        if msg.get_type() in STREAMS:
            times[_key(msg)].append(t)
            last[_key(msg)] = msg
    rates = {k: (len(v) - 1) / (v[-1] - v[0]) for k, v in times.items() if len(v) > 2}
    return rates, last


def _expected_rate(key: str) -> float:
    return STREAMS[key.split("[")[0]]


def _check(rates: dict[str, float], last: dict[str, object], who: str) -> None:
    for key, rate in rates.items():
        want = _expected_rate(key)
        assert abs(rate - want) <= RATE_TOLERANCE * want, f"{who}: {key} at {rate:.1f} Hz"
    for instance in (0, 1):
        d = last[f"DISTANCE_SENSOR[{instance}]"]
        assert (d.min_distance, d.max_distance, d.orientation) == (20, 4000, 25), (who, d)
        assert 0 <= d.current_distance < d.min_distance, (who, d)


def _request_streams(sim) -> None:
    """SET_MESSAGE_INTERVAL for every companion stream on SERIAL1, then wait for EKF3's
    position (LOCAL_POSITION_NED comes 20–40 autopilot s after boot; ours once its GPS1 has a
    fix): the streams are compared from then on."""
    sim.keep.update(STREAMS)
    for name, hz in STREAMS.items():
        sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                       getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}"),
                                       1e6 / hz, 0, 0, 0, 0, 0)
    assert sim.wait(lambda: any(m.get_type() == "LOCAL_POSITION_NED" for _, m in sim.messages),
                    60.0), "EKF3 never had a position"


def _record(sim, seconds: float) -> list[tuple[float, object]]:
    """Everything SERIAL1 kept over the next ``seconds`` of autopilot time."""
    with sim._lock:
        sim.messages.clear()
    start = sim.boot_s
    assert sim.wait(lambda: sim.boot_s - start >= seconds, 30 * seconds), "autopilot clock"
    with sim._lock:
        return list(sim.messages)


def _our_vehicle() -> LockstepClient:
    """``ftc sitl``'s vehicle (Tarot 650, seed 1) in lockstep, asked for the same streams."""
    tarot = load_named_vehicle("tarot650")
    world = World(tarot, load_sensor_config(default_sensor_config_path()), seed=1)
    client = LockstepClient(LockstepLink(SimVehicle(world)))
    for name, hz in STREAMS.items():
        client.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}"), 1e6 / hz)
    return client


def _our_record(client: LockstepClient, seconds: float) -> list[tuple[float, object]]:
    """``seconds`` of our vehicle's messages, stamped every 10 ms of its clock."""
    out = []
    for _ in range(round(seconds / 0.01)):
        out += [(client.link.t, m) for m in client.run(0.01)]
    return out


def _compare(phase: str, theirs: list[tuple[float, object]], ours: list[tuple[float, object]],
             check) -> None:
    """Print both records' rates, rangefinder readings and :data:`DIFFERING` fields
    (MEASURED), then: the same message set, and ``check(rates, last, who)`` on each."""
    profiles = {"ArduPilot": _profile(theirs), "ours": _profile(ours)}
    for who, (rates, last) in profiles.items():
        print(f"MEASURED {who} {phase}", {k: round(v, 1) for k, v in sorted(rates.items())},
              {k: last[k].current_distance for k in last if k.startswith("DIST")},
              {k: {f: getattr(last[k], f) for f in fields} for k, fields in DIFFERING.items()
               if k in last})
    assert set(profiles["ours"][0]) == set(profiles["ArduPilot"][0])
    for who, (rates, last) in profiles.items():
        check(rates, last, who)


def test_identity_streams_rates_and_ranges_match_ours(quad) -> None:
    copter, sim = quad
    hb = sim.heartbeat
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    sim.conn.param_fetch_one("GPS2_TYPE")
    assert sim.wait(lambda: any(v == 1 for _, v in sim.echoes.get("GPS2_TYPE", [])), 10)

    _request_streams(sim)
    time.sleep(1.0)
    theirs = _record(sim, 4.0)                                # stamped with boot time
    client = _our_vehicle()
    client.run(1.0)
    _compare("ground", theirs, _our_record(client, 4.0), _check)


def _check_hover(rates: dict[str, float], last: dict[str, object], who: str) -> None:
    """The hover's pass criteria (module docstring), on one vehicle's 4 s record."""
    for key, rate in rates.items():
        want = _expected_rate(key)
        assert abs(rate - want) <= RATE_TOLERANCE * want, f"{who}: {key} at {rate:.1f} Hz"
    pos = last["LOCAL_POSITION_NED"]
    height = -pos.z
    assert abs(height - HOVER_M) <= 0.3, (who, pos)
    assert max(abs(pos.vx), abs(pos.vy), abs(pos.vz)) <= 0.3, (who, pos)
    for instance in (0, 1):        # both rangefinders read the height (cm), in range
        d = last[f"DISTANCE_SENSOR[{instance}]"]
        assert d.min_distance <= d.current_distance <= d.max_distance, (who, d)
        assert abs(d.current_distance / 100.0 - height) <= 0.15, (who, d, height)
    for kind in ("RAW_IMU", "SCALED_IMU2"):   # one g up (mG), level, still (mrad/s)
        imu = last[kind]
        assert -1100 <= imu.zacc <= -900 and max(abs(imu.xacc), abs(imu.yacc)) <= 100, (who, imu)
        assert max(abs(imu.xgyro), abs(imu.ygyro), abs(imu.zgyro)) <= 50, (who, imu)
        assert 0 < abs(complex(imu.xmag, imu.ymag)) <= 1000, (who, imu)   # a field (mGauss)
    for kind in ("GPS_RAW_INT", "GPS2_RAW"):  # a 3-D fix or better, hovering
        gps = last[kind]
        assert gps.fix_type >= 3 and gps.satellites_visible >= 6, (who, gps)
        assert 0 < gps.eph <= 200 and gps.vel <= 50, (who, gps)
    servo = last["SERVO_OUTPUT_RAW"]
    motors = [getattr(servo, f"servo{i}_raw") for i in range(1, 5)]
    assert all(1100 <= pwm <= 1950 for pwm in motors), (who, motors)
    assert max(motors) - min(motors) <= 100, (who, motors)          # a symmetric hover
    assert all(getattr(servo, f"servo{i}_raw") == 0 for i in range(5, 17)), (who, servo)


def test_streams_and_fields_in_a_hover_match_ours(quad) -> None:
    copter, sim = quad
    sim.keep.update(("GLOBAL_POSITION_INT", "STATUSTEXT", "COMMAND_ACK"))
    sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000,
                                   0, 0, 0, 0, 0)
    _request_streams(sim)
    take_off(sim, HOVER_M)
    _record(sim, 2.0)                                         # settle
    theirs = _record(sim, 4.0)
    assert land_and_disarm(sim), "the quad did not land and disarm"

    client = _our_vehicle()
    assert client.wait("LOCAL_POSITION_NED", 60.0) is not None
    for command, *params in ((mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4),
                             (mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
                             (mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, HOVER_M)):
        client.command(command, *params)
        ack = client.ack(command)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, ack
    assert client.wait("LOCAL_POSITION_NED", 30.0, lambda m: -m.z >= 0.9 * HOVER_M)
    client.run(2.0)
    _compare("hover", theirs, _our_record(client, 4.0), _check_hover)
