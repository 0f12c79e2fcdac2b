"""Closed-loop octorotor FTC flights in the simulator (sitl/ftc_flight.py) and the reproduce
runner (companion/app/reproduce_ftc.py), on shortened timelines to stay fast.

The four top-motor failures of ftc_hover (6, 2, 4, 8) are compressed to 3, 5.5, 8, 10.5 s
(the FDI arms itself within the first seconds: ESC liveness 1 s, model detector 2 s).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from sitl.reproduce_ftc import METRICS, SCENARIOS, reproduce_ftc
from companion.control.ftc_strategies import STRATEGIES, load_ftc_config
from companion.estimation.motor_fdi_config import load_named_motor_fdi_config
from companion.faults import Fault
from companion.model.params import load_named_vehicle
from sitl.ftc_flight import fly, load_ftc_scenario
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config

FAILURES = ((6, 3.0), (2, 5.5), (4, 8.0), (8, 10.5))


def _fly(strategy: str, faults: tuple[Fault, ...], duration_s: float):
    _, spec = load_ftc_scenario("ftc_hover")
    spec = replace(spec, faults=faults, duration_s=duration_s, window_s=(1.0, duration_s))
    return fly(load_named_vehicle("modulo_x8"), load_sensor_config(default_sensor_config_path()),
               spec, load_ftc_config(), load_named_motor_fdi_config(), strategy, seed=3)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_each_strategy_hovers_fault_free(strategy: str) -> None:
    result = _fly(strategy, (), 3.0)
    # measured (seed 3): ≤ 0.01 m on every axis; a bad sign or gain drifts by decimetres
    assert np.all(result.max_m < 0.03), result.max_m
    assert result.events == []


@pytest.mark.parametrize("strategy", [
    "stsmc", "asmca",
    # Measured: with the table's hover-exact gains active, the next undetected failure (0.6 s
    # of FDI delay) tips the vehicle over on this timeline (seed 3: crash at the 2nd failure).
    pytest.param("multiplexing", marks=pytest.mark.xfail(
        strict=True, reason="Multiplexing loses the X8 during an undetected 2nd failure")),
])
def test_each_strategy_survives_four_top_motor_failures(strategy: str) -> None:
    faults = tuple(Fault(f"motor{m}", "fail", start=t) for m, t in FAILURES)
    result = _fly(strategy, faults, 13.0)
    # Measured (seed 3, this compressed timeline): altitude error ≤ 0.02 m for all three;
    # horizontal max ≈ 0.04 m (ASMCA) to ≈ 1 m (Multiplexing: 0.6 s undetected per failure,
    # see tables.md). Bounds: airborne and not diverging.
    assert result.max_m[2] < 0.1, result.max_m
    assert np.all(result.max_m[:2] < 2.0), result.max_m
    assert -result.position[-1, 2] > 0.9
    delays = result.detection_delays_s()
    assert all(d is not None and 0.0 < d < 1.5 for d in delays.values()), delays
    if strategy == "asmca":
        return
    # After its detection every failed motor is commanded zero thrust (w = 1/l, eq 3.80/5.28
    # for STSMC; the table's zero gain for Multiplexing).
    for motor, start in FAILURES:
        after = result.t >= start + delays[motor] + 0.05
        assert np.all(result.thrust_cmd[after, motor - 1] == 0.0), motor


def test_reproduce_writes_the_contract(tmp_path) -> None:
    tables = reproduce_ftc(tmp_path, trials=1, seed=0, duration_s=2.0)
    written = json.loads((tmp_path / "tables.json").read_text())
    assert written == json.loads(json.dumps(tables))
    assert set(written) == {*SCENARIOS, "thesis"}
    for block in [written[s] for s in SCENARIOS] + [written["thesis"][s] for s in SCENARIOS]:
        assert set(block) == set(STRATEGIES)
        for metrics in block.values():
            assert set(metrics) == set(METRICS)
    assert written["thesis"]["ftc_hover"]["multiplexing"]["rms_x_m"] == 0.0621
    for name in ("tables.md", "box_ftc_hover.png", "altitude_ftc_square.png"):
        assert (tmp_path / name).stat().st_size > 0
