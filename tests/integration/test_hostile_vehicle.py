"""A hostile or failing vehicle against the companion (issue 17 §1): it must never fly blind.

Each flight is a short lockstep run (DJI S500, our obs_sta law through SET_ATTITUDE_TARGET,
1 m take-off, 1 s settle) whose vehicle output is tampered with between the simulated ArduCopter
and the companion by :class:`HostileLink` — messages rewritten, dropped, or the connection reset
— from a time relative to the mission start ``t0``. Pass criteria are stated in each test; the
freshness limit of the IMUs is the default contract's 0.5 s (``configs/link/default.toml``).
"""

from __future__ import annotations

import csv
import json
import math
import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import lab.scenario_run as scenario_run
from companion.app.live import run_live
from companion.app.scenario import load_scenario
from companion.link import TransportError
from sitl.lockstep import LockstepLink

SCENARIO = """
name = "hostile"
vehicle = "dji_s500"
duration_s = {duration}
controller = "obs_sta"
[takeoff]
altitude_m = 1.0
settle_s = 1.0
[trajectory]
kind = "hold"
"""
IMU_LIMIT_S = 0.5            # default freshness limit of imu1/imu2 (50 Hz requested)
FLAG_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
#: a tamper: (mission time τ or None before t0, message) → the message to pass (possibly
#: changed) or None to drop it
Tamper = Callable[[float | None, Any], Any]


class HostileLink(LockstepLink):
    """The lockstep link with the vehicle's messages passed through ``tamper``; from
    ``reset_at_tau`` on, reads raise ConnectionResetError. Keeps every companion write and the
    run time of the last IMU message passed."""

    tamper: Tamper = staticmethod(lambda tau, msg: msg)
    reset_at_tau: float = float("inf")
    t0: float | None = None              # set by the run's observer
    instances: list["HostileLink"] = []

    def __init__(self, vehicle, channel: int = 0) -> None:
        super().__init__(vehicle, channel)
        self.written: list[tuple[float, bytes]] = []
        self.last_imu_t = -1.0
        self.last_passed: dict[str, float] = {}     # message kind → run time last passed
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._encoders: dict[tuple[int, int], mavlink.MAVLink] = {}
        type(self).instances.append(self)

    def write(self, data: bytes) -> None:
        self.written.append((self.t, bytes(data)))
        super().write(data)

    def read(self) -> bytes:
        data = super().read()
        tau = None if self.t0 is None else self.t - self.t0
        if tau is not None and tau >= self.reset_at_tau:
            raise ConnectionResetError(104, "Connection reset by peer")
        out = bytearray()
        for msg in self._parser.parse_buffer(data) or []:
            raw = bytes(msg.get_msgbuf())
            kept = type(self).tamper(tau, msg)
            if kept is None:
                continue
            if msg.get_type() in ("RAW_IMU", "SCALED_IMU2"):
                self.last_imu_t = self.t
            self.last_passed[msg.get_type()] = self.t
            out += raw if kept is msg and not getattr(msg, "_tampered", False) else (
                self._encode(kept))
        return bytes(out)

    def _encode(self, msg: Any) -> bytes:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        encoder = self._encoders.setdefault(key, mavlink.MAVLink(None, *key))
        return bytes(msg.pack(encoder, force_mavlink1=False))


def changed(msg: Any, **fields: Any) -> Any:
    """``msg`` with ``fields`` replaced (re-encoded by the link)."""
    for name, value in fields.items():
        setattr(msg, name, value)
    msg._tampered = True
    return msg


def sent(link: HostileLink) -> list[tuple[float, str]]:
    """(time, kind) of what the companion wrote: message type, ``command <id>`` for
    COMMAND_LONG."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = []
    for t, data in link.written:
        for msg in parser.parse_buffer(data) or []:
            kind = msg.get_type()
            out.append((t, f"command {msg.command}" if kind == "COMMAND_LONG" else kind))
    return out


SET_MODE = f"command {mavlink.MAV_CMD_DO_SET_MODE}"
ARM = f"command {mavlink.MAV_CMD_COMPONENT_ARM_DISARM}"


def fly(tmp_path: Path, tamper: Tamper, *, duration: float = 6.0,
        reset_at_tau: float = float("inf"), takeoff_timeout_s: float | None = None,
        watch: Callable[[Any], None] | None = None):
    """One hostile flight: (RunResult, the link); ``watch(session)`` after every tick."""
    path = tmp_path / "hostile.toml"
    path.write_text(SCENARIO.format(duration=duration))

    class Link(HostileLink):
        pass

    Link.tamper = staticmethod(tamper)
    Link.reset_at_tau = reset_at_tau
    Link.instances = []

    def observer(session, _world) -> None:
        Link.t0 = session.core.t0
        if watch is not None:
            watch(session)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(scenario_run, "LockstepLink", Link)
        if takeoff_timeout_s is not None:
            patch.setattr(scenario_run, "TAKEOFF_TIMEOUT_S", takeoff_timeout_s)
        result = scenario_run.run_scenario(load_scenario(path), tmp_path / "run", 1,
                                           observer=observer)
    return result, Link.instances[0]


def events(result, kind: str) -> list[dict]:
    return [e for e in result.summary["events"] if e["kind"] == kind]


def assert_ended(result, outcome: str) -> None:
    """The run ended with ``outcome``, its summary.json written, and failed (exit 1)."""
    summary = json.loads((result.run_dir / "summary.json").read_text())
    assert summary["outcome"] == outcome, summary["checks"]
    assert not result.passed
    assert any(c["check"] == "outcome landed" and not c["passed"] for c in result.checks)


@pytest.mark.parametrize(("dropped", "named"), [("SCALED_IMU2", "imu2"),
                                              ("LOCAL_POSITION_NED", "LOCAL_POSITION_NED")])
def test_a_missing_input_on_the_ground_keeps_the_vehicle_disarmed(tmp_path: Path, dropped: str,
                                                                  named: str) -> None:
    # Pass: ``dropped`` never arrives (every other message does); the companion reaches ARM but
    # never sends an arm command; the run fails its "mission started" check, whose detail
    # names ``named``. (Without LOCAL_POSITION_NED the take-off point is unknown: the companion
    # used to arm and fly the trajectory about the EKF origin.)
    result, link = fly(tmp_path, lambda tau, msg: None if msg.get_type() == dropped else msg,
                       takeoff_timeout_s=12.0)
    assert ARM not in [kind for _, kind in sent(link)]
    assert not result.passed and result.summary["mission_start_s"] is None
    (started,) = [c for c in result.checks if c["check"] == "mission started"]
    assert not started["passed"] and named in started["detail"], started


# ----------------------------------------------------------------------------- flying blind

FUTURE_TAU, BLIND_TAU = 1.0, 3.0


@pytest.fixture(scope="module")
def future_then_blind(tmp_path_factory) -> Iterator:
    """One RAW_IMU and one SCALED_IMU2 stamped 1000 s in the future at τ = 1 s, normal data
    after; from τ = 3 s no IMU message at all (HEARTBEAT and the rest go on)."""
    stamped: set[str] = set()

    def tamper(tau, msg):
        kind = msg.get_type()
        if tau is None or kind not in ("RAW_IMU", "SCALED_IMU2"):
            return msg
        if tau >= BLIND_TAU:
            return None
        if tau >= FUTURE_TAU and kind not in stamped:
            stamped.add(kind)
            return (changed(msg, time_usec=msg.time_usec + 1_000_000_000) if kind == "RAW_IMU"
                    else changed(msg, time_boot_ms=msg.time_boot_ms + 1_000_000))
        return msg

    yield fly(tmp_path_factory.mktemp("blind"), tamper, duration=8.0)


def test_a_far_future_stamp_is_rejected_once_and_poisons_nothing(future_then_blind) -> None:
    # Pass: each of imu1, imu2, mag1, mag2 has exactly one "clock" rejection and no
    # "backwards" one; no fallback before the IMUs stop; perception keeps producing cycles
    # (≥ 0.9 × 50 Hz × 2 s of mission rows between the stamp and the cut).
    result, _ = future_then_blind
    rejected = result.summary["link"]["rejected"]
    for stream in ("imu1", "imu2", "mag1", "mag2"):
        assert rejected[stream].get("clock") == 1, rejected
        assert "backwards" not in rejected[stream], rejected
    t0 = result.summary["mission_start_s"]
    assert all(e["t"] >= t0 + BLIND_TAU for e in events(result, "fallback"))
    with (result.run_dir / "timeseries.csv").open() as f:
        rows = [float(r["t"]) for r in csv.DictReader(f)]
    between = [t for t in rows if t0 + FUTURE_TAU < t < t0 + BLIND_TAU]
    assert len(between) >= 0.9 * 50 * (BLIND_TAU - FUTURE_TAU), len(between)


def test_imus_stopping_mid_mission_is_a_fallback_within_half_a_second(future_then_blind) -> None:
    # Pass: one fallback event within 0.5 s after the freshness deadline (last IMU message +
    # 0.5 s), naming as its sensor an IMU whose message stopped, and in its detail exactly the
    # IMU and compass streams then past their limit (RAW_IMU carries imu1 + mag1, SCALED_IMU2
    # imu2 + mag2; the two stop in the same read but may have been sent a step apart); no
    # SET_ATTITUDE_TARGET after it and a mode command; the run fails with outcome "fallback"
    # (ftc scenario exits 1).
    result, link = future_then_blind
    (fallback,) = events(result, "fallback")
    deadline = link.last_imu_t + IMU_LIMIT_S
    assert deadline <= fallback["t"] <= deadline + 0.5, (fallback, deadline)
    carried = (("RAW_IMU", ("imu1", "mag1")), ("SCALED_IMU2", ("imu2", "mag2")))
    silent = {kind: fallback["t"] - link.last_passed[kind] for kind, _ in carried}
    stale = {s for kind, streams in carried if silent[kind] > IMU_LIMIT_S + 1e-6 for s in streams}
    fresh = {s for kind, streams in carried if silent[kind] < IMU_LIMIT_S - 1e-6 for s in streams}
    named = {s for s in ("imu1", "imu2", "mag1", "mag2") if f"{s}: " in fallback["detail"]}
    assert stale and fallback["sensor"] in stale & {"imu1", "imu2"}, (fallback, silent)
    assert stale <= named and not named & fresh, (fallback, silent)
    messages = sent(link)
    assert not [t for t, k in messages if k == "SET_ATTITUDE_TARGET" and t > fallback["t"]]
    assert [t for t, k in messages if k == SET_MODE and t >= fallback["t"]]
    assert_ended(result, "fallback")


def test_extreme_values_all_rejected_are_a_fallback(tmp_path) -> None:
    # From τ = 1 s every IMU reads 32 g, every GPS latitude 91°, every rangefinder 650 m: all
    # rejected as out of range. Pass: one fallback naming a tampered stream within 0.5 s after
    # the first deadline (the last valid sample, at most τ = 1 s, + 0.5 s: IMUs, compasses and
    # rangefinders), range rejections counted for each stream, no SET_ATTITUDE_TARGET after
    # it, outcome "fallback".
    def tamper(tau, msg):
        if tau is None or tau < 1.0:
            return msg
        kind = msg.get_type()
        if kind in ("RAW_IMU", "SCALED_IMU2"):
            return changed(msg, xacc=32_000)
        if kind in ("GPS_RAW_INT", "GPS2_RAW"):
            return changed(msg, lat=910_000_000)
        if kind == "DISTANCE_SENSOR":
            return changed(msg, current_distance=65_000)
        return msg

    result, link = fly(tmp_path, tamper, duration=5.0)
    (fallback,) = events(result, "fallback")
    t0 = result.summary["mission_start_s"]
    assert t0 + 1.0 + IMU_LIMIT_S - 0.1 < fallback["t"] <= t0 + 1.0 + IMU_LIMIT_S + 0.5
    assert fallback["sensor"] in ("imu1", "imu2", "lidar1", "lidar2"), fallback
    assert "stale input" in fallback["detail"], fallback
    rejected = result.summary["link"]["rejected"]
    for stream in ("imu1", "imu2", "gps1", "gps2", "lidar1", "lidar2"):
        assert rejected[stream].get("range", 0) > 0, rejected
    assert not [t for t, k in sent(link) if k == "SET_ATTITUDE_TARGET" and t > fallback["t"]]
    assert_ended(result, "fallback")


# ----------------------------------------------------------------------------- bad origin

def test_an_origin_out_of_range_is_refused_and_the_companion_never_arms(tmp_path) -> None:
    # Every HOME_POSITION / GPS_GLOBAL_ORIGIN says latitude 214°. Pass: never used (no
    # mission, no ARM command, the vehicle never armed), counted under link.rejected.origin,
    # and the failed "mission started" check says why (the latitude, the origin awaited).
    def tamper(tau, msg):
        if msg.get_type() in ("HOME_POSITION", "GPS_GLOBAL_ORIGIN"):
            return changed(msg, latitude=2_140_000_000)
        return msg

    result, link = fly(tmp_path, tamper, takeoff_timeout_s=12.0)
    summary = result.summary
    assert summary["mission_start_s"] is None
    assert not [k for _, k in sent(link) if k == ARM]
    assert not link.vehicle.copter.armed
    assert summary["link"]["rejected"]["origin"]["range"] >= 1
    (started,) = [c for c in result.checks if c["check"] == "mission started"]
    assert "latitude 214°" in started["detail"] and "NED origin" in started["detail"], started
    assert not result.passed


def test_compass_declination_is_read_once_ardupilot_has_set_it(tmp_path) -> None:
    # ArduPilot (COMPASS_AUTODEC 1) answers COMPASS_DEC 0.0 until its first GPS position, then
    # the declination where it is, and sets its EKF origin after that (real ArduCopter 4.7
    # SITL: 0.0 at boot, 0.2234 rad 5 s later, EKF origin at 9.5 s). The vehicle here does the
    # same on the link's clock: COMPASS_DEC 0.0 before 1 s, its own 0.3 rad after; no
    # GPS_GLOBAL_ORIGIN before 2 s. Pass: the perception starts with 0.3 rad (asked at boot, it
    # took 0.0: a heading off by the whole declination), and the flight lands.
    declination, clock = {}, {"t": 0.0}

    def tamper(tau, msg):
        kind, now = msg.get_type(), clock["t"]
        if kind == "GPS_GLOBAL_ORIGIN" and now < 2.0:
            return None
        if kind == "PARAM_VALUE" and msg.param_id.rstrip("\x00") == "COMPASS_DEC":
            return changed(msg, param_value=0.3 if now >= 1.0 else 0.0)
        return msg

    def watch(session) -> None:
        clock["t"] = session.t                       # the run clock of the latest tick
        if session.core.perception is not None and not declination:
            declination["rad"] = session.core.perception.declination_rad

    result, link = fly(tmp_path, tamper, watch=watch)
    assert declination["rad"] == pytest.approx(0.3, abs=1e-6), declination
    assert result.summary["outcome"] == "landed"


@pytest.mark.parametrize("hostile", [float("nan"), 1e30, -4.0], ids=["nan", "1e30", "-4rad"])
def test_a_hostile_compass_declination_is_refused_and_never_used(tmp_path, hostile) -> None:
    # Every PARAM_VALUE COMPASS_DEC says ``hostile`` (non-finite, or beyond ±π rad). Pass: it
    # is not used — the perception starts with the run's own declination (the constructor's,
    # the simulated site's) after the core's param_wait_s, its heading finite —, exactly one
    # ``refused`` event naming COMPASS_DEC and the value, counted once under
    # link.params_refused, and the flight lands. (Before: the value went straight into the
    # compass heading, NaN or 1e30 rad.)
    declination = {}

    def tamper(tau, msg):
        if msg.get_type() == "PARAM_VALUE" and msg.param_id.rstrip("\x00") == "COMPASS_DEC":
            return changed(msg, param_value=hostile)
        return msg

    def watch(session) -> None:
        if session.core.perception is not None and not declination:
            declination["rad"] = session.core.perception.declination_rad
            declination["own"] = session.core.declination_rad

    result, _ = fly(tmp_path, tamper, watch=watch)
    assert math.isfinite(declination["rad"]) and abs(declination["rad"]) <= math.pi
    assert declination["rad"] == declination["own"]
    refused = events(result, "refused")
    assert [e["parameter"] for e in refused] == ["COMPASS_DEC"], refused
    assert f"{hostile:g}" in refused[0]["detail"]
    assert result.summary["link"]["params_refused"] == {"COMPASS_DEC": 1}
    assert result.summary["outcome"] == "landed"


def test_a_hostile_guid_options_is_refused_and_the_companion_never_arms(tmp_path) -> None:
    # obs_sta needs GUID_OPTIONS bit 3; every PARAM_VALUE GUID_OPTIONS says NaN. Pass: no
    # PARAM_SET of it is ever sent (nothing derived from NaN), no ARM, one ``refused`` event
    # naming GUID_OPTIONS, the mission never started. (Before: int(NaN) raised in the core.)
    def tamper(tau, msg):
        if msg.get_type() == "PARAM_VALUE" and msg.param_id.rstrip("\x00") == "GUID_OPTIONS":
            return changed(msg, param_value=float("nan"))
        return msg

    result, link = fly(tmp_path, tamper, takeoff_timeout_s=12.0)
    kinds = [k for _, k in sent(link)]
    assert "PARAM_SET" not in kinds and ARM not in kinds
    refused = events(result, "refused")
    assert [e["parameter"] for e in refused] == ["GUID_OPTIONS"], refused
    assert result.summary["mission_start_s"] is None and not result.passed


# ----------------------------------------------------------------------------- taken away

@pytest.mark.parametrize(("kind", "tamper"), [
    ("vehicle_disarmed", lambda msg: changed(msg, base_mode=msg.base_mode & ~FLAG_ARMED)),
    ("pilot_takeover", lambda msg: changed(msg, custom_mode=5)),        # LOITER
])
def test_disarm_or_mode_change_in_flight_ends_the_run(tmp_path, kind, tamper) -> None:
    # From τ = 1 s the vehicle's HEARTBEAT says disarmed / LOITER. Pass: the event within the
    # HEARTBEAT's period (1 s) + 0.1 s, no SET_ATTITUDE_TARGET after it, the run over within
    # 0.1 s of it with summary.json written, outcome the event's kind.
    def hostile(tau, msg):
        if tau is not None and tau >= 1.0 and msg.get_type() == "HEARTBEAT":
            return tamper(msg)
        return msg

    result, link = fly(tmp_path, hostile)
    (event,) = events(result, kind)
    t0 = result.summary["mission_start_s"]
    assert t0 + 1.0 <= event["t"] <= t0 + 2.1, event
    assert not [t for t, k in sent(link) if k == "SET_ATTITUDE_TARGET" and t > event["t"]]
    assert result.summary["duration_s"] - event["t"] < 0.1
    assert_ended(result, kind)


# ----------------------------------------------------------------------------- link reset

def test_a_reset_connection_is_a_lost_link(tmp_path) -> None:
    # From τ = 1 s the connection is reset (reads raise ConnectionResetError). Pass: no
    # traceback, a link_lost event naming the reset at once (within 0.01 s), one fallback mode
    # command attempted, the run over at once with summary.json, outcome "link_lost".
    result, link = fly(tmp_path, lambda tau, msg: msg, reset_at_tau=1.0)
    (lost,) = events(result, "link_lost")
    t0 = result.summary["mission_start_s"]
    assert t0 + 1.0 <= lost["t"] <= t0 + 1.01 and "ConnectionResetError" in lost["detail"]
    assert [t for t, k in sent(link) if k == SET_MODE and t >= lost["t"]]
    assert result.summary["duration_s"] - lost["t"] < 0.01
    assert "ConnectionResetError" in result.summary["link"]["closed"]
    assert_ended(result, "link_lost")


def test_ftc_run_to_a_closed_port_leaves_no_run_directory(tmp_path) -> None:
    # Pass: TransportError (a ValueError: ftc run exits 2) and no run directory at all.
    with socket.socket() as probe:                 # a loopback port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    path = tmp_path / "hostile.toml"
    path.write_text(SCENARIO.format(duration=2.0))
    with pytest.raises(TransportError, match="cannot be opened"):
        run_live(f"tcp:127.0.0.1:{port}", load_scenario(path), tmp_path / "run")
    assert not (tmp_path / "run").exists()
