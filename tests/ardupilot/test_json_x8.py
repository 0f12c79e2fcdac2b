"""Real ArduPilot flying OUR coaxial X8 physics, the companion watching its motors.

``arducopter --model JSON`` takes its physics from ``python -m sitl.json_backend --vehicle
modulo_x8`` (our X8: coaxial pairs, per-motor effectiveness faults; ArduPilot's stock OctaQuad X
mixer, FRAME_CLASS 4 / FRAME_TYPE 1, SERVOs mapped to our motors by ``[ardupilot]
servo_channels``). The backend injects each scenario's ``[[vehicle_faults]]`` on its own
scenario clock (take-off reached + settle, ``sitl.json_backend.ScenarioClock``) and logs that
clock's origin in world time; ArduPilot's boot clock is the physics' clock (the JSON interface
advances ArduPilot's time by the backend's timestamps), so a fault's onset in boot seconds is
that origin + the fault's start. The companion (``run_live``) flies the same scenario without
its vehicle faults (nothing to inject: the physics does it) and must name the motors.

One ArduPilot + backend pair per flight (the backend's scenario clock starts once per
ArduPilot run). Truth is SIMSTATE (the backend's own state, as ArduPilot received it).
Numbers measured are printed as ``MEASURED`` lines and kept in ``README.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.app.live import run_live
from companion.app.scenario import load_scenario
from companion.control.ardupilot_mixer import headroom_hover, vehicle_table, write_files
from companion.estimation.motor_fdi_config import load_named_motor_fdi_config
from companion.faults.vocabulary import motor_index
from companion.model.params import load_named_vehicle
from sitl.json_backend import motor_parm

from .conftest import HERE, LINK_FILTERS, SHARED, SPEEDUP, ArduCopter, Mission, SimParams
from .test_recovery import _tracking

SCENARIOS = HERE / "scenarios"
ROOT = HERE.parent.parent
#: the backend's log line giving its scenario clock's origin (sitl/json_backend.py)
ORIGIN = re.compile(r"scenario t = 0 at ([0-9.]+) s")
#: the motor FDI's configuration (configs/fdi/motor.toml) the partial bound derives from
FDI = load_named_motor_fdi_config()
#: a partial loss is named at most this long after its onset (s, boot clock): its persistence
#: + three time constants of the wrench residual's low-pass (95 % settled) + 0.2 s of
#: SERVO_OUTPUT_RAW / IMU telemetry and link
PARTIAL_LIMIT_S = FDI.decision.partial_persist_s + 3 * FDI.model.residual_time_constant_s + 0.2
#: the top motors fail this far apart (s, x8_json_top_layer.toml): each must be named before
#: the next fails, or the FDI would see two new faults at once. The model detector needs
#: ArduPilot's rate loop to re-distribute the commands (its divergence signature), so it is
#: slower than its failed_persist_s (0.2 s) suggests: measured 1.2-1.3 s.
FAILURE_SPACING_S = 3.0
#: horizontal |truth − reference| over the mission, m: the tier's tracking limit
#: (test_recovery.TRACKING_LIMIT_M)
TRACKING_LIMIT_M = 0.5


@dataclasses.dataclass
class JsonX8:
    """One ``arducopter --model JSON`` with its physics backend and a SERIAL1 connection."""

    copter: ArduCopter
    backend: subprocess.Popen
    backend_log: Path
    sim: SimParams

    def origin_s(self) -> float | None:
        """The backend's scenario t = 0 in world (= ArduPilot boot) seconds, once logged."""
        found = ORIGIN.search(self.backend_log.read_text())
        return None if found is None else float(found.group(1))


@pytest.fixture
def json_x8(request, tmp_path: Path) -> Iterator[JsonX8]:
    """ArduPilot on our X8 physics with the test's (scenario, mixer) (``request.param``; mixer
    ``"stock"``: ArduPilot's OCTAQUAD X, ``"ftc"``: ``ftc ardupilot-script``'s ftc_mixer.lua and
    ftc_mixer.parm), killed after."""
    assert SHARED is not None
    name, mixer = request.param
    scenario = SCENARIOS / f"{name}.toml"
    octa = tmp_path / "octaquad.parm"
    octa.write_text("FRAME_CLASS 4\nFRAME_TYPE 1\n")
    vehicle = load_named_vehicle("modulo_x8")
    motors = tmp_path / "motors.parm"               # ArduPilot's thrust curve = our rotor's
    motors.write_text(motor_parm(vehicle))
    defaults = [SHARED / "default_params" / "copter-octaquad.parm", octa, motors]
    scripts = None
    if mixer == "ftc":
        table = vehicle_table(vehicle)
        assert table is not None
        script, parm = write_files(vehicle, table, tmp_path / "mixer")
        defaults.append(parm)
        scripts = script.parent
    log_path = tmp_path / "backend.log"
    started: list[subprocess.Popen] = []

    def start_backend(instance: int) -> None:
        with log_path.open("w") as log:
            started.append(subprocess.Popen(
                [sys.executable, "-m", "sitl.json_backend", "--vehicle", "modulo_x8",
                 "--instance", str(instance), "--scenario", str(scenario)],
                cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        deadline = time.monotonic() + 20.0
        while "on udp" not in log_path.read_text():          # listening (its first log line)
            if started[0].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"json backend did not start: {log_path.read_text()}")
            time.sleep(0.1)

    copter = None
    try:
        copter = ArduCopter(model="JSON:127.0.0.1", speedup=SPEEDUP,
                            extra_defaults=tuple(defaults), before_boot=start_backend,
                            scripts=scripts)
        sim = SimParams(copter.serial1_url, alive=lambda: copter.alive)
        try:
            yield JsonX8(copter, started[0], log_path, sim)
        finally:
            sim.close()
    finally:
        if copter is not None:
            copter.kill()
        for proc in started:
            proc.kill()
            proc.wait(10)


def _fly(rig: JsonX8, name: str, out: Path):
    """The companion flies ``name`` without its vehicle faults; (result, the scenario's faults
    with their onset in boot seconds, mission clock, wall seconds)."""
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    faults = scenario.vehicle_faults
    flown = dataclasses.replace(scenario, vehicle_faults=(), checks=dataclasses.replace(
        scenario.checks, max_wrong_identifications=10_000))   # judged here, against `faults`
    clock = Mission(rig.sim)
    began = time.monotonic()
    result = run_live(rig.copter.url, flown, out, status=clock.status, max_duration_s=150.0,
                      link_filters=LINK_FILTERS)
    wall = time.monotonic() - began
    origin = rig.origin_s()
    assert origin is not None, rig.backend_log.read_text()
    return result, [(motor_index(f.target), origin + f.start, f) for f in faults], clock, wall


def _motor_events(out: Path) -> list[dict]:
    return [e for e in (json.loads(line) for line in (out / "events.jsonl").open())
            if e["kind"] == "motor_failure"]


def _named(event: dict) -> int:
    """Our motor number (1-based) a ``motor_failure`` event names."""
    return motor_index(event["sensor"]) + 1


def _judge(events: list[dict], faults) -> tuple[dict[int, float | None], list[dict]]:
    """Per failed motor (1-based), the first naming's latency after its onset (boot s, None if
    never named); and the namings of a motor that had not failed at that time (wrong)."""
    latency: dict[int, float | None] = {index + 1: None for index, _, _ in faults}
    wrong = []
    for event in events:
        motor, t = _named(event), event["sample_t"]
        onsets = [onset for index, onset, _ in faults if index + 1 == motor and onset <= t]
        if not onsets:
            wrong.append(event)
        elif latency[motor] is None:
            latency[motor] = round(t - onsets[0], 3)
    return latency, wrong


def _report(**numbers) -> None:
    print("MEASURED", json.dumps(numbers))


@pytest.mark.parametrize("json_x8", [("x8_json_partial", "stock")], indirect=True)
def test_partial_failure_of_motor6_is_named_and_the_x8_holds(json_x8: JsonX8,
                                                             tmp_path: Path) -> None:
    """Our X8 under ArduPilot's stock mixer, motor 6 at l = 0.5 from 3 s into the hover: the
    companion names motor 6 partially failed within PARTIAL_LIMIT_S of the onset, names no other motor, the
    flight lands, and the horizontal |SIMSTATE − reference| stays ≤ TRACKING_LIMIT_M."""
    out = tmp_path / "run"
    result, faults, clock, wall = _fly(json_x8, "x8_json_partial", out)
    events = _motor_events(out)
    latency, wrong = _judge(events, faults)
    tracking = _tracking(out)
    worst = max(e for _, e in tracking)
    _report(test="json_x8_partial_motor6", latency_s=latency, wrong=len(wrong),
            max_horizontal_m=round(worst, 3),
            rms_horizontal_m=round(math.sqrt(sum(e * e for _, e in tracking) / len(tracking)), 3),
            named=[(e["sensor"], e.get("detail")) for e in events],
            outcome=result.summary["outcome"], wall_s=round(wall, 1))
    assert not wrong, wrong
    assert latency[6] is not None and latency[6] <= PARTIAL_LIMIT_S, (latency, PARTIAL_LIMIT_S)
    assert result.summary["outcome"] == "landed"
    assert worst <= TRACKING_LIMIT_M, worst


def _idle_when_failed(faults, vehicle) -> set[int]:
    """Our motors (1-based) that the table entry for the motors failed before them drives at 0
    in hover (the headroom hover of companion/control/ardupilot_mixer.py): their failure
    changes nothing and cannot, and need not, be named (e.g. the last top motor once 2, 4, 6
    failed: entry 0xE0 flies on the bottom layer)."""
    idle, failed = set(), frozenset()
    for index, _, _ in sorted(faults, key=lambda f: f[1]):
        thrusts = headroom_hover(vehicle, failed)
        if thrusts is not None and thrusts[index] <= 1e-6:
            idle.add(index + 1)
        failed = failed | {index + 1}
    return idle


@pytest.mark.parametrize("json_x8", [("x8_json_top_layer", "ftc")], indirect=True)
def test_top_motor_sequence_on_our_physics_with_the_ftc_mixer(json_x8: JsonX8,
                                                              tmp_path: Path) -> None:
    """Our X8 with ftc_mixer.lua (and ArduPilot's thrust curve set to our rotor's) loses its top
    motors 6, 2, 4, 8 (thesis numbering) 3 s apart: each failed motor that its entry still
    drives is named before the next fails (FAILURE_SPACING_S) and its entry is loaded
    (``recovered`` switch_mixer), no healthy motor is named (the FDI re-baselines after each
    identified failure; the bottom motors driven harder are no fault), and the vehicle lands
    (outcome ``landed``: no ground hit, no fallback). The tracking error is reported."""
    out = tmp_path / "run"
    result, faults, clock, wall = _fly(json_x8, "x8_json_top_layer", out)
    events = _motor_events(out)
    latency, wrong = _judge(events, faults)
    idle = _idle_when_failed(faults, load_named_vehicle("modulo_x8"))
    switches = [json.loads(line) for line in (out / "events.jsonl").open()]
    switches = [e for e in switches if e["kind"] == "recovered"
                and e.get("action") == "switch_mixer"]
    tracking = _tracking(out)
    _report(test="json_x8_top_layer_ftc_mixer", latency_s=latency, idle=sorted(idle),
            wrong=len(wrong), switches=[e["detail"] for e in switches],
            max_horizontal_m=round(max(e for _, e in tracking), 3),
            rms_horizontal_m=round(math.sqrt(sum(e * e for _, e in tracking) / len(tracking)), 3),
            named=[(e["sensor"], round(e["sample_t"], 2), e.get("detail")) for e in events],
            outcome=result.summary["outcome"], wall_s=round(wall, 1))
    assert not wrong, wrong
    driven = {m: v for m, v in latency.items() if m not in idle}
    assert idle == {8}, idle                      # the table's 2&4&6 entry idles motor 8
    assert all(v is not None and v < FAILURE_SPACING_S for v in driven.values()), latency
    assert len(switches) >= len(driven), switches
    assert result.summary["outcome"] == "landed"


def _autopilot_texts(out: Path) -> list[str]:
    """The autopilot's own STATUSTEXTs (component 1) in the run's flight.tlog."""
    log = mavutil.mavlink_connection(str(out / "flight.tlog"))
    texts = []
    while (msg := log.recv_match(type="STATUSTEXT")) is not None:
        if msg.get_srcComponent() == 1:
            texts.append(msg.text)
    return texts


@pytest.mark.slow
@pytest.mark.parametrize("json_x8", [("x8_json_top_layer", "stock")], indirect=True)
def test_top_motor_sequence_on_our_physics_with_the_stock_mixer_is_lost(json_x8: JsonX8,
                                                                        tmp_path: Path) -> None:
    """The comparison for the test above (slow: the tier in CI runs without it; ``pytest
    tests/ardupilot -m slow``): the same failures under ArduPilot's own OCTAQUAD X mixer, with
    the same thrust curve. Pass: ArduPilot reports "Potential Thrust Loss" and the run does not
    end landed (it hits the ground after the third top motor: measured "Potential Thrust
    Loss (4)", 2.95 m to the ground in ≈ 2 s, then the companion's stale-rangefinder fallback)."""
    out = tmp_path / "run"
    result, faults, clock, wall = _fly(json_x8, "x8_json_top_layer", out)
    latency, wrong = _judge(_motor_events(out), faults)
    texts = _autopilot_texts(out)
    _report(test="json_x8_top_layer_stock_mixer", latency_s=latency, wrong=len(wrong),
            thrust_loss=[t for t in texts if "Thrust Loss" in t],
            outcome=result.summary["outcome"], wall_s=round(wall, 1))
    assert any("Potential Thrust Loss" in t for t in texts), texts
    assert result.summary["outcome"] != "landed"
