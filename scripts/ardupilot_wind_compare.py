"""Wind against ArduPilot's own position controller, on real ArduCopter SITL (issue 18).

Boots ``ARDUPILOT_SITL`` once (the real-ArduPilot tier's harness, ``tests/ardupilot/conftest.py``)
and flies, for every path × wind × controller asked for, the tier's 3 m scenario: ``upath``
(``tests/ardupilot/scenarios/upath.toml``) or ``hover`` (the same take-off, a hold at the
take-off point for the U-path's duration). Winds (SIM_WIND_DIR 90: SIM_WIND_DIR is where the
wind comes *from*, SIM_Aircraft.cpp ``update_wind`` negates the vector; SIM_WIND_T 1 so that
the speed is not scaled down near the ground, ``WIND_NO_LIMIT`` in the harness):

* ``steady`` — SIM_WIND_SPD 5 m/s, SIM_WIND_TURB 1 m/s, set on the ground before take-off;
* ``gust`` — calm, then a step of SIM_WIND_SPD to 3 m/s ``--gust-at`` s into the mission
  (SITL's own low-pass makes it a ≈ 20-physics-step rise), no turbulence;
* ``calm`` — no wind: the floor the estimators leave.

Every row is one JSON line: the horizontal |truth (SIMSTATE) − reference| RMS and max over
the mission (and, for the gust, from the step on), the companion's voted estimate's
horizontal error against the truth (``est_rms_m``), the observer's estimate, the outcome. The same SIM_* values and
schedule for every controller; ArduPilot's turbulence comes from its own unseeded ``rand()``
stream, so its realisation is the same in distribution, not sample for sample.

    ARDUPILOT_SITL=../shared/ardupilot/bin/arducopter python scripts/ardupilot_wind_compare.py \\
        --paths hover upath --winds steady gust --controllers ardupilot ardupilot_ff obs_sta sta pid
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from tempfile import TemporaryDirectory

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import companion.app.attitude_pilot as attitude_pilot  # noqa: E402
import companion.app.position_pilot as position_pilot  # noqa: E402
from companion.app.live import run_live  # noqa: E402
from companion.control.controller_config import (  # noqa: E402
    OBSERVER_INPUTS, load_named_control_config,
)
from tests.ardupilot.conftest import (  # noqa: E402
    WIND_NO_LIMIT, ArduCopter, Mission, SimParams, land_and_disarm, param_schedule,
)
from tests.ardupilot.test_wind_ardupilot import (  # noqa: E402
    WIND_FROM_DEG, estimate_errors, estimate_stats, horizontal_errors, mission_rows, rms_max,
    scenario_for,
)

PATHS = ("hover", "upath")
WINDS = ("steady", "gust", "calm")
CONTROLLERS = ("ardupilot", "ardupilot_ff", "obs_sta", "sta", "pid")


def fly(copter: ArduCopter, sim: SimParams, path: str, wind: str, controller: str,
        args: argparse.Namespace) -> dict:
    """One flight; its JSON row."""
    sim.set("SIM_WIND_T", WIND_NO_LIMIT if not args.sqrt_wind else 0.0)
    sim.set("SIM_WIND_DIR", WIND_FROM_DEG)
    sim.set("SIM_WIND_SPD", 5.0 if wind == "steady" else 0.0)
    sim.set("SIM_WIND_TURB", 1.0 if wind == "steady" else 0.0)
    clock = Mission(sim)
    began = sim.boot_s
    if wind == "gust":
        param_schedule(clock, "mission", [(args.gust_at, "SIM_WIND_SPD", 3.0)])
    with TemporaryDirectory() as out:
        result = run_live(copter.url, scenario_for(path, controller, args.vehicle), out,
                          status=clock.status, max_duration_s=150)
        rows = mission_rows(Path(out) / "timeseries.csv")
    errors = horizontal_errors(rows)
    gust_t = None
    with sim._lock:
        echoes = [t for t, v in sim.echoes.get("SIM_WIND_SPD", [])
                  if abs(v - 3.0) < 1e-6 and t >= began]
    if wind == "gust" and echoes and clock.offset is not None:
        gust_t = clock.run_time(echoes[-1])
    rms, peak = rms_max(errors)
    row = {"path": path, "wind": wind, "controller": controller, "vehicle": args.vehicle,
           "speedup": args.speedup, "wind_type": "sqrt" if args.sqrt_wind else "no_limit",
           "ff_tau_s": args.ff_tau, "chattering_m_s2": args.chattering,
           "obs_sta_input": args.obs_sta_input,
           "rms_m": rms, "max_m": peak, "samples": len(errors),
           "est_rms_m": rms_max(estimate_errors(rows))[0],
           "outcome": result.summary["outcome"]}
    if gust_t is not None:
        row["gust_rms_m"], row["gust_max_m"] = rms_max([x for x in errors if x[0] >= gust_t])
    row.update(estimate_stats(rows, gust_t))
    land_and_disarm(sim)
    sim.set("SIM_WIND_SPD", 0.0)
    sim.set("SIM_WIND_TURB", 0.0)
    return row


def override_control_config(vehicle: str, tau_s: float | None, chattering: float | None,
                            obs_sta_input: str | None) -> None:
    """The pilots' config for this process with ``tau_s`` / the airframe rule's
    ``chattering`` and ``obs_sta_input`` replaced (the edge's config, as
    scripts/ardupilot_recovery_compare.py)."""
    config = load_named_control_config()
    if tau_s is not None:
        config = dataclasses.replace(config, ardupilot_ff=dataclasses.replace(
            config.ardupilot_ff, tau_s=tau_s))
    rules = dict(config.observer.airframes)
    if chattering is not None:
        rules[vehicle] = dataclasses.replace(rules[vehicle], chattering_m_s2=chattering)
    if obs_sta_input is not None:
        rules[vehicle] = dataclasses.replace(rules[vehicle], obs_sta_input=obs_sta_input)
    config = dataclasses.replace(config, observer=dataclasses.replace(
        config.observer, airframes=rules))
    position_pilot.load_named_control_config = lambda name="default": config
    attitude_pilot.load_named_control_config = lambda name="default": config


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", nargs="+", choices=PATHS, default=list(PATHS))
    parser.add_argument("--winds", nargs="+", choices=WINDS, default=list(WINDS))
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS,
                        default=list(CONTROLLERS))
    parser.add_argument("--vehicle", default="ardupilot_sitl_quad",
                        help="configs/vehicles/ name the companion flies with")
    parser.add_argument("--repeat", type=int, default=1, help="flights per row")
    parser.add_argument("--gust-at", type=float, default=4.0,
                        help="seconds into the mission of the 3 m/s step")
    parser.add_argument("--sqrt-wind", action="store_true",
                        help="keep SITL's SIM_WIND_T 0 (speed × sqrt(alt/60 m))")
    parser.add_argument("--speedup", type=float, default=2.0)
    parser.add_argument("--ff-tau", type=float, default=None,
                        help="override [ardupilot_ff] tau_s (s) for this run")
    parser.add_argument("--chattering", type=float, default=None,
                        help="override the vehicle's [observer.airframes] chattering_m_s2")
    parser.add_argument("--obs-sta-input", choices=OBSERVER_INPUTS, default=None,
                        help="override the vehicle's [observer.airframes] obs_sta_input")
    args = parser.parse_args()
    if (args.ff_tau, args.chattering, args.obs_sta_input) != (None, None, None):
        override_control_config(args.vehicle, args.ff_tau, args.chattering, args.obs_sta_input)
    copter = ArduCopter("quad", speedup=args.speedup)
    try:
        sim = SimParams(copter.serial1_url, lambda: copter.alive)
        sim.wait(lambda: sim.heartbeat is not None, 30)
        for _ in range(args.repeat):
            for path in args.paths:
                for wind in args.winds:
                    for controller in args.controllers:
                        print(json.dumps(fly(copter, sim, path, wind, controller, args)),
                              flush=True)
        sim.close()
    finally:
        copter.kill()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
