"""Conformance with clients nobody here wrote: MAVSDK, pymavlink's mavutil and MAVProxy fly or
drive ``ftc sitl`` (a real subprocess on loopback) as they do ArduCopter 4.7 SITL.

* MAVSDK 4 (``mavsdk.asyncio``, the C++ library in the wheel, no mavsdk_server) connects to the
  TCP listener with ``tcpout://``, discovers an ArduPilot autopilot, arms, has its take-off and
  land commands accepted; a pymavlink connection on a ``--out`` UDP port sees the climb, the
  LAND mode and the disarm on touchdown. MAVSDK's health flags and position stream are not
  required: against real ArduCopter 4.7 they do not come up either.
* pymavlink's mavutil on the TCP listener: telemetry by SET_MESSAGE_INTERVAL, GUIDED, arm,
  NAV_TAKEOFF to 5 m, a hover on SET_ATTITUDE_TARGET (thrust 0.5 = hold the climb rate) at
  25 Hz or more of simulated time, NAV_LAND until the HEARTBEAT's armed flag clears.
* MAVProxy headless (its shell read from a pipe, no GUI modules, no state on disk) on the TCP
  listener: downloads and lists the parameters, changes the mode; a pymavlink connection on a
  ``--out`` port checks the mode and a parameter it set.

Every wait is bounded in wall-clock time; every process is killed (its process group) when the
test ends. Simulated time runs a few times faster than the wall clock.
"""

from __future__ import annotations

import asyncio
import importlib.util
import math
import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.integration.conftest import kill_group

GUIDED, LAND = 4, 9                    # ArduCopter custom modes
TAKEOFF_ALT_M = 5.0
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


# --- pymavlink helpers --------------------------------------------------------------------------

def udp_observer() -> tuple[mavutil.mavfile, int]:
    """A pymavlink ``udpin`` connection on a free loopback port, for ``ftc sitl --out``."""
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=254,
                                      dialect="ardupilotmega")
    return conn, conn.port.getsockname()[1]


def recv(conn: mavutil.mavfile, kinds: list[str] | str, until: Callable[[object], bool],
         timeout_s: float, what: str):
    """The first message of ``kinds`` for which ``until`` holds, within ``timeout_s`` wall."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kinds, blocking=True,
                              timeout=min(0.5, max(0.01, deadline - time.monotonic())))
        if msg is None:
            continue
        last = msg
        if until(msg):
            return msg
    raise AssertionError(f"no {what} within {timeout_s:g} s (last {kinds}: {last})")


def drain(conn: mavutil.mavfile) -> None:
    """Read away what has queued up on ``conn``: a UDP socket left unread fills up and then
    drops the newest datagrams, e.g. the answer to a request about to be sent."""
    while conn.recv_match(blocking=False) is not None:
        pass


def request_interval(conn: mavutil.mavfile, msg_id: int, rate_hz: float) -> None:
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                               msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0)


def command_ack(conn: mavutil.mavfile, command: int, timeout_s: float = 5.0):
    return recv(conn, "COMMAND_ACK", lambda m: m.command == command, timeout_s,
                f"COMMAND_ACK for command {command}")


def relative_alt_m(msg) -> float:
    return msg.relative_alt / 1000.0


def is_armed(heartbeat) -> bool:
    return bool(heartbeat.base_mode & ARMED)


def vehicle_heartbeat(msg) -> bool:
    return msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1


def start_observer(ftc_sitl, speedup: float, streams: bool = True):
    """``ftc sitl`` with one UDP output and a pymavlink observer on it; with ``streams``,
    GLOBAL_POSITION_INT and GPS_RAW_INT requested on that output."""
    observer, port = udp_observer()
    sitl = ftc_sitl(outs=[port], speedup=speedup)
    recv(observer, "HEARTBEAT", vehicle_heartbeat, 10.0, "HEARTBEAT on the UDP output")
    if streams:
        request_interval(observer, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0)
        request_interval(observer, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0)
        recv(observer, "GLOBAL_POSITION_INT", lambda m: True, 10.0, "GLOBAL_POSITION_INT")
    return sitl, observer


# --- MAVSDK -------------------------------------------------------------------------------------

def _mavsdk_asyncio():
    """mavsdk.asyncio of MAVSDK-Python 4 (the C library in the wheel), or skip."""
    if importlib.util.find_spec("mavsdk") is None:
        pytest.skip("mavsdk is not installed (pip install -e '.[test]')")
    try:
        import mavsdk.asyncio as api
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.info import InfoAsync
    except ImportError as exc:
        pytest.skip(f"mavsdk {getattr(sys.modules.get('mavsdk'), '__version__', '?')} has no "
                    f"mavsdk.asyncio (MAVSDK-Python 4's in-process API): {exc}")
    except OSError as exc:   # libcmavsdk.so not loadable on this platform
        pytest.skip(f"MAVSDK's C library cannot load here: {exc}")
    return api, ActionAsync, InfoAsync


def test_mavsdk_discovers_arms_takes_off_and_lands(ftc_sitl) -> None:
    api, ActionAsync, InfoAsync = _mavsdk_asyncio()
    sitl, observer = start_observer(ftc_sitl, speedup=4.0)
    try:
        asyncio.run(asyncio.wait_for(_mavsdk_flight(api, ActionAsync, InfoAsync, sitl,
                                                    observer), timeout=40.0))
    finally:
        observer.close()


async def _mavsdk_flight(api, ActionAsync, InfoAsync, sitl, observer) -> None:
    config = api.Configuration.create_with_component_type(api.ComponentType.GROUND_STATION)
    async with api.Mavsdk(config) as drone:
        await asyncio.wait_for(drone.add_any_connection(f"tcpout://{sitl.host}:{sitl.port}"), 5)
        system = await drone.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK discovered no autopilot"
        assert await system.is_connected()
        assert await system.has_autopilot()
        assert await system.autopilot_type() == api.Autopilot.ARDUPILOT
        assert await system.get_system_id() == 1

        version = await asyncio.wait_for(InfoAsync(system).get_version(), 10)
        assert (version.flight_sw_major, version.flight_sw_minor) == (4, 7)

        action = ActionAsync(system)
        await asyncio.wait_for(action.set_takeoff_altitude(TAKEOFF_ALT_M), 10)
        assert await asyncio.wait_for(action.get_takeoff_altitude(), 10) == \
            pytest.approx(TAKEOFF_ALT_M)
        # the vehicle needs its first GPS fixes before GUIDED (MAVSDK's takeoff mode) is allowed
        await asyncio.to_thread(recv, observer, "GPS_RAW_INT", lambda m: m.fix_type >= 3,
                                10.0, "a 3D GPS fix")
        await asyncio.wait_for(action.arm(), 10)
        await asyncio.wait_for(action.takeoff(), 10)

        climbed = await asyncio.to_thread(
            recv, observer, "GLOBAL_POSITION_INT",
            lambda m: relative_alt_m(m) > TAKEOFF_ALT_M - 0.5, 15.0, "climb to ~5 m")
        assert relative_alt_m(climbed) < TAKEOFF_ALT_M + 1.0
        beat = await asyncio.to_thread(recv, observer, "HEARTBEAT", vehicle_heartbeat, 5.0,
                                       "HEARTBEAT")
        assert is_armed(beat) and beat.custom_mode == GUIDED

        await asyncio.wait_for(action.land(), 10)
        await asyncio.to_thread(recv, observer, "HEARTBEAT",
                                lambda m: vehicle_heartbeat(m) and m.custom_mode == LAND, 5.0,
                                "LAND mode after MAVSDK's land()")
        await asyncio.to_thread(recv, observer, "HEARTBEAT",
                                lambda m: vehicle_heartbeat(m) and not is_armed(m), 20.0,
                                "disarm on touchdown")
        landed = await asyncio.to_thread(recv, observer, "GLOBAL_POSITION_INT",
                                         lambda m: True, 5.0, "GLOBAL_POSITION_INT")
        assert abs(relative_alt_m(landed)) < 0.3


# --- pymavlink ----------------------------------------------------------------------------------

@pytest.fixture
def tcp_client(ftc_sitl) -> Iterator[tuple[object, mavutil.mavfile]]:
    sitl = ftc_sitl(speedup=2.0)
    conn = mavutil.mavlink_connection(sitl.tcp, source_system=255, dialect="ardupilotmega",
                                      autoreconnect=False)
    try:
        yield sitl, conn
    finally:
        conn.close()


def test_pymavlink_flies_guided_takeoff_attitude_hover_and_land(tcp_client) -> None:
    sitl, conn = tcp_client
    speedup = 2.0
    beat = conn.wait_heartbeat(timeout=10)
    assert beat is not None, "no HEARTBEAT on the TCP listener"
    assert beat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert beat.type == mavlink.MAV_TYPE_QUADROTOR
    assert conn.flightmode == "STABILIZE" and not is_armed(beat)

    for msg_id, rate in ((mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20.0),
                         (mavlink.MAVLINK_MSG_ID_ATTITUDE, 20.0),
                         (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 5.0)):
        request_interval(conn, msg_id, rate)
        assert command_ack(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == \
            mavlink.MAV_RESULT_ACCEPTED
    attitude = recv(conn, "ATTITUDE", lambda m: True, 5.0, "ATTITUDE")
    assert abs(attitude.roll) < 0.1 and abs(attitude.pitch) < 0.1
    recv(conn, "GPS_RAW_INT", lambda m: m.fix_type >= 3, 10.0, "a 3D GPS fix")
    position = recv(conn, "GLOBAL_POSITION_INT", lambda m: True, 5.0, "GLOBAL_POSITION_INT")
    assert position.lat != 0 and position.lon != 0 and abs(relative_alt_m(position)) < 0.3

    conn.set_mode("GUIDED")
    recv(conn, "HEARTBEAT", lambda m: vehicle_heartbeat(m) and m.custom_mode == GUIDED, 5.0,
         "GUIDED in the HEARTBEAT")
    conn.arducopter_arm()
    assert command_ack(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == \
        mavlink.MAV_RESULT_ACCEPTED
    recv(conn, "HEARTBEAT", lambda m: vehicle_heartbeat(m) and is_armed(m), 5.0, "armed")
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                               0, 0, 0, 0, 0, 0, TAKEOFF_ALT_M)
    assert command_ack(conn, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_ACCEPTED
    recv(conn, "GLOBAL_POSITION_INT",
         lambda m: abs(relative_alt_m(m) - TAKEOFF_ALT_M) < 0.25 and abs(m.vz) < 20, 20.0,
         "take-off to 5 m settled")

    yaw = recv(conn, "ATTITUDE", lambda m: True, 2.0, "ATTITUDE").yaw
    level = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]   # level, current heading
    period_wall_s = 1.0 / (30.0 * speedup)                      # 30 Hz of simulated time
    hover_sim_s = 5.0
    sent, altitudes, tilts, boot_ms = 0, [], [], []
    next_send = time.monotonic()
    deadline = time.monotonic() + hover_sim_s / speedup * 3 + 5
    while time.monotonic() < deadline and (not boot_ms or boot_ms[-1] - boot_ms[0]
                                           < hover_sim_s * 1000):
        now = time.monotonic()
        if now >= next_send:
            conn.mav.set_attitude_target_send(0, 1, 1, 0b111, level, 0, 0, 0, 0.5)
            sent += 1
            next_send += period_wall_s
        msg = conn.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE"], blocking=True,
                              timeout=max(0.0, next_send - time.monotonic()))
        if msg is None:
            continue
        if msg.get_type() == "GLOBAL_POSITION_INT":
            altitudes.append(relative_alt_m(msg))
            boot_ms.append(msg.time_boot_ms)
        else:
            tilts.append(max(abs(msg.roll), abs(msg.pitch)))
    hovered_s = (boot_ms[-1] - boot_ms[0]) / 1000 if boot_ms else 0.0
    assert hovered_s >= hover_sim_s - 0.2, f"hovered only {hovered_s:.1f} s of simulated time"
    assert sent / hovered_s >= 25.0, f"{sent} attitude targets in {hovered_s:.1f} s"
    assert max(abs(a - TAKEOFF_ALT_M) for a in altitudes) <= 0.5, (min(altitudes),
                                                                   max(altitudes))
    assert max(tilts) < math.radians(5)
    beat = recv(conn, "HEARTBEAT", vehicle_heartbeat, 3.0, "HEARTBEAT")
    assert is_armed(beat) and beat.custom_mode == GUIDED

    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    assert command_ack(conn, mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
    recv(conn, "HEARTBEAT", lambda m: vehicle_heartbeat(m) and m.custom_mode == LAND, 3.0,
         "LAND in the HEARTBEAT")
    recv(conn, "HEARTBEAT", lambda m: vehicle_heartbeat(m) and not is_armed(m), 20.0,
         "disarm on touchdown")
    landed = recv(conn, "GLOBAL_POSITION_INT", lambda m: True, 3.0, "GLOBAL_POSITION_INT")
    assert abs(relative_alt_m(landed)) < 0.3


# --- MAVProxy -----------------------------------------------------------------------------------

class Shell:
    """MAVProxy's interactive shell on pipes: send lines, wait for output (like pexpect)."""

    def __init__(self, argv: list[str], cwd: str) -> None:
        self.proc = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, start_new_session=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            self._queue.put(line)
        self._queue.put(None)

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float) -> re.Match:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                raise AssertionError(f"MAVProxy exited waiting for {pattern!r}:\n"
                                     + "".join(self.lines[-40:]))
            if match := regex.search(line):
                return match
        raise AssertionError(f"no {pattern!r} from MAVProxy within {timeout_s:g} s:\n"
                             + "".join(self.lines[-40:]))


def param_value(conn: mavutil.mavfile, name: str, tries: int = 3):
    """PARAM_VALUE of ``name`` by PARAM_REQUEST_READ, asked again when no answer came."""
    drain(conn)
    for attempt in range(tries):
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        try:
            return recv(conn, "PARAM_VALUE", lambda m: m.param_id == name, 1.5,
                        f"PARAM_VALUE {name}")
        except AssertionError:
            if attempt == tries - 1:
                raise


def test_mavproxy_headless_lists_params_and_changes_mode(ftc_sitl, tmp_path) -> None:
    if importlib.util.find_spec("MAVProxy") is None:
        pytest.skip("MAVProxy is not installed (pip install -e '.[test]')")
    sitl, observer = start_observer(ftc_sitl, speedup=2.0, streams=False)
    shell = Shell([sys.executable, "-m", "MAVProxy.mavproxy", "--master", sitl.tcp,
                   "--no-state", "--streamrate", "4"], cwd=str(tmp_path))
    try:
        shell.expect(r"Detected vehicle 1:1", 15.0)
        # MAVProxy fetches the parameters by itself on connecting: by MAVFTP first, which our
        # vehicle does not serve, then after that times out (~12 s) by PARAM_REQUEST_LIST.
        count = int(shell.expect(r"Received (\d+) parameters", 25.0).group(1))
        expected = param_value(observer, "GUID_TIMEOUT")
        assert count == expected.param_count
        shell.send("param show GUID_*")
        shell.expect(rf"GUID_TIMEOUT\s+{expected.param_value:g}(\.0+)?\b", 5.0)
        shell.send("param set GUID_TIMEOUT 4")
        deadline = time.monotonic() + 5.0
        while param_value(observer, "GUID_TIMEOUT").param_value != 4.0:
            assert time.monotonic() < deadline, "MAVProxy's param set did not reach the vehicle"
            time.sleep(0.2)

        drain(observer)
        shell.send("mode GUIDED")
        shell.expect(r"DO_SET_MODE: ACCEPTED|Mode GUIDED|GUIDED>", 5.0)
        recv(observer, "HEARTBEAT", lambda m: vehicle_heartbeat(m) and m.custom_mode == GUIDED,
             5.0, "GUIDED after MAVProxy's mode GUIDED")
        shell.send("mode STABILIZE")
        recv(observer, "HEARTBEAT", lambda m: vehicle_heartbeat(m) and m.custom_mode == 0,
             5.0, "STABILIZE after MAVProxy's mode STABILIZE")
    finally:
        kill_group(shell.proc, grace_s=1.0)   # MAVProxy takes seconds to unload its modules
        observer.close()
