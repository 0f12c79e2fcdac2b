"""The mixer switch through the companion's core in lockstep (``Companion.step`` → motor guard →
recovery layer), against our simulated ArduCopter — which, like a stock ArduPilot, runs no
``ftc_mixer.lua``: the table entry is asked for and refused, nothing is sent. The script's side
on the real autopilot is tests/ardupilot/test_octa_mixer.py's."""

from __future__ import annotations

from pathlib import Path

from pymavlink import mavutil

from companion.app.scenario import load_scenario
from lab.scenario_run import run_scenario

#: hover at 3 m; top motor 2 (thesis numbering, SERVO6) fails; LAND at 10 s
SCENARIO = """
name = "x8_mixer_refused"
vehicle = "modulo_x8"
duration_s = 10.0
[takeoff]
altitude_m = 3.0
[trajectory]
kind = "hold"
[[vehicle_faults]]
target = "motor2"
kind = "fail"
start = 4.0
"""


def test_a_vehicle_without_the_script_gets_no_mixer_request(tmp_path: Path) -> None:
    """Pass: after motor 2's first ``motor_failure``, exactly one ``refused`` event (fault
    motor, action switch_mixer) names FTC_MIX_LD and motor 2, at the same run time; the
    flight's commands hold no PARAM_SET of FTC_MIX (only the start's reads of FTC_MIX /
    FTC_MIX_LD, at most max_attempts each); the run lands."""
    (tmp_path / "x8.toml").write_text(SCENARIO)
    result = run_scenario(load_scenario(tmp_path / "x8.toml"), tmp_path / "run", seed=1)
    events = result.summary["events"]
    failure = next(e for e in events if e["kind"] == "motor_failure")
    refused = [e for e in events if e["kind"] == "refused" and e.get("action") == "switch_mixer"]
    assert failure["sensor"] == "motor2"
    assert len(refused) == 1 and refused[0]["fault"] == "motor"
    assert refused[0]["t"] == failure["t"] and "FTC_MIX_LD" in refused[0]["detail"]
    assert "[2]" in refused[0]["detail"]
    assert result.summary["outcome"] == "landed"
    log = mavutil.mavlink_connection(str(tmp_path / "run" / "flight.tlog"))
    sets, reads = [], []
    while (msg := log.recv_match(type=["PARAM_SET", "PARAM_REQUEST_READ"])) is not None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
        (sets if msg.get_type() == "PARAM_SET" else reads).append(name)
    assert "FTC_MIX" not in sets
    assert 1 <= reads.count("FTC_MIX_LD") <= 5 and 1 <= reads.count("FTC_MIX") <= 5
