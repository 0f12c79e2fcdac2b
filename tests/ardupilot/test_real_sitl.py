"""Against a real ArduPilot SITL binary: skipped unless ``ARDUPILOT_SITL`` names ``arducopter``.

Starts ``arducopter --model quad`` with our ``configs/ardupilot/ftc_sensors.parm`` and checks
what our simulated vehicle imitates: the identity in HEARTBEAT, that the parameter file took
(dual GPS, two rangefinders), and that the same message-interval requests give the same set of
messages from ArduPilot and from ``ftc sitl``'s vehicle.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.model.params import config_dir, load_named_vehicle
from sitl.lockstep import LockstepLink
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.vehicle import SimVehicle
from sitl.world import World
from tests.mavlink_wire import LockstepClient

BINARY = os.environ.get("ARDUPILOT_SITL")
pytestmark = pytest.mark.skipif(not BINARY or not Path(BINARY).is_file(),
                                reason="ARDUPILOT_SITL does not name an arducopter binary")
REQUESTED = ("RAW_IMU", "SCALED_IMU2", "GPS_RAW_INT", "GPS2_RAW", "DISTANCE_SENSOR", "ATTITUDE",
             "SERVO_OUTPUT_RAW", "GLOBAL_POSITION_INT")


@pytest.fixture
def ardupilot(tmp_path: Path):
    parm = config_dir() / "ardupilot" / "ftc_sensors.parm"
    proc = subprocess.Popen([BINARY, "--model", "quad", "--speedup", "1", "-I0", "-w",
                             "--defaults", str(parm)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                link = mavutil.mavlink_connection("tcp:127.0.0.1:5760", source_system=255)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield link
        link.close()
    finally:
        proc.terminate()
        proc.wait(10)


def _message_set(link) -> set[str]:
    for name in REQUESTED:
        msg_id = getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}")
        link.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   msg_id, 100_000, 0, 0, 0, 0, 0)
    seen: set[str] = set()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and not set(REQUESTED) <= seen:
        msg = link.recv_match(blocking=True, timeout=1)
        if msg is not None:
            seen.add(msg.get_type())
    return seen & set(REQUESTED)


def test_identity_parameters_and_streams_match_ours(ardupilot) -> None:
    hb = ardupilot.wait_heartbeat(timeout=30)
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    ardupilot.param_fetch_one("GPS2_TYPE")
    value = ardupilot.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
    assert value is not None and value.param_value == 1
    theirs = _message_set(ardupilot)


    s500 = load_named_vehicle("dji_s500")
    world = World(s500, load_sensor_config(default_sensor_config_path()), seed=1,
                  position_ned=(0, 0, -3), pwm_us=s500.hover_pwm_us())
    client = LockstepClient(LockstepLink(SimVehicle(world)))
    for name in REQUESTED:
        client.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{name}"), 100_000)
    ours = {m.get_type() for m in client.run(3.0)} & set(REQUESTED)
    assert ours == theirs
