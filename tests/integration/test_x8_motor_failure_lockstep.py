"""The companion's core (``Companion.step``) in lockstep over MAVLink with the simulated
Modulo-X8 (``ftc scenario``'s path, ArduCopter's own position controller and mixer): the motor
FDI's effectiveness reaches the perception's dynamic model, and the thesis's top motors fail in
sequence."""

from __future__ import annotations

from pathlib import Path

from companion.app.scenario import load_scenario
from lab.scenario_run import run_scenario

#: hover at 3 m; top motors 2 then 4 (thesis numbering) fail 8 s apart; LAND at 20 s
SCENARIO = """
name = "x8_top_motors_2_4"
vehicle = "modulo_x8"
duration_s = 20.0
[takeoff]
altitude_m = 3.0
[trajectory]
kind = "hold"
[[vehicle_faults]]
target = "motor2"
kind = "fail"
start = 4.0
[[vehicle_faults]]
target = "motor4"
kind = "fail"
start = 12.0
"""
FAULT_STARTS_S = (4.0, 12.0)     # scenario time of each failure, as in SCENARIO


def test_top_motor_sequence_names_no_healthy_motor_and_the_dm_stops_resetting(
        tmp_path: Path) -> None:
    """Pass: the run lands; the ``motor_failure`` events name motors 2 then 4 only (each by
    the current and the model detector), 0 wrong identifications, 0 false alarms; no
    ``dm_reset`` from a motor's first identification to the next failure (or the end).
    Measured (seed 1): motor 2 at 0.90 s (current) / 1.30 s (model), motor 4 at 0.90 / 1.22 s;
    4 DM resets in all, 2 per failure, each before its identification; a DM blind to the
    effectiveness (as before): 35, 31 of them after an identification. Motor 6 third is not
    flown: a mixer that knows nothing of the failures (B⁺, commands raised until the working
    motors balance) then needs 5.45 N of motor 3 (f_max 5 N), and the X8 falls (measured in
    lockstep: on the ground ≈ 2.6 s after motor 6 failed, motor 6 identified first, no
    healthy motor named)."""
    (tmp_path / "x8.toml").write_text(SCENARIO)
    result = run_scenario(load_scenario(tmp_path / "x8.toml"), tmp_path / "run", seed=1)
    summary = result.summary
    events = summary["events"]
    starts = [summary["mission_start_s"] + s for s in FAULT_STARTS_S]
    named = [(e["t"], e["sensor"], e["detector"]) for e in events if e["kind"] == "motor_failure"]
    assert sorted((sensor, detector) for _, sensor, detector in named) == [
        ("motor2", "current"), ("motor2", "model"), ("motor4", "current"), ("motor4", "model")]
    first = [min(t for t, sensor, _ in named if sensor == m) for m in ("motor2", "motor4")]
    assert starts[0] < first[0] < starts[1] < first[1]
    print("MEASURED latencies_s", [(s, d, round(t - start, 3)) for (t, s, d) in named
                                   for start in starts if start < t < start + 8.0])
    ends = starts[1:] + [float("inf")]
    resets = [e["t"] for e in events if e["kind"] == "dm_reset"]
    print("MEASURED dm_resets", len(resets))
    assert [t for t in resets if any(f < t < end for f, end in zip(first, ends))] == []
    assert summary["metrics"]["wrong_identifications"] == 0
    assert summary["metrics"]["false_alarms"] == 0
    assert result.passed and summary["outcome"] == "landed"
