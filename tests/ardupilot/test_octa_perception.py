"""The perception and the model-based motor FDI through two motor failures of real ArduCopter 4.7
SITL's octa-quad (``conftest.py``'s ``octa_quad``: ``--model octa-quad``, FRAME_CLASS 4 /
FRAME_TYPE 1, our ``modulo_x8``), flown by ``run_live`` on the autopilot's clock.

The scenario's ``[[vehicle_faults]]`` reach ArduPilot as PARAM_SETs (``allow_vehicle_faults``):
``motor8`` then ``motor2`` ``fail`` are SIM_ENGINE_MUL 0 with SIM_ENGINE_FAIL 16 (SERVO5) then
48 (+ SERVO6), one layer of the octa-quad, which ArduPilot's own mixer holds."""

from __future__ import annotations

import json
from pathlib import Path

from collections.abc import Iterator

import pytest

from companion.app.live import run_live
from companion.app.scenario import load_scenario

from .conftest import LINK_FILTERS, OCTA_SPEEDUP, ArduCopter, SimParams, _on_the_ground

#: hover at 2 m; motors 8 (SERVO5) and 2 (SERVO6) fail 8 s apart; LAND at 16 s
SCENARIO = """
name = "ap_x8_servo5_servo6"
vehicle = "modulo_x8"
duration_s = 16.0
[takeoff]
altitude_m = 2.0
settle_s = 1.0
[trajectory]
kind = "hold"
[[vehicle_faults]]
target = "motor8"
kind = "fail"
start = 2.0
[[vehicle_faults]]
target = "motor2"
kind = "fail"
start = 10.0
"""
FAULT_STARTS_S = (2.0, 10.0)      # scenario time of each failure, as in SCENARIO


@pytest.fixture
def octa_quad(octa_holder: list[ArduCopter]) -> Iterator[tuple[ArduCopter, SimParams]]:
    """conftest's ``octa_quad`` at :data:`OCTA_SPEEDUP` (2): at 4x the second failure was
    named 4.1 s late."""
    yield from _on_the_ground(octa_holder, "octa-quad", speedup=OCTA_SPEEDUP)


@pytest.mark.slow     # its own octa-quad boot; the DM-reset property is held in the main
# suite on real logs (tests/integration/test_octaquad_motor_failures_replay.py)
def test_two_failures_named_and_the_dm_follows(octa_quad, tmp_path: Path) -> None:
    """Pass: the ``motor_failure`` events name motor 8 (SERVO5) then motor 2 (SERVO6), each
    within 1.5 s of its fault's scheduled start, and no other motor; 0 wrong identifications,
    0 false alarms; no ``dm_reset`` from a motor's identification to the next failure or the
    end; landed. The latencies and DM resets are printed (``MEASURED``)."""
    copter, _ = octa_quad
    (tmp_path / "x8.toml").write_text(SCENARIO)
    result = run_live(copter.url, load_scenario(tmp_path / "x8.toml"), tmp_path / "run",
                      allow_vehicle_faults=True, max_duration_s=120.0,
                      link_filters=LINK_FILTERS)
    summary = result.summary
    events = summary["events"]
    starts = [summary["mission_start_s"] + s for s in FAULT_STARTS_S]
    named = [e for e in events if e["kind"] == "motor_failure"]
    resets = [e["t"] for e in events if e["kind"] == "dm_reset"]
    ends = starts[1:] + [float("inf")]
    late = [t for t in resets if any(e["t"] < t < end for e, end in zip(named, ends))]
    print("MEASURED " + json.dumps({
        "test": "octa_servo5_servo6", "outcome": summary["outcome"],
        "latencies_s": [round(e["t"] - s, 3) for e, s in zip(named, starts)],
        "failures": [(e["sensor"], e["servo"], e["detail"]) for e in named],
        "dm_resets": len(resets), "dm_resets_after_identification": len(late)}))
    assert [(e["sensor"], e["servo"]) for e in named] == [("motor8", 5), ("motor2", 6)], named
    assert all(0.0 < e["t"] - s < 1.5 for e, s in zip(named, starts)), (named, starts)
    assert late == []
    assert summary["metrics"]["wrong_identifications"] == 0
    assert summary["metrics"]["false_alarms"] == 0
    assert summary["outcome"] == "landed"
