"""``ftc console`` against real ArduCopter 4.7 SITL (issue 12).

``ftc console --allow-vehicle-faults --commands tcp:127.0.0.1:PORT`` (``cli.main`` in a
thread, as ``tests/integration/test_console.py`` drives it against ``ftc sitl``; its command
socket helpers are reused) connected to SERIAL0 of the session's quad; the test flies the quad
from SERIAL1 (GUIDED, arm, take-off to 1.5 m), the operator's ``inject gps1 offset 3 3 0 for
5`` must become the SIM_GPS1_GLTCH_X/Y PARAM_SETs ArduPilot 4.7 understands (degrees of
latitude / longitude, 3 m each at home) — seen as PARAM_VALUE echoes on SERIAL1, then cleared
to 0 after 5 s — and the console's companion must identify ``gps1`` (events.jsonl,
summary.json, console.jsonl). The console runs on the wall clock (``run_console``), the
autopilot at ``--speedup`` 2: the latencies below are wall seconds unless they say otherwise.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.app import cli
from companion.app.summary import DETECTIONS
from tests.integration.test_console import _ask, _command_socket, _free_port

from .conftest import SPEEDUP, land_and_disarm, take_off
from .test_flights import HOME_LAT_DEG, M_PER_DEG_LAT, _report

GLITCH = ("SIM_GPS1_GLTCH_X", "SIM_GPS1_GLTCH_Y")


def _echoed_since(sim, name: str, boot_s: float) -> list[float]:
    """The values of SERIAL1's PARAM_VALUE echoes of ``name`` from autopilot time ``boot_s``
    on (an echo of the previous test's fault reset can arrive after this test connected)."""
    with sim._lock:
        return [v for t, v in sim.echoes.get(name, []) if t >= boot_s]


def _first_echo_mono(sim, name: str, stamps: dict[str, float], stop: threading.Event) -> None:
    """Wall (monotonic) time of the first non-zero PARAM_VALUE echo of ``name`` on SERIAL1."""
    while not stop.is_set():
        with sim._lock:
            if any(v != 0.0 for _, v in sim.echoes.get(name, [])):
                stamps[name] = time.monotonic()
                return
        time.sleep(0.002)


def test_console_gps1_offset_becomes_sim_gps1_glitch_and_is_identified(quad, tmp_path: Path
                                                                       ) -> None:
    """Pass criteria: the console's reply names SIM_GPS1_GLTCH_X; SERIAL1 echoes
    SIM_GPS1_GLTCH_X = 3 m / 111 320 m per degree and SIM_GPS1_GLTCH_Y = 3 m / (111 320 m ·
    cos home latitude) (±1 %), then both 0 about 5 s later; ``gps1`` identified on B1
    (hardware) after the command, ≤ 0.5 s (wall) after the first echo; no detection before the
    command; console.jsonl records the command ok; ``quit`` exits 0 with a summary; the quad
    lands and disarms."""
    copter, sim = quad
    began = time.monotonic()
    sim.keep.update(("GLOBAL_POSITION_INT", "STATUSTEXT", "COMMAND_ACK"))
    sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000,
                                   0, 0, 0, 0, 0)
    port = _free_port()
    run = tmp_path / "run"
    codes: list[int] = []
    console = threading.Thread(target=lambda: codes.append(cli.main([
        "console", "--connect", copter.url, "--out", str(run), "--allow-vehicle-faults",
        "--commands", f"tcp:127.0.0.1:{port}"])), daemon=True)
    console.start()
    stop = threading.Event()
    try:
        client = _command_socket(port)
        with client:
            take_off(sim, 1.5)
            airborne = time.monotonic()
            deadline = time.monotonic() + 15.0
            while "phase monitor" not in (status := _ask(client, "status")):
                assert time.monotonic() < deadline, status
                time.sleep(0.2)
            stamps: dict[str, float] = {}
            watchers = [threading.Thread(target=_first_echo_mono, args=(sim, n, stamps, stop),
                                         daemon=True) for n in GLITCH]
            for w in watchers:
                w.start()
            sent = time.monotonic()
            sent_boot = sim.boot_s      # echoes before this (a late one of the previous
            reply = _ask(client, "inject gps1 offset 3 3 0 for 5")   # test's reset) don't count
            assert reply.startswith("#1 gps1 offset position 3 3 0 (vehicle) for 5 s: "
                                    "PARAM_SET SIM_GPS1_GLTCH_X="), reply
            assert sim.wait(lambda: len(stamps) == 2, 3.0), sim.echoes.keys()
            cleared = sim.wait(lambda: all(
                len(v := _echoed_since(sim, n, sent_boot)) >= 2 and v[-1] == 0.0
                for n in GLITCH), 5.0 + 3.0)
            cleared_at = time.monotonic()
            assert _ask(client, "quit") == "quitting"
        console.join(15.0)
    finally:
        stop.set()
        landed = land_and_disarm(sim)
    assert codes == [0]
    assert landed, "the quad did not land and disarm"

    lat = math.radians(HOME_LAT_DEG)
    echoes = {n: _echoed_since(sim, n, sent_boot) for n in GLITCH}
    # the first non-zero echo of each: ArduPilot may echo SIM_GPS1_GLTCH_Y's old 0 while it
    # echoes the vector SIM_GPS1_GLTCH after the X element was set (seen in CI, not alone)
    first = {n: next((v for v in echoes[n] if v != 0.0), None) for n in GLITCH}
    assert first["SIM_GPS1_GLTCH_X"] == pytest.approx(3.0 / M_PER_DEG_LAT, rel=0.01), echoes
    assert first["SIM_GPS1_GLTCH_Y"] == pytest.approx(
        3.0 / (M_PER_DEG_LAT * math.cos(lat)), rel=0.01), echoes
    assert cleared, echoes
    on_for = cleared_at - min(stamps.values())
    assert 4.5 <= on_for <= 7.0, on_for                 # "for 5": cleared by the console

    record = [json.loads(line) for line in (run / "console.jsonl").read_text().splitlines()]
    command = next(r for r in record if r["kind"] == "command"
                   and r["command"] == "inject gps1 offset 3 3 0 for 5")
    assert command["ok"] is True
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    before = [e for e in events if e["kind"] in DETECTIONS and e["t"] < command["t"]]
    identified = [e for e in events if e["kind"] == "identified" and e.get("sensor") == "gps1"
                  and e["t"] >= command["t"]]
    # the console's clock (command["t"]) ↔ wall: the command was answered ≈ when it was sent
    echo_console_t = command["t"] + (min(stamps.values()) - sent)
    latency = identified[0]["t"] - echo_console_t if identified else None
    summary = json.loads((run / "summary.json").read_text())
    _report(test="console_gps1_offset_3m", wall_s=round(time.monotonic() - began, 1),
            take_off_wall_s=round(airborne - began, 1),
            echo_after_command_wall_s=round(min(stamps.values()) - sent, 3),
            y_echo_after_x_wall_s=round(stamps[GLITCH[1]] - stamps[GLITCH[0]], 3),
            identified_after_echo_wall_s=None if latency is None else round(latency, 3),
            identified_after_echo_autopilot_s=None if latency is None
            else round(latency * SPEEDUP, 3),
            summary_identification_latency_s=summary["metrics"].get(
                "identification_latency_s"),
            false_alarms=summary["metrics"].get("false_alarms"),
            events=[(e["kind"], e.get("branch"), e.get("sensor"),
                     round(e["t"] - echo_console_t, 3)) for e in events])
    assert not before, before
    assert latency is not None and latency <= 0.5, events
    assert (identified[0]["branch"], identified[0]["fault"]) == ("B1", "hardware"), identified
    assert summary["scenario"] == "console"
