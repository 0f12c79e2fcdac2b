"""Motor FDI over the real ArduPilot SITL recordings vendored in tests/fixtures.
The octa-quad log's ESC telemetry says nothing (RPM 0, 0.8 A constant), so only the model-based detector can find the motor ArduPilot's SIM_ENGINE_FAIL killed: SERVO5,
our motor 8 on the Modulo-X8 map (front-left top; ArduPilot's OctaQuad motor 5). The fault
instant is the log's PARAM_VALUE echo of SIM_ENGINE_FAIL (18.0 s after the take-off command)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.app.replay import replay
from companion.estimation.motor_fdi import MotorFdi
from companion.estimation.motor_fdi_config import load_named_motor_fdi_config
from companion.link import ArduPilotLink
from companion.link.tlog import TlogReplay
from companion.model.params import load_named_vehicle
from tests import FIXTURES

OCTAQUAD = FIXTURES / "ardupilot_octaquad_motor_fail.tlog"
FAULT_FREE = ["ardupilot_quad_dual_sensors_upath", "ardupilot_quad_wind",
              "ardupilot_quad_gps1_glitch"]


def run_fdi(log: Path, vehicle_name: str) -> tuple[MotorFdi, TlogReplay, float, list[float]]:
    """Motor FDI alone over ``log`` through the live link path; also the log time − autopilot
    time offset (s) at the end and the model detector's thrust scale at each event."""
    vehicle = load_named_vehicle(vehicle_name)
    source = TlogReplay(log)
    link = ArduPilotLink(source, servo_map=vehicle.servo_map)
    fdi = MotorFdi(vehicle, load_named_motor_fdi_config())
    offset = 0.0
    scales: list[float] = []
    while (t := source.advance()) is not None:
        samples = link.poll(t)
        if samples:
            offset = t - max(s.t for s in samples)
        scales += [fdi.model.thrust_scale for _ in fdi.step(samples)]
    source.close()
    return fdi, source, offset, scales


def failure_time(source: TlogReplay) -> float:
    return min(p.t for p in source.params if p.name == "SIM_ENGINE_FAIL" and p.value != 0)


def test_octaquad_servo5_failure_is_isolated_by_the_model_detector() -> None:
    fdi, source, offset, scales = run_fdi(OCTAQUAD, "modulo_x8")
    assert [(e.motor, e.servo, e.kind, e.detector) for e in fdi.events] == [
        (8, 5, "failed", "model")]
    delay = fdi.events[0].t + offset - failure_time(source)
    # Measured 0.27 s after the PARAM_VALUE echo (61.99 s log time) by the complete-loss path
    # (configs/fdi/motor.toml fast_*; 0.78 s by the slow path alone: the residual fits motor
    # 8, ρ > 0.99, from 0.08 s on, its estimate falls below 0.2 as ArduPilot's integrators
    # raise SERVO5, then 0.2 s of persistence); tests/unit/test_motor_fdi_fast.py holds 0.35 s.
    assert 0.0 < delay < 1.2, delay
    assert not any(fdi.current.live)      # the constant 0.8 A never tracked a command
    # the companion's X8 model makes 1/1.25 of ArduPilot's octa-quad thrust per command
    assert scales == [pytest.approx(1.25, abs=0.05)]


@pytest.mark.parametrize("name", FAULT_FREE)
def test_fault_free_quad_logs_raise_no_motor_event(name: str) -> None:
    fdi, *_ = run_fdi(FIXTURES / f"{name}.tlog", "tarot650")
    assert fdi.events == [] and fdi.ignored == {}


def test_ftc_replay_writes_the_motor_failure_event(tmp_path) -> None:
    result = replay(OCTAQUAD, tmp_path, "modulo_x8")
    motor = [e for e in result.summary["events"] if e["kind"] == "motor_failure"]
    assert [(e["sensor"], e["servo"], e["state"], e["fault"], e["detector"]) for e in motor] == [
        ("motor8", 5, "failed", "motor", "model")]
    lines = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert lines == result.summary["events"]
    # on the log's clock: 0.27 s after the SIM_ENGINE_FAIL echo at 61.989 s (measured 0.267 s;
    # 0.783 s before the complete-loss path)
    latency = motor[0]["t"] - 61.989
    assert 0.0 < latency < 1.2
    # a motor_failure counts as a detection: the latency metric is at most the motor's
    assert result.summary["metrics"]["detection_latency_s"] <= round(latency, 3)
