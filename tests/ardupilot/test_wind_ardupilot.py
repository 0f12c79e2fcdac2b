"""Wind on real ArduCopter 4.7 SITL, changed in flight (issue 18).

The harness's :func:`~tests.ardupilot.conftest.param_schedule` sets SIM_WIND_* from SERIAL1 at
given times into a phase. What ArduPilot's simulator does with them (SITL_State.cpp
``_simulator_servos``, SIM_Aircraft.cpp ``update_wind``): SIM_WIND_DIR is where the wind comes
*from* (the vector is negated), a change is low-passed per physics step (≈ 20 steps: a step
acts at once at the scale of a flight), and by default (SIM_WIND_T 0) the speed is scaled by
√(altitude / 60 m), so the tests set SIM_WIND_T 1. The helpers here are also the measurement
of ``scripts/ardupilot_wind_compare.py`` (the README's table).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from pathlib import Path

from companion.app.live import run_live
from companion.app.scenario import load_scenario
from companion.control.trajectory import Hold

from .conftest import LINK_FILTERS, WIND_NO_LIMIT, Mission, param_schedule

SCENARIOS = Path(__file__).resolve().parent / "scenarios"
#: SIM_WIND_DIR of every wind flight, degrees: from the east (it pushes the vehicle west, −y)
WIND_FROM_DEG = 90.0
#: the vehicle file of ArduPilot SITL's default quad
VEHICLE = "ardupilot_sitl_quad"


def scenario_for(path: str, controller: str, vehicle: str = VEHICLE, duration_s: float | None = None):
    """The tier's 3 m U-path (``upath``) or, ``hover``, the same take-off and a hold at the
    take-off point, flown by ``controller`` with ``vehicle``'s parameters; no false-alarm
    check (wind is not a fault)."""
    scenario = load_scenario(SCENARIOS / "upath.toml")
    if path == "hover":
        scenario = dataclasses.replace(
            scenario, name="ap_hover3", trajectory=Hold((0.0, 0.0, -scenario.takeoff_altitude_m)))
    return dataclasses.replace(
        scenario, controller=controller, vehicle=vehicle,
        duration_s=scenario.duration_s if duration_s is None else duration_s,
        checks=dataclasses.replace(scenario.checks, max_false_alarms=10_000))


def mission_rows(timeseries: Path) -> list[dict[str, str]]:
    """The mission phase's rows of a run's ``timeseries.csv``."""
    with timeseries.open() as f:
        return [r for r in csv.DictReader(f) if r["phase"] == "mission"]


def horizontal_errors(rows: list[dict[str, str]]) -> list[tuple[float, float, float]]:
    """(run time s, truth − reference north m, east m), truth from SIMSTATE."""
    return [(float(r["t"]), float(r["truth_x"]) - float(r["ref_x"]),
             float(r["truth_y"]) - float(r["ref_y"]))
            for r in rows if r["truth_x"] and r["ref_x"]]


def estimate_errors(rows: list[dict[str, str]]) -> list[tuple[float, float, float]]:
    """(run time s, voted − truth north m, east m): the companion's own estimate's error."""
    return [(float(r["t"]), float(r["voted_x"]) - float(r["truth_x"]),
             float(r["voted_y"]) - float(r["truth_y"]))
            for r in rows if r["truth_x"] and r["voted_x"]]


def rms_max(errors: list[tuple[float, float, float]]) -> tuple[float | None, float | None]:
    """RMS and max of the horizontal error's norm (m), rounded to 0.1 mm."""
    norms = [math.hypot(n, e) for _, n, e in errors]
    if not norms:
        return None, None
    return (round(math.sqrt(sum(x * x for x in norms) / len(norms)), 4), round(max(norms), 4))


def estimate_stats(rows: list[dict[str, str]], gust_t: float | None) -> dict:
    """The observer's east force estimate (N, NED y; negative in a wind from the east): mean
    and standard deviation over the mission's second half (and the north estimate's mean);
    with a gust at run time ``gust_t``, the seconds until the east estimate first reaches
    90 % of its mean (its lag)."""
    est = [(float(r["t"]), float(r["wind_est_fy"]), float(r["wind_est_fx"]))
           for r in rows if r["wind_est_fy"]]
    if not est:
        return {}
    late = [(fy, fx) for t, fy, fx in est if t >= (est[0][0] + est[-1][0]) / 2.0]
    mean = sum(fy for fy, _ in late) / len(late)
    std = math.sqrt(sum((fy - mean) ** 2 for fy, _ in late) / len(late))
    out = {"est_fy_mean_n": round(mean, 3), "est_fy_std_n": round(std, 3),
           "est_fx_mean_n": round(sum(fx for _, fx in late) / len(late), 3)}
    if gust_t is not None:
        reached = [t for t, fy, _ in est if t >= gust_t and abs(fy) >= 0.9 * abs(mean)]
        out["est_lag_s"] = round(reached[0] - gust_t, 3) if reached else None
    return out


def test_gust_step_from_the_east_acts_at_once_and_the_observer_follows(wind_quad, tmp_path: Path
                                                                       ) -> None:
    """``ardupilot_ff`` hovering at 3 m, calm; SIM_WIND_SPD steps 0 → 3 m/s (SIM_WIND_DIR 90,
    SIM_WIND_T 1) 3 s into the mission. Pass: before the step the truth stays within 0.15 m
    of the reference; within 1.0 s of the PARAM_SET the truth has moved ≥ 0.03 m west
    (acts at once, from the east); the observer's east estimate settles below −0.5 N and
    reaches 90 % of its final value ≤ 2.0 s after the echo, its north estimate's mean stays
    within 0.3 N of 0 (the lean read in the target's yaw); landed. (The largest deviation
    after the gust is not asserted: with the feed-forward it is as often north or south,
    ±0.05–0.11 m, as west.)"""
    copter, sim = wind_quad
    for name, value in (("SIM_WIND_T", WIND_NO_LIMIT), ("SIM_WIND_DIR", WIND_FROM_DEG),
                        ("SIM_WIND_SPD", 0.0), ("SIM_WIND_TURB", 0.0)):
        sim.set(name, value)
    clock = Mission(sim)
    began = sim.boot_s
    param_schedule(clock, "mission", [(3.0, "SIM_WIND_SPD", 3.0)])
    wall = time.monotonic()
    result = run_live(copter.url, scenario_for("hover", "ardupilot_ff", duration_s=9.0),
                      tmp_path / "run", status=clock.status, max_duration_s=120,
                      link_filters=LINK_FILTERS)
    wall = time.monotonic() - wall
    with sim._lock:
        echo = [t for t, v in sim.echoes.get("SIM_WIND_SPD", []) if v == 3.0 and t >= began]
        sent = sim.sent_at["SIM_WIND_SPD"]
    assert echo, "the gust was never set"
    sent_t, echo_t = clock.run_time(sent), clock.run_time(echo[0])
    rows = mission_rows(tmp_path / "run" / "timeseries.csv")
    errors = horizontal_errors(rows)
    before = [math.hypot(n, e) for t, n, e in errors if t < sent_t]
    west = [t for t, _, e in errors if t >= sent_t and e <= -0.03]
    after = [(math.hypot(n, e), n, e) for t, n, e in errors if t >= sent_t]
    _, worst_n, worst_e = max(after)
    stats = estimate_stats(rows, echo_t)
    print("MEASURED " + json.dumps({
        "test": "gust_step_3m_s", "wall_s": round(wall, 1),
        "before_max_m": round(max(before), 3),
        "west_after_send_s": round(west[0] - sent_t, 3) if west else None,
        "echo_after_send_s": round(echo_t - sent_t, 3),
        "worst_after_m": [round(worst_n, 3), round(worst_e, 3)],
        "gust_rms_max_m": rms_max([x for x in errors if x[0] >= sent_t]), **stats}))
    assert max(before) <= 0.15
    assert west and west[0] - sent_t <= 1.0
    assert stats["est_fy_mean_n"] < -0.5
    assert stats["est_lag_s"] is not None and stats["est_lag_s"] <= 2.0
    assert abs(stats["est_fx_mean_n"]) <= 0.3
    assert result.summary["outcome"] == "landed"
