"""One U-path on real ArduCopter SITL with a sensor fault, under a chosen recovery action.

The rows of README.md's "Recovery through ArduPilot" table: boots ``ARDUPILOT_SITL`` (the
real-ArduPilot tier's harness, ``tests/ardupilot/conftest.py``), flies
``tests/ardupilot/scenarios/upath.toml`` with ``run_live``, sets the fault 4 s into the mission
and clears it 8 s later — ``--fault gps``: SIM_GPSn_GLTCH of ``--metres`` north-east;
``--fault lidar``: SIM_SONAR_POS_Z = ``--metres`` (both simulated rangefinders read that much
short: SITL has one rangefinder value for all instances); ``--fault lidar1``: lidar1 reads
``--metres`` short at the companion's reception only (a companion-side fault: ArduPilot's
rangefinder is healthy) — with EK3_SRC1_POSZ = ``--posz`` set before the flight, and prints
one JSON line: the horizontal |truth (SIMSTATE) − reference| max and RMS over the mission, the
true altitude's largest departure (SIM_STATE, m) from its mean over the mission's first 3.5 s,
the longest wall-clock gap between the companion's set-points (a starved companion), the
events after the fault.

    ARDUPILOT_SITL=../shared/ardupilot/bin/arducopter python scripts/ardupilot_recovery_compare.py \\
        --metres 3 --receiver 1 --switch no --correct always
    ... --fault lidar --metres 1 --posz 2 --height-source no
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from tempfile import TemporaryDirectory

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import companion.app.core as core  # noqa: E402
from companion.app.autopilot_recovery import CORRECT_WHEN, load_named_recovery_config  # noqa: E402
from companion.app.live import run_live  # noqa: E402
from companion.app.scenario import load_scenario  # noqa: E402
from companion.faults import Fault  # noqa: E402
from tests.ardupilot.conftest import ArduCopter, Mission, SimParams, land_and_disarm  # noqa: E402
from tests.ardupilot.test_flights import _glitch_params  # noqa: E402
from tests.ardupilot.test_recovery import (_starved, _tracking, altitude_departure,  # noqa: E402
                                           record_altitude)

WIND = (("SIM_WIND_SPD", 5.0), ("SIM_WIND_DIR", 90.0), ("SIM_WIND_TURB", 1.0))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fault", choices=("gps", "lidar", "lidar1"), default="gps")
    parser.add_argument("--metres", type=float, default=3.0, help="fault size (0: none)")
    parser.add_argument("--posz", type=int, choices=(1, 2), default=1,
                        help="EK3_SRC1_POSZ (1 barometer, 2 rangefinder)")
    parser.add_argument("--height-source", choices=("yes", "no"), default="yes",
                        help="height_source (configs/recovery/default.toml)")
    parser.add_argument("--receiver", type=int, choices=(1, 2), default=1)
    parser.add_argument("--switch", choices=("yes", "no"), default="yes",
                        help="switch_receiver (configs/recovery/default.toml)")
    parser.add_argument("--correct", choices=CORRECT_WHEN, default="when_not_switched")
    parser.add_argument("--controller", default="ardupilot")
    parser.add_argument("--wind", action="store_true", help="SIM_WIND 5 m/s from 90°, 1 m/s turb")
    parser.add_argument("--link-filters", choices=("ardupilot", "none"), default="ardupilot",
                        help="configs/filters/NAME.toml over the filters (none: GPS fixes "
                        "taken as measured at their stamp, as before the receiver lag)")
    parser.add_argument("--speedup", type=float, default=2.0)
    parser.add_argument("--keep", type=Path, help="keep the run directory here")
    args = parser.parse_args()
    config = dataclasses.replace(load_named_recovery_config(), switch_receiver=args.switch == "yes",
                                 correct_targets=args.correct,
                                 height_source=args.height_source == "yes")
    core.load_named_recovery_config = lambda name="default": config   # the edge's config
    copter = ArduCopter("quad", speedup=args.speedup)
    try:
        sim = SimParams(copter.serial1_url, lambda: copter.alive)
        sim.wait(lambda: sim.heartbeat is not None, 30)
        for name, value in (WIND if args.wind else ()) + (("EK3_SRC1_POSZ", args.posz),):
            sim.set(name, value)
        record_altitude(sim)
        scenario = load_scenario(ROOT / "tests" / "ardupilot" / "scenarios" / "upath.toml")
        scenario = dataclasses.replace(
            scenario, controller=args.controller,
            checks=dataclasses.replace(scenario.checks, max_false_alarms=10_000))
        clock, marks = Mission(sim), {}

        fault = {"gps": _glitch_params(args.receiver, args.metres),
                 "lidar": (("SIM_SONAR_POS_Z", args.metres),), "lidar1": ()}[args.fault]
        if args.fault == "lidar1":
            scenario = dataclasses.replace(scenario, companion_faults=(
                Fault("lidar1", "offset", (-args.metres,), start=4.0, end=12.0),))

        def glitch(key: str, on: bool) -> None:
            for name, value in fault:
                marks.setdefault(key, sim.set(name, value if on else 0.0))
        if fault and args.metres > 0:
            clock.at_phase("mission", 4.0, lambda: glitch("on", True))
            clock.at_phase("mission", 12.0, lambda: glitch("off", False))
        with TemporaryDirectory() as scratch:
            out = args.keep or Path(scratch)
            result = run_live(copter.url, scenario, out, status=clock.status, max_duration_s=150,
                              link_filters=None if args.link_filters == "none"
                              else args.link_filters)
            errors = [e for _, e in _tracking(out)]
            starved = _starved(out)
        on = (clock.run_time(marks["on"]) if "on" in marks
              else clock.phases.get("mission", 0.0) + 4.0)   # the fault's start (run s)
        print(json.dumps({
            "fault": args.fault, "posz": args.posz, "height_source": args.height_source,
            "alt_departure_m": round(altitude_departure(sim, clock), 3),
            "metres": args.metres, "receiver": args.receiver, "switch": args.switch,
            "correct": args.correct, "controller": args.controller, "wind": args.wind,
            "link_filters": args.link_filters,
            "max_m": round(max(errors), 3),
            "rms_m": round(math.sqrt(sum(e * e for e in errors) / len(errors)), 3),
            "outcome": result.summary["outcome"], **starved,
            "events": [(e["kind"], e.get("sensor"), e.get("action"), round(e["t"] - on, 2))
                       for e in result.summary["events"]]}))
        land_and_disarm(sim)
        sim.close()
    finally:
        copter.kill()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
