"""The simulated ArduCopter over MAVLink in lockstep: identity, streams, commands, GUIDED rules,
failsafe and signing — every rule of the vehicle's protocol, checked on the wire."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.faults import Fault
from companion.model.frames import euler_from_quat, quat_from_euler
from companion.model.params import load_named_vehicle
from sitl.lockstep import LockstepLink
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.flight import MODES
from sitl.vehicle.vehicle import SimVehicle
from sitl.world import World
from tests.mavlink_wire import LockstepClient

SENSORS = load_sensor_config(default_sensor_config_path())
ACCEPTED, FAILED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED
GUIDED = MODES["GUIDED"]


def make(name: str = "tarot650", seed: int = 1, faults=()) -> tuple[SimVehicle, LockstepClient]:
    world = World(load_named_vehicle(name), SENSORS, seed=seed, faults=faults)
    vehicle = SimVehicle(world)
    return vehicle, LockstepClient(LockstepLink(vehicle))


@pytest.fixture
def sim() -> tuple[SimVehicle, LockstepClient]:
    return make()


def set_mode(client: LockstepClient, mode: int):
    client.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
    return client.ack(mavlink.MAV_CMD_DO_SET_MODE)


def arm(client: LockstepClient, force: bool = False):
    client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)
    return client.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)


def takeoff(client: LockstepClient, altitude: float = 5.0, climb_s: float = 8.0) -> None:
    client.run(1.0)                      # first GPS fixes
    assert set_mode(client, GUIDED).result == ACCEPTED
    assert arm(client).result == ACCEPTED
    client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[0] * 6, altitude)
    assert client.ack(mavlink.MAV_CMD_NAV_TAKEOFF).result == ACCEPTED
    client.run(climb_s)


def altitude(vehicle: SimVehicle) -> float:
    return -vehicle.world.truth().position_ned[2]


def attitude_msg(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, thrust: float = 0.5,
                 mask: int = 0b111, q=None) -> mavlink.MAVLink_message:
    q = q or quat_from_euler(roll, pitch, yaw)
    return mavlink.MAVLink_set_attitude_target_message(0, 1, 1, mask, q, 0, 0, 0, thrust)


def tilt_deg(vehicle: SimVehicle) -> float:
    roll, pitch, _ = euler_from_quat(vehicle.world.truth().quaternion)
    return math.degrees(max(abs(roll), abs(pitch)))


# --- identity and streams ---------------------------------------------------------------------

def test_fresh_link_sends_only_heartbeats_at_1hz_as_arducopter(sim) -> None:
    _, client = sim
    got = client.run(5.0)
    kinds = {m.get_type() for m in got}
    assert kinds <= {"HEARTBEAT", "STATUSTEXT"}
    beats = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert len(beats) in (5, 6)
    hb = beats[-1]
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == MODES["STABILIZE"] and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY


def test_octorotor_identifies_as_octorotor() -> None:
    _, client = make("modulo_x8")
    hb = client.wait("HEARTBEAT", 1.5)
    assert hb.type == mavlink.MAV_TYPE_OCTOROTOR


def test_message_interval_sets_a_rate_that_persists_across_reconnects(sim) -> None:
    vehicle, client = sim
    client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_RAW_IMU, 20_000)
    assert client.ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == ACCEPTED
    got = client.run(2.0)
    assert 95 <= sum(m.get_type() == "RAW_IMU" for m in got) <= 101
    again = LockstepClient(LockstepLink(vehicle))     # a new connection on the same port
    got = again.run(1.0)
    assert 48 <= sum(m.get_type() == "RAW_IMU" for m in got) <= 51


def test_request_data_stream_enables_the_raw_sensors_group(sim) -> None:
    _, client = sim
    client.send(mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_RAW_SENSORS, 10, 1))
    kinds = {m.get_type() for m in client.run(2.0)}
    assert {"RAW_IMU", "SCALED_IMU2", "SCALED_PRESSURE"} <= kinds


def test_request_message_and_unsupported_command(sim) -> None:
    _, client = sim
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    version = client.wait("AUTOPILOT_VERSION")
    assert version.flight_sw_version >> 24 == 4
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    acks = [m for m in client.received if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(mavlink.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)]
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_WIND)   # cannot build
    assert client.ack(mavlink.MAV_CMD_REQUEST_MESSAGE).result == FAILED
    client.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    assert client.ack(mavlink.MAV_CMD_DO_FLIGHTTERMINATION).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_timesync_is_answered(sim) -> None:
    vehicle, client = sim
    client.run(0.5)
    client.send(mavlink.MAVLink_timesync_message(0, 123456))
    reply = client.wait("TIMESYNC")
    assert reply.ts1 == 123456 and reply.tc1 == pytest.approx(vehicle.world.t * 1e9, abs=5e6)


def test_param_protocol_lists_and_sets(sim) -> None:
    vehicle, client = sim
    client.send(mavlink.MAVLink_param_request_list_message(1, 1))
    got = [m for m in client.run(0.1) if m.get_type() == "PARAM_VALUE"]
    assert len(got) == len(vehicle.params) == got[0].param_count
    assert {m.param_id for m in got} >= {"GUID_TIMEOUT", "SIM_GPS1_GLTCH_X", "MAV1_RAW_SENS"}
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"GUID_OPTIONS", 8, mavlink.MAV_PARAM_TYPE_INT32))
    echo = client.wait("PARAM_VALUE", 0.5, lambda m: m.param_id == "GUID_OPTIONS")
    assert echo.param_value == 8 and vehicle.copter.thrust_is_thrust


def test_sensor_set_of_the_parm_file_is_applied_at_boot(sim) -> None:
    vehicle, _ = sim
    assert vehicle.params.get("RNGFND1_TYPE") == 100 and vehicle.params.get("GPS2_TYPE") == 1
    assert vehicle.params.get("SIM_GPS2_ENABLE") == 1


# --- modes, arming, take-off, landing ---------------------------------------------------------

def test_mode_changes_and_set_mode_ack(sim) -> None:
    vehicle, client = sim
    client.run(1.0)
    assert set_mode(client, MODES["LOITER"]).result == ACCEPTED
    client.send(mavlink.MAVLink_set_mode_message(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED))
    ack = client.ack(mavlink.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == ACCEPTED and vehicle.copter.mode == GUIDED
    assert set_mode(client, 99).result == FAILED
    client.command(mavlink.MAV_CMD_DO_SET_MODE, 0, MODES["LAND"])   # no custom-mode flag
    assert client.ack(mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_UNSUPPORTED
    hb = client.wait("HEARTBEAT", 1.5)
    assert hb.custom_mode == GUIDED and hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED


def test_arming_checks_refuse_with_arducopter_reasons() -> None:
    vehicle, client = make(faults=[Fault("gps1", "dropout")])
    client.run(1.0)
    assert set_mode(client, GUIDED).result == FAILED          # no position estimate
    assert arm(client).result == FAILED
    text = [m.text for m in client.received if m.get_type() == "STATUSTEXT"]
    assert "PreArm: GPS 1: Bad fix" in text
    assert arm(client, force=True).result == ACCEPTED and vehicle.copter.armed


def test_arming_refused_in_land_and_takeoff_refused_outside_guided(sim) -> None:
    vehicle, client = sim
    client.run(1.0)
    assert set_mode(client, MODES["LAND"]).result == ACCEPTED
    assert arm(client).result == FAILED
    assert any(m.get_type() == "STATUSTEXT" and m.text == "Arm: Mode not armable" for m in client.received)
    assert set_mode(client, MODES["STABILIZE"]).result == ACCEPTED
    assert arm(client).result == ACCEPTED
    client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[0] * 6, 5.0)
    assert client.ack(mavlink.MAV_CMD_NAV_TAKEOFF).result == FAILED


def test_takeoff_hover_land_and_disarm(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 8.0)
    assert altitude(vehicle) == pytest.approx(5.0, abs=0.15)
    hb = client.wait("HEARTBEAT", 1.5)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == mavlink.MAV_STATE_ACTIVE
    client.command(mavlink.MAV_CMD_NAV_LAND)
    assert client.ack(mavlink.MAV_CMD_NAV_LAND).result == ACCEPTED
    client.run(14.0)
    assert vehicle.world.truth().on_ground and not vehicle.copter.armed
    assert any(m.get_type() == "STATUSTEXT" and m.text == "Disarming motors" for m in client.received)


def test_disarm_in_flight_needs_force(sim) -> None:
    vehicle, client = sim
    takeoff(client, 3.0, 5.0)
    client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0)
    assert client.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == FAILED and vehicle.copter.armed


def test_position_target_local_ned(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    ignore_vel_acc_yaw = (0b111 << 3) | (0b111 << 6) | (1 << 10) | (1 << 11)
    client.send(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, ignore_vel_acc_yaw, 4.0, -3.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0))
    client.run(10.0)
    n, e, d = vehicle.world.truth().position_ned
    assert math.hypot(n - 4.0, e + 3.0) < 0.2 and d == pytest.approx(-5.0, abs=0.2)


def test_rtl_returns_home_and_lands(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    client.send(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, 6.0, 0.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0))
    client.run(8.0)
    assert set_mode(client, MODES["RTL"]).result == ACCEPTED
    client.run(45.0)
    truth = vehicle.world.truth()
    assert truth.on_ground and math.hypot(*truth.position_ned[:2]) < 0.6 and not vehicle.copter.armed


# --- GUIDED attitude targets --------------------------------------------------------------------

def hover_by_attitude(client: LockstepClient, seconds: float, **target) -> None:
    """Send SET_ATTITUDE_TARGET at 25 Hz for ``seconds``."""
    period = 0.04
    state = {"next": client.link.t}

    def every(t: float) -> None:
        if t >= state["next"]:
            client.send(attitude_msg(**target))
            state["next"] += period

    client.run(seconds, every)


def test_climb_rate_thrust_holds_climbs_and_descends(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    start = altitude(vehicle)
    hover_by_attitude(client, 5.0, thrust=0.5)
    assert altitude(vehicle) == pytest.approx(start, abs=0.2) and tilt_deg(vehicle) < 1.0
    hover_by_attitude(client, 2.0, thrust=0.9)      # 0.8 × WPNAV_SPEED_UP = 2 m/s up
    assert vehicle.world.truth().velocity_ned[2] == pytest.approx(-2.0, abs=0.25)
    hover_by_attitude(client, 5.0, thrust=0.1)      # 0.8 × WPNAV_SPEED_DN = 1.2 m/s down
    # (5 s: reversing from 2 m/s up at WPNAV_ACCEL_Z's 1 m/s² takes over 3 s)
    assert vehicle.world.truth().velocity_ned[2] == pytest.approx(1.2, abs=0.2)


def test_thrust_mode_with_guid_options_bit3(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    vehicle.params.set("GUID_OPTIONS", 8)
    hover = vehicle.autopilot.pos.hover_throttle
    hover_by_attitude(client, 2.0, thrust=hover + 0.15)
    assert vehicle.world.truth().velocity_ned[2] < -0.5       # more than hover thrust: climbs
    hover_by_attitude(client, 2.0, thrust=hover - 0.15)
    assert vehicle.world.truth().velocity_ned[2] > 0.3        # less: descends


def test_tilt_target_is_tracked(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    hover_by_attitude(client, 1.0, roll=math.radians(10.0))
    roll = math.degrees(euler_from_quat(vehicle.world.truth().quaternion)[0])
    assert roll == pytest.approx(10.0, abs=1.0)


@pytest.mark.parametrize("bad", [
    {"q": (1.1, 0.0, 0.0, 0.0)},                        # not a unit quaternion
    {"mask": 0b110, "roll": math.radians(15)},          # some body rates given, not all
    {"mask": 0b111 | (1 << 6), "roll": math.radians(15)},  # throttle ignored
    {"q": (math.nan, 0.0, 0.0, 1.0)},
], ids=["non-unit-q", "partial-rates", "throttle-ignore", "nan"])
def test_invalid_attitude_targets_are_ignored(sim, bad) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    hover_by_attitude(client, 1.0, thrust=0.5)
    bad_q = bad.get("q")
    target = {k: v for k, v in bad.items() if k != "q"}
    client.send(attitude_msg(q=bad_q, **({"roll": math.radians(15)} | target)) if bad_q
                else attitude_msg(**target))
    hover_by_attitude(client, 1.0, thrust=0.5)   # keeps flying the last valid (level) target
    assert tilt_deg(vehicle) < 2.0


def test_guid_timeout_levels_and_holds_height(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    hover_by_attitude(client, 1.0, roll=math.radians(12.0), thrust=0.5)
    assert tilt_deg(vehicle) > 8.0
    start = altitude(vehicle)
    client.run(vehicle.params.get("GUID_TIMEOUT") + 2.0)   # no more targets
    assert tilt_deg(vehicle) < 1.0
    assert altitude(vehicle) == pytest.approx(start, abs=0.5)


# --- failsafe and signing -----------------------------------------------------------------------

def test_gcs_heartbeat_loss_triggers_the_configured_failsafe(sim) -> None:
    vehicle, client = sim
    vehicle.params.set("FS_GCS_ENABLE", 5)                  # LAND
    beat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    state = {"next": 0.0}

    def heartbeats(t: float) -> None:
        if t >= state["next"]:
            client.send(beat)
            state["next"] += 1.0

    client.run(1.0, heartbeats)
    takeoff(client, 5.0, 0.0)
    client.run(7.0, heartbeats)
    assert vehicle.copter.mode == GUIDED                    # heartbeats flowing: no failsafe
    client.run(6.0)                                         # GCS silent > FS_GCS_TIMEOUT (5 s)
    assert vehicle.copter.mode == MODES["LAND"] and vehicle.copter.gcs_failsafe
    assert any(m.get_type() == "STATUSTEXT" and m.text == "GCS Failsafe" for m in client.received)


def test_signing_ignores_unsigned_commands_but_telemetry_flows(sim) -> None:
    vehicle, client = sim
    key = bytes(range(32))
    client.run(1.0)
    client.send(mavlink.MAVLink_setup_signing_message(1, 1, key, 1_000_000))
    client.run(0.1)
    assert set_mode(client, GUIDED) is None                 # unsigned: ignored, no ACK
    assert vehicle.copter.mode != GUIDED
    client.mav.signing.secret_key = key
    client.mav.signing.sign_outgoing = True
    client.mav.signing.timestamp = 2_000_000
    got = client.run(1.5)
    assert any(m.get_type() == "HEARTBEAT" for m in got)    # telemetry still flows (signed)
    assert set_mode(client, GUIDED).result == ACCEPTED
    assert vehicle.channel(0).stats.bad_frames >= 1


# --- robustness, reproducibility, speed -------------------------------------------------------

def test_same_seed_gives_identical_bytes() -> None:
    def flight(seed: int) -> bytes:
        vehicle, client = make(seed=seed)
        client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_RAW_IMU, 20_000)
        link, data = client.link, bytearray()
        for _ in range(round(3.0 / vehicle.world.dt)):
            link.step()
            data += link.read()
        return bytes(data)

    a, b = flight(5), flight(5)
    assert a == b and a != flight(6)


def test_sixty_second_lockstep_hover_runs_well_under_ten_seconds() -> None:
    vehicle, client = make()
    takeoff(client, 5.0, 0.0)
    # CPU seconds of this process, not wall time: the suite runs on parallel workers, and a
    # busy machine stretches the wall clock without the simulator being any slower
    start = time.process_time()
    client.run(60.0)
    elapsed = time.process_time() - start
    assert altitude(vehicle) == pytest.approx(5.0, abs=0.2)
    assert elapsed < 10.0, f"60 s of lockstep flight took {elapsed:.1f} s of CPU"


def test_garbage_bytes_are_counted_and_the_vehicle_keeps_answering(sim) -> None:
    vehicle, client = sim
    good = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client.mav)
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF                                      # checksum broken
    client.link.write(bytes(corrupt) + bytes(range(256)))
    client.run(0.1)
    assert vehicle.channel(0).stats.bad_frames >= 1
    # The garbage holds a frame start (0xFD) announcing a 255-byte payload, so the parser eats
    # the next ~280 bytes, as any MAVLink parser (ArduPilot's too) would; a GCS retries an
    # unanswered command and the parser resynchronises.
    acks = [set_mode(client, MODES["ALT_HOLD"]) for _ in range(10)]
    assert any(a is not None and a.result == ACCEPTED for a in acks)



def test_guided_nogps_flies_attitude_targets_without_gps() -> None:
    vehicle, client = make(faults=[Fault("gps1", "dropout")])
    client.run(0.5)
    assert set_mode(client, MODES["GUIDED_NOGPS"]).result == ACCEPTED
    assert arm(client, force=True).result == ACCEPTED        # no GPS: the fix check needs force
    hover_by_attitude(client, 3.0, thrust=0.8)               # climb-rate thrust: 1.5 m/s up
    assert altitude(vehicle) > 2.0
    client.send(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, 5.0, 0.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0))
    client.run(1.0)
    assert abs(vehicle.world.truth().position_ned[0]) < 0.5   # position targets need GUIDED


def test_position_target_global_int_relative_altitude(sim) -> None:
    vehicle, client = sim
    takeoff(client, 5.0, 7.0)
    home = vehicle.home
    lat = home.lat_deg + 3.0 / 111_200.0                     # ≈ 3 m north
    client.send(mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
        round(lat * 1e7), round(home.lon_deg * 1e7), 6.0, 0, 0, 0, 0, 0, 0, 0, 0))
    client.run(8.0)
    n, e, d = vehicle.world.truth().position_ned
    assert n == pytest.approx(3.0, abs=0.2) and abs(e) < 0.2 and d == pytest.approx(-6.0, abs=0.2)


def test_sim_gps_glitch_through_param_set_moves_gps1_only(sim) -> None:
    vehicle, client = sim
    for name in ("GPS_RAW_INT", "GPS2_RAW"):
        client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), 200_000)
    before = client.run(2.0)
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"SIM_GPS1_GLTCH_X", 4.5e-5, mavlink.MAV_PARAM_TYPE_REAL32))
    client.run(1.0)
    after = client.run(2.0)

    def mean_lat(msgs, kind):
        lats = [m.lat for m in msgs if m.get_type() == kind]
        return sum(lats) / len(lats) / 1e7

    jump_m = (mean_lat(after, "GPS_RAW_INT") - mean_lat(before, "GPS_RAW_INT")) * 111_200
    other_m = (mean_lat(after, "GPS2_RAW") - mean_lat(before, "GPS2_RAW")) * 111_200
    assert jump_m == pytest.approx(5.0, abs=0.5) and abs(other_m) < 0.5


def test_sim_engine_fail_on_the_x8_kills_the_motor_on_that_servo() -> None:
    vehicle, client = make("modulo_x8")
    takeoff(client, 3.0, 6.0)
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"SIM_ENGINE_MUL", 0, mavlink.MAV_PARAM_TYPE_REAL32))
    client.send(mavlink.MAVLink_param_set_message(1, 1, b"SIM_ENGINE_FAIL", 16, mavlink.MAV_PARAM_TYPE_INT32))
    client.run(3.0)
    thrust = vehicle.world.motors().thrust_n
    assert thrust[7] < 1e-6 and min(thrust[:7]) > 0.5        # SERVO5 drives our motor 8 (lag → 0)
    assert altitude(vehicle) == pytest.approx(3.0, abs=1.0)  # the mixer compensates


def test_unused_command_params_may_be_nan_as_mavsdk_sends_them(sim) -> None:
    vehicle, client = sim
    takeoff(client, 3.0, 5.0)
    client.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan)     # yaw NaN = unset
    assert client.ack(mavlink.MAV_CMD_NAV_LAND).result == ACCEPTED
    assert vehicle.copter.mode == MODES["LAND"]
    client.command(mavlink.MAV_CMD_DO_SET_MODE, math.nan, GUIDED)  # a used parameter: refused
    assert client.ack(mavlink.MAV_CMD_DO_SET_MODE).result == FAILED


def test_get_home_position_and_ftp_nak(sim) -> None:
    _, client = sim
    client.command(mavlink.MAV_CMD_GET_HOME_POSITION)
    home = client.wait("HOME_POSITION")
    assert home is not None and home.latitude != 0
    request = bytearray(251)
    request[0:2] = (7).to_bytes(2, "little")
    request[3] = 4                                           # OpenFileRO
    client.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, bytes(request)))
    nak = bytes(client.wait("FILE_TRANSFER_PROTOCOL").payload)
    assert int.from_bytes(nak[0:2], "little") == 8 and nak[3] == 129 and nak[5] == 4 and nak[12] == 10
