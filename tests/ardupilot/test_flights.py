"""The companion flying real ArduCopter 4.7 SITL (``run_live``, in process).

Every test flies the session's quad (``conftest.py``: one ``arducopter --speedup``
``ARDUPILOT_SPEEDUP`` (4; the octa-quad ``ARDUPILOT_OCTA_SPEEDUP``, 2) per worker; EKF3's first
position takes 20–40 autopilot seconds, later flights re-arm at once; the run's clock follows
the autopilot's, so every time here is in autopilot seconds) with a short scenario from
``scenarios/`` (1.5 m take-off, 1 s settle, a short hold) and states its pass criteria in its
docstring; the numbers measured are in ``README.md``. The lost-link test kills the autopilot;
it is last of the quad's tests and the fixture starts a fresh one for any test after it. The
octa-quad test comes after it, on its own ``arducopter --model octa-quad`` (``octa_quad``), so
that the two autopilots never run at once.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import pytest

from companion.app.live import run_live
from companion.app.scenario import load_scenario
from companion.app.summary import DETECTIONS
from companion.model.params import load_named_vehicle

from .conftest import LINK_FILTERS, Mission, SimParams, set_mode

SCENARIOS = Path(__file__).resolve().parent / "scenarios"
#: metres → degrees of latitude (SIM_GPS1_GLTCH_X is in degrees), WGS-84 mean
M_PER_DEG_LAT = 111_320.0
#: SITL's default home (CMAC), degrees
HOME_LAT_DEG = -35.363261


def _scenario(name: str, **expect):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    if expect:
        scenario = dataclasses.replace(scenario, checks=dataclasses.replace(scenario.checks,
                                                                            **expect))
    return scenario


def _fly(url: str, scenario, out: Path, mission: Mission, max_duration_s: float = 150.0):
    """run_live on the autopilot's clock; (result, wall seconds)."""
    began = time.monotonic()
    result = run_live(url, scenario, out, status=mission.status, max_duration_s=max_duration_s,
                      link_filters=LINK_FILTERS)
    return result, time.monotonic() - began


def _fly_with_fault(copter, sim: SimParams, scenario, out: Path, at_s: float,
                    inject) -> tuple[object, float, float, list[dict], Mission, float]:
    """Fly ``scenario``; ``at_s`` into the mission, ``inject()`` sets the fault (SimParams.set)
    and returns the autopilot time of the PARAM_VALUE echo that makes it act. (result, the
    run time that parameter's PARAM_SET was sent — the fault may act from then —, the echo's
    run time, the events, the mission clock, wall seconds)."""
    clock = Mission(sim)
    echoes: list[tuple[float, float]] = []

    def go() -> None:
        before = dict(sim.sent_at)
        echo = inject()
        sent = max(t for n, t in sim.sent_at.items() if before.get(n) != t and t <= echo)
        echoes.append((sent, echo))
    clock.at_phase("mission", at_s, go)
    result, wall = _fly(copter.url, scenario, out, clock)
    assert echoes, "the fault was never set"
    sent, echo = echoes[0]
    return (result, clock.run_time(sent), clock.run_time(echo), result.summary["events"], clock,
            wall)


def _summary_file(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _report(**numbers) -> None:
    print("MEASURED " + json.dumps(numbers))


def test_fault_free_hover_lands_without_alarm(quad, tmp_path: Path) -> None:
    """Fault-free 1.5 m hover: every check of the scenario passes (``ftc run`` would exit 0),
    no detection event, outcome ``landed``, summary.json written."""
    copter, sim = quad
    clock = Mission(sim)
    result, wall = _fly(copter.url, _scenario("hover"), tmp_path / "run", clock)
    assert result.passed, result.checks
    assert result.summary["outcome"] == "landed"
    assert not [e for e in result.summary["events"] if e["kind"] in DETECTIONS]
    assert _summary_file(tmp_path / "run")["outcome"] == "landed"
    _report(test="fault_free_hover", wall_s=round(wall, 1),
            arm_to_mission_s=round(clock.phases["mission"] - clock.phases["arm"], 2),
            control_rms_m=result.summary["metrics"].get("control_rms_m"))


def _glitch_params(receiver: int, metres: float) -> tuple[tuple[str, float], ...]:
    """SIM_GPSn_GLTCH_X/Y for a ``metres`` north-east jump (degrees of lat / lon at home)."""
    lat = math.radians(HOME_LAT_DEG)
    d = metres / math.sqrt(2.0)
    return ((f"SIM_GPS{receiver}_GLTCH_X", d / M_PER_DEG_LAT),
            (f"SIM_GPS{receiver}_GLTCH_Y", d / (M_PER_DEG_LAT * math.cos(lat))))


def _set_all(sim, params, echoes: list[float]) -> None:
    for name, value in params:
        echoes.append(sim.set(name, value))


def _rel(events, t0: float):
    return [(e["kind"], e.get("sensor"), round(e["t"] - t0, 3)) for e in events]


@pytest.mark.parametrize("receiver,metres", [(1, 3.0), (2, 5.0)], ids=["gps1-3m", "gps2-5m"])
def test_gps_glitch_identified_after_param_echo(quad, tmp_path: Path, receiver: int,
                                                metres: float) -> None:
    """SIM_GPSn_GLTCH_X/Y (GPS1 3 m, GPS2 5 m, north-east, in degrees) set from SERIAL1 3 s
    into the hover: ``gpsn`` identified on Bn (hardware) ≤ 0.5 s after the first PARAM_VALUE
    echo, no detection before the first PARAM_SET was sent (ArduPilot applies the value
    before it echoes it), landed. One flight per receiver, not one for both: after
    GPS1's identification B1 stays replaced when its glitch clears, so a GPS2 fault in the
    same flight leaves no branch and the companion falls back (README.md)."""
    copter, sim = quad
    echoes: list[float] = []

    def glitch() -> float:
        _set_all(sim, _glitch_params(receiver, metres), echoes)
        return echoes[0]
    scenario = dataclasses.replace(_scenario("hover", max_false_alarms=10_000),
                                   duration_s=6.0)
    result, sent_t, echo_t, events, _, _ = _fly_with_fault(copter, sim, scenario,
                                                           tmp_path / "run", 3.0, glitch)
    before = [e for e in events if e["kind"] in DETECTIONS and e["t"] < sent_t]
    identified = [e for e in events if e["kind"] == "identified"
                  and e.get("sensor") == f"gps{receiver}" and e["t"] >= sent_t]
    latency = identified[0]["t"] - echo_t if identified else None
    _report(test=f"gps{receiver}_glitch_{metres:g}m",
            latency_s=None if latency is None else round(latency, 3),
            second_echo_after_s=round(echoes[-1] - echoes[0], 3),
            events=[(e["kind"], e.get("branch"), e.get("sensor"), round(e["t"] - echo_t, 3))
                    for e in events])
    assert not before, before
    assert latency is not None and latency <= 0.5, events
    assert identified[0]["branch"] == f"B{receiver}" and identified[0]["fault"] == "hardware", \
        identified[0]
    assert result.summary["outcome"] == "landed"


def test_frozen_gyro1_identified(quad, tmp_path: Path) -> None:
    """SIM_GYR_FAIL_MSK = 1 (gyro 1 frozen at its last sample) from SERIAL1 3 s into the
    hover: no detection before the PARAM_SET was sent (take-off included: a quiet gyro on the
    ground repeats one integer for seconds), ``imu1`` identified ≤ 2.5 s after the echo."""
    copter, sim = quad
    scenario = dataclasses.replace(_scenario("hover", max_false_alarms=10_000),
                                   duration_s=8.0)
    result, sent_t, echo_t, events, _, _ = _fly_with_fault(
        copter, sim, scenario, tmp_path / "run", 3.0, lambda: sim.set("SIM_GYR_FAIL_MSK", 1))
    identified = [e for e in events if e["kind"] == "identified" and e.get("sensor") == "imu1"
                  and e["t"] >= sent_t]
    latency = identified[0]["t"] - echo_t if identified else None
    _report(test="gyro1_frozen", latency_s=None if latency is None else round(latency, 3),
            echo_after_send_s=round(echo_t - sent_t, 3),
            outcome=result.summary["outcome"], events=_rel(events, echo_t))
    assert not [e for e in events if e["kind"] in DETECTIONS and e["t"] < sent_t], events
    assert latency is not None and latency <= 2.5, events


@pytest.mark.parametrize("how", ["loiter", "disarm"])
def test_vehicle_taken_away_ends_the_run(quad, tmp_path: Path, how: str) -> None:
    """2 s into the mission, from SERIAL1: mode LOITER (→ ``pilot_takeover``) or a forced
    disarm, MAV_CMD_COMPONENT_ARM_DISARM param2 21196 (→ ``vehicle_disarmed``). The run ends
    ≤ 2 s after the command with that event, summary.json written with that outcome, the
    scenario's checks (outcome declared) pass."""
    copter, sim = quad
    expected = {"loiter": "pilot_takeover", "disarm": "vehicle_disarmed"}[how]
    clock = Mission(sim)
    sent: list[float] = []

    def take_away() -> None:
        sent.append(clock.now())
        if how == "loiter":
            set_mode(sim, "LOITER")
        else:
            sim.force_disarm()
    clock.at_phase("mission", 2.0, take_away)
    result, _ = _fly(copter.url, _scenario("hover_long", outcome=expected), tmp_path / "run",
                     clock)
    assert sent, "the take-over was never sent"
    ended = result.summary["duration_s"] - sent[0]             # autopilot seconds
    events = [e for e in result.summary["events"] if e["kind"] == expected]
    _report(test=f"taken_away_{how}", run_end_after_command_s=round(ended, 3),
            event_after_command_s=round(events[0]["t"] - sent[0], 3) if events else None)
    assert events, result.summary["events"]
    assert ended <= 2.0
    assert _summary_file(tmp_path / "run")["outcome"] == expected
    assert result.passed, result.checks


def test_killed_autopilot_is_a_lost_link(quad, tmp_path: Path) -> None:
    """SIGKILL of arducopter 2 s into the mission: run_live returns (no traceback) with a
    ``link_lost`` event, outcome ``link_lost``, summary.json written, ≤ 5 s after the kill."""
    copter, sim = quad
    clock = Mission(sim)
    killed: list[float] = []

    def kill() -> None:
        killed.append(time.monotonic())
        copter.kill()
    clock.at_phase("mission", 2.0, kill)
    result, _ = _fly(copter.url, _scenario("hover_long", outcome="link_lost"), tmp_path / "run",
                     clock)
    ended = time.monotonic()
    assert killed
    events = [e for e in result.summary["events"] if e["kind"] == "link_lost"]
    _report(test="killed_autopilot", run_end_after_kill_s=round(ended - killed[0], 3))
    assert events, result.summary["events"]
    assert _summary_file(tmp_path / "run")["outcome"] == "link_lost"
    assert result.passed, result.checks
    assert ended - killed[0] <= 5.0


def test_octa_quad_motor_failure_named(octa_quad, tmp_path: Path) -> None:
    """Octa-quad (``--model octa-quad``, FRAME_CLASS 4 / FRAME_TYPE 1, our ``modulo_x8``):
    SIM_ENGINE_MUL 0 then SIM_ENGINE_FAIL = the bit of SERVO5 (our motor 8 by
    ``[ardupilot] servo_channels``) from SERIAL1 3 s into the hover: no detection before the
    SIM_ENGINE_FAIL PARAM_SET, a ``motor_failure`` event naming motor 8 (SERVO5) after it, and no
    ``motor_failure`` naming another motor first; landed."""
    copter, sim = octa_quad
    vehicle = load_named_vehicle("modulo_x8")
    motor = vehicle.servo_map.channels.index(5) + 1
    assert motor == 8, vehicle.servo_map

    def fail() -> float:
        sim.set("SIM_ENGINE_MUL", 0.0)
        return sim.set("SIM_ENGINE_FAIL", 1 << (5 - 1))
    scenario = _scenario("hover_x8", max_false_alarms=10_000)
    result, sent_t, echo_t, events, clock, wall = _fly_with_fault(copter, sim, scenario,
                                                                  tmp_path / "run", 3.0, fail)
    failures = [e for e in events if e["kind"] == "motor_failure" and e["t"] >= sent_t]
    latency = failures[0]["t"] - echo_t if failures else None
    _report(test="octa_motor8_fail", latency_s=None if latency is None else round(latency, 3),
            wall_s=round(wall, 1), outcome=result.summary["outcome"],
            arm_to_mission_s=round(clock.phases["mission"] - clock.phases["arm"], 2),
            failures=[(e.get("sensor"), e.get("servo"), e.get("detail")) for e in failures],
            events=_rel(events, echo_t))
    assert not [e for e in events if e["kind"] in DETECTIONS and e["t"] < sent_t], events
    assert failures, events
    assert failures[0].get("sensor") == f"motor{motor}" and failures[0].get("servo") == 5, \
        failures
    assert result.summary["outcome"] == "landed"
