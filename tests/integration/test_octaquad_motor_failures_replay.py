"""Motor failures on real ArduPilot SITL data (the octa-quad recordings of tests/fixtures): the
model-based detector names every failed motor of a whole layer lost motor by motor, and the
perception's dynamic model, told which motors failed, stops resetting once each is identified.

``ardupilot_octaquad_layer_fail.tlog``: hover at 3 m, SIM_ENGINE_FAIL SERVO5, 6, 7, 8 one every
8 s (our motors 8, 2, 4, 6 by ``configs/vehicles/modulo_x8.toml`` servo_channels), ArduPilot
holds it; ``ardupilot_octaquad_motor_fail.tlog``: SERVO5 alone. Failure instants are the logs'
PARAM_VALUE echoes of SIM_ENGINE_FAIL (log time, s)."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.app.replay import replay
from companion.link.tlog import TlogReplay
from companion.model.params import load_named_vehicle
from tests import FIXTURES
from tests.integration.test_motor_fdi_replay import run_fdi

LAYER = FIXTURES / "ardupilot_octaquad_layer_fail.tlog"
SINGLE = FIXTURES / "ardupilot_octaquad_motor_fail.tlog"
X8 = load_named_vehicle("modulo_x8")


def failures(source: TlogReplay) -> list[tuple[float, int]]:
    """(log time s, SERVO n) of each output newly set in a SIM_ENGINE_FAIL echo."""
    out, mask = [], 0
    for echo in sorted(source.params, key=lambda p: p.t):
        if echo.name == "SIM_ENGINE_FAIL":
            new = int(echo.value) & ~mask
            out += [(echo.t, bit + 1) for bit in range(32) if new >> bit & 1]
            mask = int(echo.value)
    return out


def test_each_motor_of_a_lost_layer_is_named_once_within_1_2_s() -> None:
    """Pass: exactly four events, ``failed`` by the model detector, naming SERVO5, 6, 7, 8 as
    our motors 8, 2, 4, 6 in that order, each 0–1.2 s after its own SIM_ENGINE_FAIL echo and
    before the next; no healthy motor named. Measured 0.81, 0.75, 0.79, 0.76 s; the level
    signature (the suspect's command above the median) missed SERVO7 and SERVO8: with SERVO5
    and 6 dead, ArduPilot left SERVO7 at the median command when it failed."""
    fdi, source, offset, _ = run_fdi(LAYER, "modulo_x8")
    injected = failures(source)
    assert [servo for _, servo in injected] == [5, 6, 7, 8]
    named = [(e.motor, e.servo, e.kind, e.detector) for e in fdi.events]
    assert named == [(X8.servo_map.channels.index(s) + 1, s, "failed", "model")
                     for _, s in injected] == [(8, 5, "failed", "model"), (2, 6, "failed", "model"),
                                               (4, 7, "failed", "model"), (6, 8, "failed", "model")]
    latencies = [e.t + offset - t for e, (t, _) in zip(fdi.events, injected)]
    print("MEASURED latencies_s", [round(d, 3) for d in latencies])
    assert all(0.0 < d < 1.2 for d in latencies), latencies


@pytest.mark.parametrize(("log", "motors"), [(SINGLE, 1), (LAYER, 4)])
def test_no_dm_reset_once_the_failed_motor_is_identified(tmp_path: Path, log: Path,
                                                         motors: int) -> None:
    """``ftc replay``: after each ``motor_failure`` event, no ``dm_reset`` until the next
    failure's echo (the DM may disagree between a failure and its identification: measured 2
    resets each, 0.4–0.8 s after the echo, with the 0.8 s detection; none since the
    complete-loss path names the motor in 0.18–0.27 s); every motor named, none wrongly, no false alarm.
    A DM blind to the effectiveness (as before): 110 resets in all, 108 after the
    identification, in the single log; 64, 56 after, in the layer log."""
    summary = replay(log, tmp_path, "modulo_x8").summary
    source = TlogReplay(log)
    while source.advance() is not None:
        pass
    ends = [t for t, _ in failures(source)][1:] + [float("inf")]
    events = summary["events"]
    detected = [e["t"] for e in events if e["kind"] == "motor_failure"]
    assert len(detected) == motors
    late = [e["t"] for e in events if e["kind"] == "dm_reset"
            and any(found < e["t"] < end for found, end in zip(detected, ends))]
    print("MEASURED dm_resets", sum(e["kind"] == "dm_reset" for e in events), "after", len(late))
    assert late == []
    assert summary["metrics"]["wrong_identifications"] == 0
    assert summary["metrics"]["false_alarms"] == 0
