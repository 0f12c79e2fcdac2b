"""Octorotor FTC on real ArduCopter 4.7 SITL (issue 15): the offline mixing table in its mixer.

``ftc ardupilot-script --vehicle modulo_x8`` (:mod:`companion.control.ardupilot_mixer`) writes
``scripts/ftc_mixer.lua`` (ArduPilot's dynamic scripting matrix, FRAME_CLASS 17, with the
table's 76 feasible entries, the nominal one and 18 yaw-free ones) and ``ftc_mixer.parm``; this module's
autopilot is ``arducopter --model octa-quad`` started with both (``scripted``). The companion
(``run_live``, as the other tier tests fly it) hovers our ``modulo_x8`` at 4 m; SIM_ENGINE_MUL 0
and SIM_ENGINE_FAIL (bit k−1 = SERVOk) from SERIAL1 fail motors; its motor FDI names each
failure, the recovery layer PARAM_SETs ``FTC_MIX`` and reports ``recovered`` once the script's
``FTC_MIX_LD`` shows the entry. Truth is SIMSTATE (horizontal); a ground contact is SITL's own
STATUSTEXT ``SIM Hit ground at V m/s``. ``stock`` is the same octa-quad on ArduPilot's own
OCTAQUAD X mixer (no script: the companion's request is refused), for the comparison. Only
one autopilot runs at a time (switching kills the other). The numbers are in the README
("Octorotor FTC on ArduPilot"); each test prints them on a ``MEASURED`` line.
"""

from __future__ import annotations

import csv
import math
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.app.live import run_live
from companion.app.scenario import load_scenario
from companion.control.ardupilot_mixer import vehicle_table, write_files
from companion.model.params import load_named_vehicle

from .conftest import (LINK_FILTERS, OCTA_SPEEDUP, ArduCopter, Mission, SimParams,
                       _killed_at_the_end, _on_the_ground, set_mode, take_off)
from .test_flights import _report
from .test_recovery import _starved

VEHICLE = load_named_vehicle("modulo_x8")
SERVO = {m: c for m, c in enumerate(VEHICLE.servo_map.channels, start=1)}   # ours → SERVOn
MOTOR = {c: m for m, c in SERVO.items()}
ALTITUDE_M = 4.0
#: the issue's bound for the two-layer pair (SERVO5 then SERVO1): horizontal |truth − ref|, m
PAIR_LIMIT_M = 0.5
#: detection and switching must both be done within this of each failure's echo (s)
SWITCH_LIMIT_S = 2.0
HIT = re.compile(r"SIM Hit ground at ([0-9.]+) m/s")
#: a ground contact faster than this is a crash (a LAND touches down at ≈ 0.5 m/s), m/s
CRASH_M_S = 2.0
#: MOT_THST_EXPO of SITL's octa-quad motors, for the scripted autopilot (copter-octaquad.parm
#: sets 0). The script's throttle factors are thrusts, right only where ArduPilot's thrust
#: linearisation is the motors' (README "Octorotor FTC on ArduPilot"). Identified from
#: ArduPilot's log: hover at SERVO 1591 µs on eight motors, 1837 µs on four (MOT_SPIN_MIN
#: 0.15, MAX 0.95: thrust commands 0.551, 0.859) → (1 − e)·0.859 + e·0.859² = 2·((1 − e)·0.551
#: + e·0.551²) → e = 0.65, SITL's SIM_Frame default propExpo. With EXPO 0 the {5, 6} entry's
#: unequal hover needed a pitch trim of −0.114 from the rate integrator.
OCTA_THRUST_EXPO = 0.65


def _scenario(tmp_path: Path, duration_s: float):
    """Hover at ALTITUDE_M for ``duration_s`` of mission, then LAND."""
    path = tmp_path / "octa_hover.toml"
    path.write_text(f'name = "ap_octa_mixer"\nvehicle = "modulo_x8"\nduration_s = {duration_s}\n'
                    f'[takeoff]\naltitude_m = {ALTITUDE_M}\nsettle_s = 1.0\n'
                    '[trajectory]\nkind = "hold"\n[expect]\nmax_false_alarms = 10000\n')
    return load_scenario(path)


def _mixer_files(tmp_path_factory, yaw_free: bool) -> Path:
    """The generated script and parameter file, and the octa-quad's thrust curve
    (OCTA_THRUST_EXPO), in a fresh directory."""
    out = tmp_path_factory.mktemp("ftc_mixer")
    table = vehicle_table(VEHICLE)
    assert table is not None
    write_files(VEHICLE, table, out, yaw_free=yaw_free)
    (out / "octa_thrust_curve.parm").write_text(f"MOT_THST_EXPO {OCTA_THRUST_EXPO}\n")
    return out


@pytest.fixture(scope="module")
def mixer_files(tmp_path_factory) -> Path:
    """``ftc ardupilot-script``'s two files, generated for this module."""
    return _mixer_files(tmp_path_factory, True)


@pytest.fixture(scope="module")
def mixer_files_without_yaw_free(tmp_path_factory) -> Path:
    """The same without the yaw-free entries (the script before them: it refuses their
    masks), for the comparison flight."""
    return _mixer_files(tmp_path_factory, False)


@pytest.fixture(scope="module")
def octa_holder_mixer() -> Iterator[list[ArduCopter]]:
    yield from _killed_at_the_end()


def _script_text(scripts: Path) -> str | None:
    path = scripts / "ftc_mixer.lua"
    return path.read_text() if path.is_file() else None


def _switch(holder: list[ArduCopter], scripts: Path | None) -> None:
    """Kill the running autopilot if it runs another script than ``scripts``' (None: none;
    one autopilot at a time on the CI's cores)."""
    wanted = None if scripts is None else _script_text(scripts)
    if holder and holder[-1].alive and _script_text(holder[-1].workdir / "scripts") != wanted:
        holder[-1].kill()


def _scripted(holder: list[ArduCopter], files: Path) -> Iterator[tuple[ArduCopter, SimParams]]:
    _switch(holder, files / "scripts")
    yield from _on_the_ground(holder, "octa-quad", speedup=OCTA_SPEEDUP,
                              extra_defaults=(files / "ftc_mixer.parm",
                                              files / "octa_thrust_curve.parm"),
                              scripts=files / "scripts")


@pytest.fixture
def scripted(octa_holder_mixer, mixer_files) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The octa-quad with ftc_mixer.lua, ftc_mixer.parm and its motors' thrust curve
    (OCTA_THRUST_EXPO), on the ground, disarmed."""
    yield from _scripted(octa_holder_mixer, mixer_files)


@pytest.fixture
def scripted_without_yaw_free(octa_holder_mixer, mixer_files_without_yaw_free
                              ) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The same with the script that has no yaw-free entries."""
    yield from _scripted(octa_holder_mixer, mixer_files_without_yaw_free)


@pytest.fixture
def stock(octa_holder_mixer) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The octa-quad on ArduPilot's own OCTAQUAD X mixer, on the ground, disarmed."""
    _switch(octa_holder_mixer, None)
    yield from _on_the_ground(octa_holder_mixer, "octa-quad", speedup=OCTA_SPEEDUP)


def _fly(copter: ArduCopter, sim: SimParams, tmp_path: Path, duration_s: float,
         failures: list[tuple[float, int]]) -> dict:
    """Hover, fail motors (``failures``: mission seconds, our motor; each adds its SERVO to
    SIM_ENGINE_FAIL), land. What the tests check: the summary, the run time of each failure's
    SIM_ENGINE_FAIL echo, the mission's horizontal errors, the STATUSTEXTs (run time, text),
    the end of the mission (run time), SIMSTATE's tilt (run time, max |roll|, |pitch| °) and
    yaw rate (run time, |body z rate| °/s), wall seconds, the set-point gap (``_starved``)."""
    clock = Mission(sim)
    sim.keep = {"STATUSTEXT", "SIMSTATE"}
    sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   mavutil.mavlink.MAVLINK_MSG_ID_SIMSTATE, 50_000,
                                   0, 0, 0, 0, 0)
    echoes: list[float] = []
    mask = 0
    steps = []
    for at_s, motor in failures:
        mask |= 1 << (SERVO[motor] - 1)
        steps.append((at_s, mask))

    def fail(value: int) -> None:
        if not echoes:
            sim.set("SIM_ENGINE_MUL", 0.0)
        echoes.append(sim.set("SIM_ENGINE_FAIL", value))
    threads = []
    for at_s, value in steps:
        threads.append(clock.at_phase("mission", at_s, lambda v=value: fail(v)))
    done = threading.Event()
    threads.append(threading.Thread(target=_disarm_when_crashed, args=(sim, done), daemon=True))
    threads[-1].start()
    began = time.monotonic()
    try:
        result = run_live(copter.url, _scenario(tmp_path, duration_s), tmp_path / "run",
                          status=clock.status, max_duration_s=150.0, link_filters=LINK_FILTERS)
    finally:
        done.set()
    wall = time.monotonic() - began
    for thread in threads:
        thread.join(5.0)
    sim.wait(lambda: any(getattr(m, "text", "").startswith("FTC mix 0x00") for _, m in
                         list(sim.messages)), 3.0)       # the undo's, if the script is there
    assert len(echoes) == len(steps), f"failures set: {echoes}"
    rows = list(csv.DictReader((tmp_path / "run" / "timeseries.csv").open()))
    errors = [math.hypot(float(r["truth_x"]) - float(r["ref_x"]),
                         float(r["truth_y"]) - float(r["ref_y"]))
              for r in rows if r["phase"] == "mission" and r["truth_x"] and r["ref_x"]]
    with sim._lock:
        texts = [(clock.run_time(t), m.text) for t, m in sim.messages
                 if m.get_type() == "STATUSTEXT"]
        tilt = [(clock.run_time(t), math.degrees(max(abs(m.roll), abs(m.pitch))))
                for t, m in sim.messages if m.get_type() == "SIMSTATE"]
        yaw_rate = [(clock.run_time(t), math.degrees(abs(m.zgyro)))
                    for t, m in sim.messages if m.get_type() == "SIMSTATE"]
    after = [float(r["t"]) for r in rows if r["phase"] != "mission"
             and float(r["t"]) > clock.phases["mission"]]
    return {"summary": result.summary, "echo_t": [clock.run_time(t) for t in echoes],
            "errors": errors, "texts": texts, "mission_end_t": min(after, default=math.inf),
            "wall_s": wall, "tilt": tilt, "yaw_rate": yaw_rate, **_starved(tmp_path / "run"),
            "altitude": [-float(r["voted_z"]) for r in rows
                                         if r["phase"] == "mission" and r["voted_z"]]}


def _disarm_when_crashed(sim: SimParams, done: threading.Event) -> None:
    """Force-disarm (as the pilot would) once SITL reports a ground contact faster than
    CRASH_M_S: a crashed, upturned octa-quad never disarms itself, and its run would last
    until max_duration_s."""
    seen = 0
    while not done.is_set():
        with sim._lock:
            new, seen = sim.messages[seen:], len(sim.messages)
        for _, m in new:
            hit = HIT.search(getattr(m, "text", ""))
            if hit and float(hit.group(1)) > CRASH_M_S:
                sim.force_disarm()
                return
        time.sleep(0.05)


def _measured(flight: dict, failures: list[tuple[float, int]]) -> dict:
    """Per failure: detection latency (its SIM_ENGINE_FAIL echo → the first ``motor_failure``
    naming it) and the mixer's (echo → ``recovered``); the flight's numbers."""
    events = flight["summary"]["events"]
    per = []
    for (_, motor), echo in zip(failures, flight["echo_t"]):
        found = [e["t"] for e in events if e["kind"] == "motor_failure"
                 and e["sensor"] == f"motor{motor}" and e["t"] >= echo - 0.5]
        mixed = [e["t"] for e in events if e["kind"] == "recovered"
                 and e.get("action") == "switch_mixer" and motor in e.get("motors", ())
                 and e["t"] >= echo - 0.5]
        per.append({"motor": motor, "servo": SERVO[motor],
                    "detect_s": round(found[0] - echo, 3) if found else None,
                    "mixer_s": round(mixed[0] - echo, 3) if mixed else None})
    errors = flight["errors"]
    hits = [(round(t, 2), float(HIT.search(x).group(1))) for t, x in flight["texts"]
            if HIT.search(x)]
    return {"failures": per, "max_m": round(max(errors), 3),
            "rms_m": round(math.sqrt(sum(e * e for e in errors) / len(errors)), 3),
            "min_alt_m": round(min(flight["altitude"]), 2),
            "dm_resets": sum(e["kind"] == "dm_reset" for e in events),
            "outcome": flight["summary"]["outcome"], "landed": flight["summary"]["landed"],
            "hits": hits,
            "mission_end_t": round(flight["mission_end_t"], 2),
            "wall_s": round(flight["wall_s"], 1),
            "mix_texts": [x for _, x in flight["texts"] if x.startswith("FTC mix")],
            "max_setpoint_gap_s": flight["max_setpoint_gap_s"], "starved": flight["starved"]}


PAIR = [(3.0, 8), (13.0, 1)]          # SERVO5 then SERVO1 10 s later (the crash)


@pytest.mark.slow     # CI's tier runs without it: in 3 of 4 CI rehearsals an octa-quad flight
# froze arducopter for 1-5 wall s beside the main suite (cause not found; tests/ardupilot/README.md)
def test_two_layer_pair_keeps_flying_on_the_script(scripted, tmp_path: Path) -> None:
    """SERVO5 (our motor 8, top front-left) 3 s into a 4 m hover, SERVO1 (motor 1, bottom
    front-right) 10 s later, mission 20 s then LAND. Pass: each failure's ``motor_failure``
    and the mixer's ``recovered`` (entries {8} then {1, 8}; the script says "FTC mix 0x10
    loaded (off 5)", "FTC mix 0x11 loaded (off 1,5)") within SWITCH_LIMIT_S of its echo;
    horizontal |truth − reference| ≤ 0.5 m over the mission; no SITL ground contact before the
    mission ends; landed; the undo at the end loads the nominal matrix again ("FTC mix 0x00
    loaded (nominal)")."""
    copter, sim = scripted
    flight = _fly(copter, sim, tmp_path, 20.0, PAIR)
    numbers = _measured(flight, PAIR)
    _report(test="octa_mixer_pair", **numbers)
    assert [x for x in numbers["mix_texts"] if "loaded (" in x] == [
        "FTC mix 0x10 loaded (off 5)", "FTC mix 0x11 loaded (off 1,5)",
        "FTC mix 0x00 loaded (nominal)"], numbers      # the last: the undo after landing
    for failure in numbers["failures"]:
        assert failure["detect_s"] is not None and failure["mixer_s"] is not None, numbers
        assert failure["mixer_s"] <= SWITCH_LIMIT_S, numbers
    assert not [h for h in numbers["hits"] if h[0] < flight["mission_end_t"]], numbers
    assert numbers["max_m"] <= PAIR_LIMIT_M, numbers
    assert numbers["outcome"] == "landed", numbers


LAYER = [(3.0, 8), (11.0, 2), (19.0, 4), (27.0, 6)]   # SERVO5, 6, 7, 8: the top layer
#: horizontal bound while the top layer is lost motor by motor (m): the issue's (ArduPilot
#: alone: 0.33). Measured 0.362–0.383 m in 5 runs with the ≈ 0.8 s detection, 0.202–0.218 m
#: with the complete-loss detection and MOT_THST_EXPO 0, 0.128–0.142 m with OCTA_THRUST_EXPO
LAYER_LIMIT_M = 0.15


@pytest.mark.slow     # CI's tier runs without it: in 3 of 4 CI rehearsals an octa-quad flight
# froze arducopter for 1-5 wall s beside the main suite (cause not found; tests/ardupilot/README.md)
def test_top_layer_lost_motor_by_motor(scripted, tmp_path: Path) -> None:
    """SERVO5, 6, 7, 8 (our top motors 8, 2, 4, 6) one every 8 s from 3 s into the hover,
    mission 35 s. Pass: the first three failures detected and their entries loaded ({8},
    {2, 8}, {2, 4, 8}) within SWITCH_LIMIT_S of each echo; {2, 4, 8}'s headroom hover flies
    the bottom layer alone (module ardupilot_mixer), so the fourth top motor is idle when it
    fails and nothing changes (no detection needed); no ground contact before the mission
    ends; altitude (voted) never below 3 m; horizontal |truth − reference| ≤ LAYER_LIMIT_M over
    the mission."""
    copter, sim = scripted
    flight = _fly(copter, sim, tmp_path, 35.0, LAYER)
    numbers = _measured(flight, LAYER)
    _report(test="octa_mixer_layer", **numbers)
    for failure in numbers["failures"][:3]:
        assert failure["detect_s"] is not None and failure["mixer_s"] is not None, numbers
        assert failure["mixer_s"] <= SWITCH_LIMIT_S, numbers
    assert [x for x in numbers["mix_texts"] if "loaded (off" in x][:3] == [
        "FTC mix 0x10 loaded (off 5)", "FTC mix 0x30 loaded (off 5,6)",
        "FTC mix 0x70 loaded (off 5,6,7)"], numbers
    assert not [h for h in numbers["hits"] if h[0] < flight["mission_end_t"]], numbers
    assert numbers["min_alt_m"] >= 3.0, numbers
    assert numbers["max_m"] <= LAYER_LIMIT_M, numbers


INFEASIBLE = [(3.0, 1), (9.0, 3), (15.0, 2)]   # SERVO1, SERVO4, SERVO6: 1&2&3 has no solution


@pytest.mark.slow     # CI's tier runs without it: in 3 of 4 CI rehearsals an octa-quad flight
# froze arducopter for 1-5 wall s beside the main suite (cause not found; tests/ardupilot/README.md)
def test_infeasible_combination_commands_land(scripted, tmp_path: Path) -> None:
    """Motors 1, 3, then 2 (SERVO1, 4, 6; ``configs/scenarios/ftc_infeasible.toml``'s order:
    1&3 is controllable, 1&2&3 has no entry in Table 5.3). Pass: entries {1} and {1, 3}
    loaded; after the third failure's detection a ``fallback`` (fault motor) commands LAND
    naming the infeasible combination, the mixer stays on {1, 3} (no third ``recovered``); no
    ground contact before it. Measured and printed: the time from the third echo to the LAND,
    SIMSTATE's largest tilt and SITL's touchdown speed after it — the octa-quad flips (≈ 178°)
    and hits at ≈ 7.6 m/s: it does not land under control (README; 1&2&3 leaves at most 57 % of
    the weight torque-free, a level fall at best, and the script has no entry for it)."""
    copter, sim = scripted
    flight = _fly(copter, sim, tmp_path, 25.0, INFEASIBLE)
    numbers = _measured(flight, INFEASIBLE)
    events = flight["summary"]["events"]
    fallback = [e for e in events if e["kind"] == "fallback" and e.get("fault") == "motor"]
    third = flight["echo_t"][-1]
    tilt = [a for t, a in flight["tilt"] if t >= third]
    _report(test="octa_mixer_infeasible",
            fallback=[(round(e["t"] - third, 3), e["detail"]) for e in fallback],
            max_tilt_deg_after=round(max(tilt), 1) if tilt else None, **numbers)
    assert [f["mixer_s"] is not None for f in numbers["failures"]] == [True, True, False], \
        numbers
    assert fallback and "no feasible mixing entry" in fallback[0]["detail"], events
    assert not [h for h in numbers["hits"] if h[0] < fallback[0]["t"]], numbers


YAW_FREE = [(3.0, 1), (9.0, 4), (15.0, 5)]   # SERVO1, SERVO7, SERVO3: 1&4&5 hovers yaw-free only
#: no flip: |roll|, |pitch| of SIMSTATE from the third failure to the touchdown (°) — ArduCopter's
#: ANGLE_MAX 30° for what its controller commands, and 15° for the transient of the ≈ 0.8 s
#: before the yaw-free entry is loaded (the flip without it: 174–178°)
TILT_LIMIT_DEG = 45.0
#: touchdown: SITL's "SIM Hit ground" speed (m/s) — LAND descends at LAND_SPEED 0.5 m/s; twice
#: that for the yaw-free entry's spin and its thinner thrust margin
TOUCHDOWN_LIMIT_M_S = 1.0


def _after_third(flight: dict, series: str) -> float | None:
    """The largest value of ``series`` (``tilt`` or ``yaw_rate``) from the third failure's
    echo to the first ground contact after it (or the run's end)."""
    third = flight["echo_t"][-1]
    hits = [t for t, x in flight["texts"] if HIT.search(x) and t >= third]
    end = min(hits, default=math.inf)
    values = [a for t, a in flight[series] if third <= t <= end]
    return round(max(values), 1) if values else None


def _yaw_free_flight(copter: ArduCopter, sim: SimParams, tmp_path: Path, name: str) -> dict:
    """Fly YAW_FREE (mission 25 s; the third failure's LAND ends it); print and return the
    numbers, the fallback events and the third failure's outcome."""
    flight = _fly(copter, sim, tmp_path, 25.0, YAW_FREE)
    numbers = _measured(flight, YAW_FREE)
    third = flight["echo_t"][-1]
    fallback = [e for e in flight["summary"]["events"]
                if e["kind"] == "fallback" and e.get("fault") == "motor"]
    after = [h for h in numbers["hits"] if h[0] >= third]
    numbers.update(fallback=[(round(e["t"] - third, 3), e["detail"]) for e in fallback],
                   max_tilt_deg_after=_after_third(flight, "tilt"),
                   max_yaw_rate_deg_s_after=_after_third(flight, "yaw_rate"),
                   touchdown_m_s=after[0][1] if after else None, third_echo_t=round(third, 2))
    _report(test=name, **numbers)
    return numbers


@pytest.mark.slow     # CI's tier runs without it: in 3 of 4 CI rehearsals an octa-quad flight
# froze arducopter for 1-5 wall s beside the main suite (cause not found; tests/ardupilot/README.md)
def test_a_yaw_free_combination_lands_level(scripted, tmp_path: Path) -> None:
    """Motors 1, 4, then 5 (SERVO1, 7, 3), 6 s apart from 3 s into a 4 m hover: {1} and {1, 4}
    are feasible entries, 1&4&5 has none (no hover with yaw control) but a yaw-free one
    (companion/control/mixing.py: four motors at 2·F_hover, residual yaw torque −0.136 N·m).
    Pass, fixed before the first flight: the three entries loaded within SWITCH_LIMIT_S of
    each echo ("FTC mix 0x01 loaded (off 1)", "FTC mix 0x41 loaded (off 1,7)", "FTC mix 0x45
    loaded yaw-free (off 1,3,7)"); one ``fallback`` (fault motor) commanding LAND that names
    the infeasible combination and the yaw-free entry ("yaw given up"); SIMSTATE's |roll|,
    |pitch| ≤ TILT_LIMIT_DEG from the third failure to the touchdown; no ground contact before
    the third failure; the touchdown (SITL's "SIM Hit ground") at ≤ TOUCHDOWN_LIMIT_M_S;
    landed and disarmed: the summary's ``landed`` (disarmed at the end; a hard contact would
    have been force-disarmed, and the touchdown bound rules that out) with the run ended by
    the motor response's LAND (outcome ``fallback``: that LAND is the core's FALLBACK phase —
    the criterion was first written as outcome ``landed``, the word of a mission that ends in
    its own LAND). Measured and printed: yaw rate reached, horizontal max / RMS, detection
    latencies, the set-point gap."""
    copter, sim = scripted
    numbers = _yaw_free_flight(copter, sim, tmp_path, "octa_mixer_yaw_free")
    assert [x for x in numbers["mix_texts"] if " loaded" in x and "nominal" not in x] == [
        "FTC mix 0x01 loaded (off 1)", "FTC mix 0x41 loaded (off 1,7)",
        "FTC mix 0x45 loaded yaw-free (off 1,3,7)"], numbers
    for failure in numbers["failures"]:
        assert failure["mixer_s"] is not None and failure["mixer_s"] <= SWITCH_LIMIT_S, numbers
    fallback = numbers["fallback"]
    assert len(fallback) == 1 and "no feasible mixing entry for motors [1, 4, 5]" in \
        fallback[0][1] and "yaw-free entry for motors [1, 4, 5]" in fallback[0][1] and \
        "yaw given up" in fallback[0][1], numbers
    assert numbers["max_tilt_deg_after"] is not None, numbers
    assert numbers["max_tilt_deg_after"] <= TILT_LIMIT_DEG, numbers
    assert not [h for h in numbers["hits"] if h[0] < numbers["third_echo_t"]], numbers
    assert numbers["touchdown_m_s"] is not None, numbers
    assert numbers["touchdown_m_s"] <= TOUCHDOWN_LIMIT_M_S, numbers
    assert numbers["landed"] is True and numbers["outcome"] == "fallback", numbers


@pytest.mark.slow     # CI's tier runs without it (the octa-quad flights, above)
def test_the_yaw_free_entry_lands_level_when_loaded_with_the_failure(scripted) -> None:
    """The entry itself, without the companion's detection delay: no companion; in GUIDED at
    4 m the test sets SIM_ENGINE_FAIL for SERVO1, 7, then 3 (motors 1, 4, 5) 6 s apart and,
    right after each echo, FTC_MIX to the failed mask — with the third also LAND, as the
    companion does (a detector with no delay). Pass, the bounds of
    ``test_a_yaw_free_combination_lands_level`` (fixed before any flight; the probe, README,
    had shown this case land): "FTC mix 0x45 loaded yaw-free (off 1,3,7)"; |roll|, |pitch|
    ≤ TILT_LIMIT_DEG from the third failure to the touchdown; the touchdown at
    ≤ TOUCHDOWN_LIMIT_M_S; disarmed within 40 s. Measured and printed: yaw rate, the
    horizontal distance from the hover point (max / RMS, SIMSTATE, to the touchdown)."""
    _, sim = scripted
    sim.keep = {"STATUSTEXT", "SIMSTATE", "GLOBAL_POSITION_INT", "COMMAND_ACK"}
    for msg_id in (mavutil.mavlink.MAVLINK_MSG_ID_SIMSTATE,
                   mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                       msg_id, 50_000, 0, 0, 0, 0, 0)
    take_off(sim, ALTITUDE_M, timeout_s=120.0)
    hover = sim.boot_s + 5.0
    sim.wait(lambda: sim.boot_s >= hover, 30.0)
    with sim._lock:
        start = [m for _, m in sim.messages if m.get_type() == "SIMSTATE"][-1]
    sim.set("SIM_ENGINE_MUL", 0.0)
    mask = 0
    for k, (_, motor) in enumerate(YAW_FREE):
        mask |= 1 << (SERVO[motor] - 1)
        failed_at = sim.set("SIM_ENGINE_FAIL", mask)
        sim.set("FTC_MIX", mask)
        if k == len(YAW_FREE) - 1:
            set_mode(sim, "LAND")
            break
        sim.wait(lambda: sim.boot_s >= failed_at + 6.0, 30.0)
    assert sim.wait(lambda: sim.armed() is False, 40.0), "not disarmed 40 s after the LAND"
    with sim._lock:
        texts = [(t, m.text) for t, m in sim.messages if m.get_type() == "STATUSTEXT"]
        states = [(t, m) for t, m in sim.messages if m.get_type() == "SIMSTATE"]
    hits = [(t, float(HIT.search(x).group(1))) for t, x in texts
            if HIT.search(x) and t >= failed_at]
    end = hits[0][0] if hits else math.inf
    window = [m for t, m in states if failed_at <= t <= end]
    scale = math.cos(math.radians(start.lat / 1e7)) * 0.011132    # m per 1e-7 deg of longitude
    horizontal = [math.hypot((m.lat - start.lat) * 0.011132, (m.lng - start.lng) * scale)
                  for m in window]
    numbers = {"mix_texts": [x for _, x in texts if x.startswith("FTC mix")],
               "max_tilt_deg_after": round(max(math.degrees(max(abs(m.roll), abs(m.pitch)))
                                               for m in window), 1),
               "max_yaw_rate_deg_s_after": round(max(math.degrees(abs(m.zgyro))
                                                     for m in window), 1),
               "touchdown_m_s": hits[0][1] if hits else None,
               "max_m": round(max(horizontal), 3),
               "rms_m": round(math.sqrt(sum(h * h for h in horizontal) / len(horizontal)), 3)}
    _report(test="octa_mixer_yaw_free_instant", **numbers)
    assert "FTC mix 0x45 loaded yaw-free (off 1,3,7)" in numbers["mix_texts"], numbers
    assert numbers["max_tilt_deg_after"] <= TILT_LIMIT_DEG, numbers
    assert numbers["touchdown_m_s"] is not None, numbers
    assert numbers["touchdown_m_s"] <= TOUCHDOWN_LIMIT_M_S, numbers


@pytest.mark.slow     # the comparison only: the tier in CI runs without it
def test_the_same_combination_without_its_yaw_free_entry(scripted_without_yaw_free,
                                                         tmp_path: Path) -> None:
    """The same flight with the script that has no yaw-free entries (today's behaviour before
    them): the companion asks for 0x45, the script refuses it and the mixer stays on {1, 4}
    through the LAND. Pass: {1} and {1, 4} loaded; "FTC mix 69 refused"; the LAND
    ``fallback``. Measured and printed, for the comparison: tilt, touchdown, yaw rate."""
    copter, sim = scripted_without_yaw_free
    numbers = _yaw_free_flight(copter, sim, tmp_path, "octa_mixer_yaw_free_missing")
    assert [x for x in numbers["mix_texts"] if "loaded (off" in x] == [
        "FTC mix 0x01 loaded (off 1)", "FTC mix 0x41 loaded (off 1,7)"], numbers
    assert any(x.startswith("FTC mix 69 refused") for x in numbers["mix_texts"]), numbers
    assert numbers["fallback"] and "no feasible mixing entry" in numbers["fallback"][0][1], \
        numbers


@pytest.mark.slow     # the comparison only: the tier in CI runs without it
def test_the_same_pair_crashes_arducopter_alone(stock, tmp_path: Path) -> None:
    """The same flight on ArduPilot's own OCTAQUAD X mixer (no script): the companion's mixer
    request is ``refused`` (FTC_MIX_LD never reported) and nothing is sent; the baseline the
    script is measured against. Pass: the refusal, and SITL reports a ground contact before
    the mission ends (the issue measured 2.5 m/s after "Potential Thrust Loss (5)")."""
    copter, sim = stock
    flight = _fly(copter, sim, tmp_path, 20.0, PAIR)
    numbers = _measured(flight, PAIR)
    events = flight["summary"]["events"]
    refused = [e for e in events if e["kind"] == "refused" and e.get("action") == "switch_mixer"]
    _report(test="octa_stock_pair", refused=len(refused), **numbers)
    assert refused and "FTC_MIX" in refused[0]["detail"], events
    assert [h for h in numbers["hits"] if h[0] < flight["mission_end_t"]], numbers
