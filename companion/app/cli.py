"""The ``ftc`` command line (DESIGN.md "Contracts"): one subcommand per way of running.

Exit codes: 0 success; 1 the run completed but failed its own checks; 2 usage or config error
(the message names the file and key). Arguments are checked as they are parsed (their types
below: seeds, counts, positive numbers, signing keys, ``--out`` directories); then
:func:`main` turns the known input errors — :class:`~companion.config.InputError` (config
files, ``.parm`` files, summaries, logs: their loaders also turn a file that is not UTF-8 or
nests too deeply into one) and an OSError on a path the user gave — into exit 2 with a one-line
message. Anything else is a bug and keeps its traceback. Subcommands that drive
the simulator or the lab import ``sitl`` and ``lab`` lazily, so the deployable companion never
loads them.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from importlib.metadata import PackageNotFoundError, version
from typing import Any, TypeVar

from companion.config import InputError
from companion.estimation.filter_config import LINK_FILTERS
from companion.model.params import VEHICLES

EXIT_OK, EXIT_CHECKS_FAILED, EXIT_USAGE = 0, 1, 2
#: world seeds: what numpy's generators and a scenario's ``seed`` key accept
SEED_MAX = 2 ** 32 - 1

T = TypeVar("T")


def _argument_type(parse: Callable[[str], T]) -> Callable[[str], T]:
    """An argparse ``type`` from ``parse``: its ValueError becomes argparse's usage error
    (exit 2, ``argument --x: MESSAGE``), the message naming the value given."""

    @functools.wraps(parse)
    def checked(text: str) -> T:
        try:
            return parse(text)
        except ValueError as exc:
            message = str(exc)
            raise argparse.ArgumentTypeError(
                message if text in message else f"{text!r}: {message}") from None

    return checked


def _integer_in(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer in [lo, hi]."""

    @_argument_type
    def integer(text: str) -> int:
        value = int(text) if text.strip().lstrip("+-").isdecimal() else None
        if value is None or not lo <= value <= hi:
            raise ValueError(f"{text!r} is not an integer in [{lo}, {hi}]")
        return value

    return integer


_seed = _integer_in(0, SEED_MAX)
_count = _integer_in(1, 1_000_000)


@_argument_type
def _positive(text: str) -> float:
    """A finite number > 0 (speed-ups, durations)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{text!r} is not a finite number > 0, allowed (0, inf)")
    return value


@_argument_type
def _signing_key(text: str) -> bytes:
    """The key in file ``text`` (:func:`~companion.link.load_signing_key`)."""
    from companion.link import load_signing_key

    try:
        return load_signing_key(text)
    except OSError as exc:
        raise ValueError(f"{text}: cannot read ({exc.strerror}); a signing key file holds 32 "
                         "bytes, 64 hex digits or a passphrase") from None
    except ValueError as exc:
        raise ValueError(f"{exc}; a signing key file holds 32 bytes, 64 hex digits or a "
                         "passphrase") from None


@_argument_type
def _out_dir(text: str) -> Path:
    """A run or output directory (:func:`~companion.app.run_dir.check_out_dir`)."""
    from companion.app.run_dir import check_out_dir

    return check_out_dir(Path(text))


def _version() -> str:
    try:
        return version("ftc-companion")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _replay(args: argparse.Namespace) -> int:
    from companion.app.replay import replay

    result = replay(args.log, args.out, args.vehicle, _link_filters(args))
    metrics = result.summary["metrics"]
    print(f"ftc replay: {len(result.summary['events'])} events, false alarms "
          f"{metrics['false_alarms']}, wrong identifications {metrics['wrong_identifications']}, "
          f"voted position RMS vs truth {metrics['voter_error_rms_m']} m; "
          f"wrote {result.run_dir / 'summary.json'}")
    return EXIT_OK


def _ardupilot_script(args: argparse.Namespace) -> int:
    from companion.control.ardupilot_mixer import vehicle_table, write_files
    from companion.model.params import load_named_vehicle

    vehicle = load_named_vehicle(args.vehicle)
    table = vehicle_table(vehicle)
    if table is None:
        print(f"ftc ardupilot-script: --vehicle {args.vehicle}: no offline mixing table "
              "(allowed: modulo_x8)", file=sys.stderr)
        return EXIT_USAGE
    script, parm = write_files(vehicle, table, args.out)
    feasible = sum(e.feasible for e in table.entries.values())
    print(f"ftc ardupilot-script: {script} ({feasible} feasible entries + nominal, "
          f"{script.stat().st_size} bytes), {parm}")
    return EXIT_OK


def _bench_perception(args: argparse.Namespace) -> int:
    from lab import bench_perception

    return bench_perception.run(args.vehicle, args.duration)


def _bench_plant(args: argparse.Namespace) -> int:
    from lab import bench

    return bench.run(args.vehicle, args.duration, args.repeats, args.rotorpy_python)


def _sitl(args: argparse.Namespace) -> int:
    from companion.model.params import load_named_vehicle
    from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
    from sitl.server import Endpoint, SitlServer
    from sitl.vehicle.vehicle import SimVehicle, default_parm_files
    from sitl.world import World

    try:
        listen = Endpoint.parse(args.listen, ("tcp",))
        outs = [Endpoint.parse(url, ("udp",)) for url in args.out]
    except ValueError as exc:
        print(f"ftc sitl: {exc}", file=sys.stderr)
        return EXIT_USAGE
    wind = None
    if args.scenario is not None:
        from companion.app.scenario import load_scenario
        from sitl.wind import load_wind

        scenario = load_scenario(args.scenario)
        args.vehicle = args.vehicle or scenario.vehicle
        wind = None if scenario.wind is None else load_wind(scenario.wind)
    vehicle = load_named_vehicle(args.vehicle or "tarot650")
    world = World(vehicle, load_sensor_config(default_sensor_config_path()), seed=args.seed,
                  wind=wind)
    sim = SimVehicle(world, parm_files=[*default_parm_files(), *args.parm])
    try:
        server = SitlServer(sim, listen, outs, args.speedup)
    except OSError as exc:
        print(f"ftc sitl: cannot listen on {args.listen}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    with server:
        host, port = server.address or ("", 0)
        print(f"ftc sitl: {vehicle.name} (seed {args.seed}) on tcp:{host}:{port}"
              + "".join(f", udp out {u}" for u in args.out)
              + f", {args.speedup:g}x real time", flush=True)
        try:
            server.run(args.duration)
        except KeyboardInterrupt:
            pass
    return EXIT_OK


def _report_run(command: str, name: str, result) -> int:
    """Print a run's outcome and its checks; the exit code they mean."""
    summary = result.summary
    metrics = summary["metrics"]
    print(f"ftc {command}: {name}: {len(summary['events'])} events, detection latency "
          f"{metrics['detection_latency_s']} s, false alarms {metrics['false_alarms']}, "
          f"voted position RMS {metrics['voter_error_rms_m']} m, tracking RMS "
          f"{metrics['control_rms_m']} m (estimate vs reference)")
    for check in result.checks:
        verdict = {True: "pass", False: "FAIL", None: "n/a "}[check["passed"]]
        print(f"  [{verdict}] {check['check']}: {check['detail']}")
    print(f"ftc {command}: wrote {result.run_dir}")
    return EXIT_OK if result.passed else EXIT_CHECKS_FAILED


def _scenario(args: argparse.Namespace) -> int:
    from companion.app.scenario import load_scenario
    from lab.scenario_run import run_scenario

    scenario = load_scenario(args.file)
    result = run_scenario(scenario, args.out, args.seed, signing_key=args.signing_key)
    return _report_run("scenario", f"{scenario.name} (seed {result.summary['seed']})", result)


def _run(args: argparse.Namespace) -> int:
    from companion.app.live import run_live
    from companion.app.scenario import load_scenario
    from companion.faults.vocabulary import FaultError

    scenario = load_scenario(args.scenario)
    try:
        result = run_live(args.connect, scenario, args.out,
                          signing_key=args.signing_key,
                          allow_vehicle_faults=args.allow_vehicle_faults,
                          max_duration_s=args.max_duration, clock=args.clock,
                          status=lambda line: print(f"ftc run: {line}", flush=True),
                          link_filters=_link_filters(args))
    except (PermissionError, FaultError, ValueError) as exc:
        print(f"ftc run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return _report_run("run", scenario.name, result)


def _check(args: argparse.Namespace) -> int:
    import json

    from companion.app.check import print_report, run_check

    try:
        report = run_check(args.connect, args.vehicle, timeout_s=args.timeout,
                           window_s=args.window, signing_key=args.signing_key)
    except ValueError as exc:
        print(f"ftc check: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print_report(report)
    return EXIT_OK if report.ok else EXIT_CHECKS_FAILED


def _timeout_and_window(parser: argparse.ArgumentParser, measured: str) -> None:
    """``--timeout`` (wall s, the whole command) and ``--window`` (autopilot s ``measured``
    is taken over) of the commands that measure a connected vehicle (check, tune)."""
    parser.add_argument("--timeout", type=_positive, default=20.0, metavar="S",
                        help="wall seconds the whole command may take (default 20)")
    parser.add_argument("--window", type=_positive, default=3.0, metavar="S",
                        help=f"autopilot seconds {measured} is measured over (default 3)")


def _tune(args: argparse.Namespace) -> int:
    import json

    from companion.app.tune import run_tune

    try:
        tuning = run_tune(args.connect, args.name, args.vehicle,
                          chattering_m_s2=args.chattering, timeout_s=args.timeout,
                          window_s=args.window)
    except ValueError as exc:
        print(f"ftc tune: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(json.dumps(tuning.to_dict()) if args.json else tuning.toml(), end="\n" if args.json
          else "")
    for what in tuning.missing:
        print(f"ftc tune: missing {what}", file=sys.stderr)
    return EXIT_CHECKS_FAILED if tuning.missing else EXIT_OK


def _console(args: argparse.Namespace) -> int:
    from companion.app.console import run_console

    def ready(address: tuple[str, int] | None) -> None:
        if address is not None:
            print(f"ftc console: commands on tcp:{address[0]}:{address[1]}", flush=True)

    try:
        summary = run_console(args.connect, args.out, vehicle_name=args.vehicle,
                              allow_vehicle_faults=args.allow_vehicle_faults,
                              commands=args.commands, history_file=args.history, ready=ready,
                              link_filters=_link_filters(args))
    except ValueError as exc:
        print(f"ftc console: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"ftc console: {len(summary['events'])} events; wrote {args.out}")
    return EXIT_OK


def _demo(args: argparse.Namespace) -> int:
    from lab.demo import run_demo

    started = time.monotonic()
    result, report = run_demo(args.out, realtime=args.realtime)
    code = _report_run("demo", "U-path in wind, GPS1 jump, lidar1 offset", result)
    print(f"ftc demo: {time.monotonic() - started:.1f} s wall; the report: {report}")
    return code


def _report(args: argparse.Namespace) -> int:
    from companion.app.report import write_report

    report = write_report(args.run_dir)
    print(f"ftc report: wrote {report}")
    return EXIT_OK


def _reproduce_one(what: str, out: Path, args: argparse.Namespace,
                   progress: Callable[[str], None]) -> list[str]:
    """Run one group of experiments into ``out``; the names of the runs that failed checks."""
    if what == "perception":
        from lab.reproduce_perception import SCENARIOS, reproduce_perception

        tables = reproduce_perception(out, args.seed, progress)
        return [f"{name}/default" for name in SCENARIOS
                if not tables[name]["default"]["checks_passed"]]
    if what == "wind":
        from lab.reproduce_wind import reproduce_wind

        reproduce_wind(out, args.seed, progress)
        if args.sweep:
            from lab.wind_sweep import wind_sweep

            wind_sweep(out / "sweep", args.seed, progress=progress)
        return []
    from lab.reproduce_ftc import reproduce_ftc

    reproduce_ftc(out, trials=args.trials, seed=args.seed, progress=progress,
                  beyond=args.beyond)
    return []


def _reproduce(args: argparse.Namespace) -> int:
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    groups = ("perception", "wind", "ftc") if args.what == "all" else (args.what,)
    failed: list[str] = []
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn()) as bar:
        for what in groups:
            out = args.out / what if args.what == "all" else args.out
            task = bar.add_task(f"reproduce {what}", total=None)
            count = 0

            def progress(item: str, task=task, what=what) -> None:
                nonlocal count
                count += 1
                bar.update(task, description=f"reproduce {what} [{count}] {item}")

            failed += _reproduce_one(what, out, args, progress)
            bar.update(task, description=f"reproduce {what}: done ({count} runs)", total=1,
                       completed=1)
            from companion.app.report import write_tables_report

            print(f"ftc reproduce {what}: wrote {write_tables_report(out)}")
    if failed:
        print(f"ftc reproduce: checks failed: {', '.join(failed)}")
    return EXIT_CHECKS_FAILED if failed else EXIT_OK


def _with_progress(label: str, total: int, fly) -> dict | None:
    """``fly(progress)`` under a progress bar of ``total`` flights; None (the error printed)
    when it raises a usage error (a missing Dask, a bad value, an unwritable directory)."""
    from rich.progress import Progress

    try:
        with Progress() as bar:
            task = bar.add_task(label, total=total)
            return fly(lambda _record, done, _total: bar.update(task, completed=done))
    except (ImportError, ValueError, OSError) as exc:
        print(f"ftc campaign: {exc}", file=sys.stderr)
        return None


def _confusion(args: argparse.Namespace) -> int:
    from lab.confusion import confusion_campaign

    result = _with_progress(
        "confusion campaign", len(args.only or ()) or args.runs + args.fault_free,
        lambda progress: confusion_campaign(args.runs, args.fault_free, args.out,
                                            workers=args.workers, scheduler=args.scheduler,
                                            seed=args.seed, only=args.only, progress=progress))
    if result is None:
        return EXIT_USAGE
    stats = result["aggregate"]
    strong, free = stats["right_at_2x_or_more"], stats["fault_free"]
    print(f"ftc campaign: {stats['runs_ok']} flights ok, {stats['runs_failed']} failed; right "
          f"at >= 2x threshold {strong['right']}/{strong['n']}; fault-free wrong "
          f"identifications {free['wrong_identifications']}; wrote {args.out / 'report.md'}")
    return EXIT_CHECKS_FAILED if stats["runs_failed"] else EXIT_OK


def _campaign(args: argparse.Namespace) -> int:
    from lab.campaign import campaign
    from lab.variation import VariationRanges

    if (args.scenario is None) != args.confusion:
        print("ftc campaign: give a SCENARIO or --confusion (one of them)", file=sys.stderr)
        return EXIT_USAGE
    if args.confusion:
        return _confusion(args)
    try:
        vary = VariationRanges(tuple(args.fault_scale), args.fault_jitter,
                               args.wind_speed_jitter, args.wind_direction_jitter,
                               tuple(args.turbulence_scale))
    except ValueError as exc:
        print(f"ftc campaign: {exc}", file=sys.stderr)
        return EXIT_USAGE
    result = _with_progress(
        f"campaign {args.scenario}", args.runs,
        lambda progress: campaign(args.scenario, args.runs, args.out, workers=args.workers,
                                  scheduler=args.scheduler, seed=args.seed, vary=vary,
                                  duration_s=args.duration, progress=progress))
    if result is None:
        return EXIT_USAGE
    stats = result["aggregate"]
    print(f"ftc campaign: {stats['runs_ok']} runs ok, {stats['runs_failed']} failed; detection "
          f"rate {stats['detection_rate']}; wrote {args.out / 'campaign.json'}")
    return EXIT_CHECKS_FAILED if stats["runs_failed"] else EXIT_OK


def _add_link_filters(parser: argparse.ArgumentParser, default: str) -> None:
    """``--link-filters``: what the link's (or log's) GPS time stamps mean."""
    parser.add_argument("--link-filters", choices=(*LINK_FILTERS, "none"), default=default,
                        help="what the GPS time stamps mean (configs/filters/NAME.toml): "
                             "ardupilot (ArduPilot stamps a fix on reception, its receiver's "
                             "lag after the measurement — set the aircraft's lag in the file), "
                             "or none (stamped at the measurement: ftc sitl, our simulator's "
                             f"logs); default {default}")


def _link_filters(args: argparse.Namespace) -> str | None:
    """The ``--link-filters`` name, None for ``none``."""
    return None if args.link_filters == "none" else args.link_filters


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ftc",
        description="Fault-tolerant perception and control for ArduPilot multirotors, "
                    "with an ArduPilot-compatible simulator.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sitl = commands.add_parser(
        "sitl", help="run the simulated ArduCopter on the network (like ArduPilot SITL)",
        description="Run our ArduPilot-compatible simulated vehicle: MAVLink on a TCP listener "
                    "(up to 4 clients at once, each its own MAVLink channel, like ArduPilot SITL's "
                    "serial ports) and on UDP outputs. "
                    "MAVProxy, QGroundControl, MAVSDK and `ftc run` connect to it as to "
                    "ArduPilot SITL.")
    sitl.add_argument("--vehicle", default=None, choices=VEHICLES,
                      help="vehicle config (default: the scenario's, else tarot650)")
    sitl.add_argument("--scenario", default=None, metavar="FILE",
                      help="fly in this scenario's [wind] (and its vehicle); its faults are "
                           "injected by `ftc run --scenario FILE --allow-vehicle-faults` through "
                           "SIM_* parameters, as against ArduPilot SITL")
    sitl.add_argument("--listen", default="tcp:127.0.0.1:5760",
                      help="TCP listener, tcp:HOST:PORT (default tcp:127.0.0.1:5760, loopback only)")
    sitl.add_argument("--out", action="append", default=[], metavar="udp:HOST:PORT",
                      help="also send MAVLink to this UDP address and accept commands from it "
                           "(repeatable), e.g. udp:127.0.0.1:14550")
    sitl.add_argument("--speedup", type=_positive, default=1.0,
                      help="simulated seconds per wall-clock second (> 0, default 1)")
    sitl.add_argument("--seed", type=_seed, default=0, help="world seed (default 0)")
    sitl.add_argument("--duration", type=_positive, default=None,
                      help="stop after this many simulated seconds (default: run until Ctrl-C)")
    sitl.add_argument("--parm", action="append", default=[], metavar="FILE",
                      help="extra ArduPilot .parm file applied at boot after "
                           "configs/ardupilot/ftc_sensors.parm (repeatable)")
    sitl.set_defaults(handler=_sitl)

    replay = commands.add_parser(
        "replay", help="run the perception pipeline over a recorded .tlog",
        description="Replay a MAVLink log (ours or ArduPilot's) through the companion's link and "
                    "perception pipeline, offline; writes events.jsonl and summary.json (voted "
                    "position against the log's SIMSTATE truth, detection latencies from the "
                    "log's SIM_* fault parameter echoes).")
    replay.add_argument("log", type=Path, metavar="FILE.tlog", help="the MAVLink log")
    replay.add_argument("--out", type=_out_dir, required=True, metavar="DIR", help="run directory to write")
    replay.add_argument("--vehicle", default="tarot650", choices=VEHICLES,
                        help="vehicle model of the dynamic-model branch and motor order "
                             "(default tarot650; modulo_x8 for OctaQuad logs)")
    _add_link_filters(replay, "none")
    replay.set_defaults(handler=_replay)

    scenario = commands.add_parser(
        "scenario", help="fly one scenario in lockstep (simulator + companion, simulated time)",
        description="Fly a scenario file (configs/scenarios/README.md) in lockstep: the simulated "
                    "ArduCopter and the companion in one process, exchanging real MAVLink bytes "
                    "in simulated time. Writes the run directory (flight.tlog, timeseries.csv, "
                    "events.jsonl, summary.json). Exit 1 when the scenario's own checks fail.")
    scenario.add_argument("file", metavar="FILE", help="scenario file, or a name in configs/scenarios/")
    scenario.add_argument("--out", type=_out_dir, required=True, metavar="DIR", help="run directory to write")
    scenario.add_argument("--seed", type=_seed, default=None,
                          help="world seed (default: the scenario's `seed`, else 1)")
    scenario.add_argument("--signing-key", type=_signing_key, default=None, metavar="FILE",
                          help="MAVLink 2 signing key (32 bytes, 64 hex digits or a passphrase): "
                               "the companion gives it to the vehicle with SETUP_SIGNING and "
                               "signs everything; the vehicle then refuses unsigned commands")
    scenario.set_defaults(handler=_scenario)

    run = commands.add_parser(
        "run", help="fly a scenario live over MAVLink (ArduPilot, ArduPilot SITL or ftc sitl)",
        description="Fly a scenario live: connect to the autopilot, ask for its sensor streams, "
                    "set GUIDED, arm, take off, fly the trajectory with the scenario's controller "
                    "on the fault-tolerant perception's voted state, land. Writes the same run "
                    "directory as a lockstep run. On a lost link the companion stops its "
                    "setpoints and the vehicle's own failsafe takes over. Exit 1 when the "
                    "scenario's checks fail, 2 on a usage or config error.")
    run.add_argument("--connect", required=True, metavar="URL",
                     help="udp:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT, "
                          "/dev/DEVICE[,BAUD] — e.g. tcp:127.0.0.1:5760 for ftc sitl / SITL")
    run.add_argument("--scenario", required=True, metavar="FILE",
                     help="scenario file or name in configs/scenarios/")
    run.add_argument("--out", type=_out_dir, required=True, metavar="DIR", help="run directory to write")
    run.add_argument("--signing-key", type=_signing_key, default=None, metavar="FILE",
                     help="sign with this MAVLink 2 key from the start (the autopilot already "
                          "has it, e.g. set with MAVProxy's `signing setup`)")
    run.add_argument("--allow-vehicle-faults", action="store_true",
                     help="inject the scenario's [[vehicle_faults]] through SIM_* parameters "
                          "(only simulators have them; refused without this flag)")
    run.add_argument("--max-duration", type=_positive, default=600.0, metavar="S",
                     help="stop after this many seconds of run time whatever happens (default 600)")
    run.add_argument("--clock", choices=("autopilot", "wall"), default="autopilot",
                     help="the run's clock: the autopilot's time (default; right with ArduPilot "
                          "SITL's --speedup N), or the wall clock")
    _add_link_filters(run, "ardupilot")
    run.set_defaults(handler=_run)

    script = commands.add_parser(
        "ardupilot-script", help="write the Lua mixer script and parameter file for ArduPilot",
        description="Write DIR/scripts/ftc_mixer.lua (ArduPilot's dynamic motor matrix with the "
                    "offline mixing table's feasible and yaw-free entries, generated from "
                    "companion/control) and DIR/ftc_mixer.parm (FRAME_CLASS 17, SCR_ENABLE, "
                    "SERVOn_FUNCTION). The script loads the entry the companion asks for with PARAM_SET FTC_MIX.")
    script.add_argument("--vehicle", default="modulo_x8", choices=VEHICLES,
                        help="vehicle config (only modulo_x8 has a mixing table)")
    script.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="directory to write scripts/ftc_mixer.lua and ftc_mixer.parm in")
    script.set_defaults(handler=_ardupilot_script)

    check = commands.add_parser(
        "check", help="preflight check: does the autopilot give the companion what it needs?",
        description="Connect as the companion does, request its streams and report, per "
                    "stream, the rate received against the rate needed; both GPS (fix, "
                    "satellites), both rangefinders, both IMUs, the compasses, ESC telemetry; "
                    "firmware, frame (FRAME_CLASS/TYPE) against the vehicle config, "
                    "GUID_OPTIONS, signing, SIM_* (simulator or aircraft), the TIMESYNC clock "
                    "offset. Exit 0 when the companion can fly, 1 with what is missing and the "
                    "parameter that fixes it, 2 on a usage error. Never longer than --timeout.")
    check.add_argument("--connect", required=True, metavar="URL",
                       help="udp:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT, "
                            "/dev/DEVICE[,BAUD] — e.g. udp:127.0.0.1:14550 (Navio2), "
                            "/dev/serial0,921600 (Cube TELEM2)")
    check.add_argument("--vehicle", default="tarot650", choices=VEHICLES,
                       help="vehicle config the autopilot must match (default tarot650)")
    _timeout_and_window(check, "the stream rates")
    check.add_argument("--signing-key", type=_signing_key, default=None, metavar="FILE",
                       help="sign with this MAVLink 2 key (the autopilot has it)")
    check.add_argument("--json", action="store_true",
                       help="print the report as one JSON object instead of the table")
    check.set_defaults(handler=_check)

    tune = commands.add_parser(
        "tune", help="the wind observer's gains and the feed-forward's lag for a connected "
                     "vehicle",
        description="Measure what the observer's gain rule needs on the connected vehicle "
                    "(LOCAL_POSITION_NED's period on the autopilot's clock; PSC_VELXY_P and "
                    "PSC_VELXY_I) and print the [observer.airframes.NAME] and [ardupilot_ff] "
                    "lines for configs/control/default.toml (companion/app/tune.py). Exit 0, 1 "
                    "naming what could not be measured or read, 2 on a usage error.")
    tune.add_argument("--connect", required=True, metavar="URL",
                      help="as ftc check's --connect")
    tune.add_argument("--name", required=True,
                      help="the airframe's name in [observer.airframes] (its vehicle file's)")
    tune.add_argument("--vehicle", default="tarot650", choices=VEHICLES,
                      help="vehicle config to connect as (streams; default tarot650)")
    tune.add_argument("--chattering", type=_positive, default=0.1, metavar="A",
                      help="chattering allowed, m/s^2 peak to peak (default 0.1, (0, 10])")
    _timeout_and_window(tune, "LOCAL_POSITION_NED's period")
    tune.add_argument("--json", action="store_true", help="one JSON object instead of TOML")
    tune.set_defaults(handler=_tune)

    console = commands.add_parser(
        "console", help="live dashboard + fault-injection console against a running vehicle",
        description="Watch the companion's fault-tolerant perception on a live vehicle (ftc "
                    "sitl, ArduPilot SITL or an aircraft) and inject faults, wind and mode "
                    "changes from a command line (`help` lists the commands). The companion only "
                    "monitors: the operator flies. Faults the vehicle simulates go through its "
                    "SIM_* parameters (PARAM_SET), the others into the companion. Writes a run "
                    "directory with console.jsonl, the operator's commands and their results.")
    console.add_argument("--connect", required=True, metavar="URL",
                         help="udp:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT, "
                              "/dev/DEVICE[,BAUD] — e.g. tcp:127.0.0.1:5760 for ftc sitl / SITL")
    console.add_argument("--vehicle", default="tarot650", choices=VEHICLES,
                         help="vehicle model of the dynamic-model branch and motor numbering "
                              "(default tarot650)")
    console.add_argument("--allow-vehicle-faults", action="store_true",
                         help="inject vehicle-side faults through SIM_* even when the autopilot "
                              "does not answer a SIM_* parameter read (i.e. looks like a real "
                              "aircraft); refused without this flag")
    console.add_argument("--commands", default=None, metavar="tcp:127.0.0.1:PORT",
                         help="read commands from this loopback TCP socket (one client at a "
                              "time, replies sent back) instead of stdin; non-loopback "
                              "addresses are refused")
    console.add_argument("--history", type=Path, default=None, metavar="FILE",
                         help="readline history file (default ~/.ftc_console_history)")
    console.add_argument("--out", type=_out_dir, default=Path("runs/console"), metavar="DIR",
                         help="run directory to write (default runs/console)")
    _add_link_filters(console, "ardupilot")
    console.set_defaults(handler=_console)

    demo = commands.add_parser(
        "demo", help="watch a fault-tolerant flight: simulator + companion, GPS and lidar faults",
        description="Fly the demo scenario (configs/scenarios/demo.toml) in lockstep on the "
                    "Tarot 650: take-off, the U-path in 3 m/s wind flown by the observer-based "
                    "STA through SET_ATTITUDE_TARGET, a 5 m GPS1 jump and later a lidar1 offset "
                    "detected, identified and recovered — on a live dashboard — then landing. "
                    "Writes the run directory and its report. No ArduPilot, no network.")
    demo.add_argument("--out", type=_out_dir, default=Path("runs/demo"), metavar="DIR",
                      help="run directory to write (default runs/demo)")
    demo.add_argument("--realtime", action="store_true",
                      help="pace the simulation to the wall clock (default: as fast as it goes)")
    demo.set_defaults(handler=_demo)

    report = commands.add_parser(
        "report", help="(re)draw a run directory's plots and report.md",
        description="Read a run directory's summary.json and timeseries.csv and write its PNG "
                    "figures (thesis style) and report.md.")
    report.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run directory")
    report.set_defaults(handler=_report)

    reproduce = commands.add_parser(
        "reproduce", help="re-run the thesis's experiments and write tables and plots",
        description="Re-run a group of the thesis's experiments (SPEC §8) in lockstep and write "
                    "tables.md / tables.json with the thesis's values beside ours, and the plots.")
    reproduce.add_argument("what", choices=("perception", "wind", "ftc", "all"),
                           help="perception: the four experiments of thesis ch6 (Tarot 650); "
                                "wind: the circles and rectangle of ch4 (DJI S500); ftc: the "
                                "X8's motor failures of ch5; all: the three, into DIR/NAME")
    reproduce.add_argument("--out", type=_out_dir, required=True, metavar="DIR", help="output directory")
    reproduce.add_argument("--seed", type=_seed, default=1, help="world seed (default 1)")
    reproduce.add_argument("--trials", type=_count, default=10,
                           help="ftc: seeded trials per strategy (default 10, as the thesis)")
    reproduce.add_argument("--beyond", action="store_true",
                           help="ftc: also partial, simultaneous, bottom-motor, windy and "
                                "infeasible failures (beyond the thesis)")
    reproduce.add_argument("--sweep", action="store_true",
                           help="wind: also the wind sweep 0-8 m/s (beyond the thesis; long)")
    reproduce.set_defaults(handler=_reproduce)

    camp = commands.add_parser(
        "campaign", help="N seeded variations of a scenario on a process pool or Dask",
        description="Fly N seeded variations of a scenario (world seed, fault magnitude and "
                    "start, wind) in lockstep on a local process pool, or on a Dask cluster "
                    "with --scheduler (pip install 'ftc-companion[dask]'), and aggregate "
                    "detection rate, false alarms, latency distribution and tracking RMS into "
                    "campaign.json (runs.jsonl as they finish) and plots. Exit 1 if a run failed.")
    camp.add_argument("scenario", metavar="SCENARIO", nargs="?", default=None,
                      help="scenario file or name (not with --confusion)")
    camp.add_argument("--confusion", action="store_true",
                      help="instead: the perception's confusion matrix over --runs random "
                           "faults of the whole vocabulary and --fault-free flights "
                           "(lab/confusion.py; report.md, confusion.json)")
    camp.add_argument("--fault-free", type=_integer_in(0, 100_000), default=0, metavar="N",
                      help="with --confusion: fault-free flights after the fault flights "
                           "(default 0)")
    camp.add_argument("--only", type=_integer_in(0, 10_000_000), action="append",
                      default=None, metavar="K",
                      help="with --confusion: fly only flight K of that campaign (repeatable)")
    camp.add_argument("--runs", type=_integer_in(0, 1_000_000), required=True, metavar="N",
                      help="number of runs (with --confusion: of fault flights)")
    camp.add_argument("--workers", type=_count, default=2, metavar="K",
                      help="local worker processes (default 2; ignored with --scheduler)")
    camp.add_argument("--scheduler", default=None, metavar="URL",
                      help="Dask scheduler, e.g. tcp://HOST:8786 (the workers need "
                           "ftc-companion installed and --out on shared storage)")
    camp.add_argument("--out", type=_out_dir, required=True, metavar="DIR", help="output directory")
    camp.add_argument("--seed", type=_seed, default=0, help="campaign seed (default 0)")
    camp.add_argument("--duration", type=_positive, default=None, metavar="S",
                      help="override the scenario's duration_s")
    camp.add_argument("--fault-scale", type=float, nargs=2, default=(0.8, 1.2),
                      metavar=("LO", "HI"), help="fault magnitude factor range (default 0.8 1.2)")
    camp.add_argument("--fault-jitter", type=float, default=1.0, metavar="S",
                      help="± jitter of each fault's start (default 1 s)")
    camp.add_argument("--wind-speed-jitter", type=float, default=0.5, metavar="M_S",
                      help="± jitter of the steady wind speed (default 0.5 m/s)")
    camp.add_argument("--wind-direction-jitter", type=float, default=30.0, metavar="DEG",
                      help="± jitter of the wind direction (default 30°)")
    camp.add_argument("--turbulence-scale", type=float, nargs=2, default=(0.5, 1.5),
                      metavar=("LO", "HI"), help="turbulence intensity factor range (default 0.5 1.5)")
    camp.set_defaults(handler=_campaign)

    bench = commands.add_parser("bench", help="measure the speed of a component")
    which = bench.add_subparsers(dest="bench", metavar="WHAT", required=True)
    plant = which.add_parser(
        "plant", help="simulator steps per second (plant + all sensors)",
        description="Simulator steps per second: a hover of the world (plant + all sensors) at "
                    "400 Hz, optionally beside RotorPy run in another venv. Ends with a JSON line.")
    plant.add_argument("--vehicle", default="tarot650", choices=VEHICLES,
                       help="vehicle config (default tarot650)")
    plant.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    plant.add_argument("--repeats", type=int, default=3, help="runs; the best is reported (default 3)")
    plant.add_argument("--rotorpy-python", default=os.environ.get("FTC_ROTORPY_PYTHON"),
                       help="python of a venv with rotorpy installed, to run RotorPy's hover beside "
                            "ours (default $FTC_ROTORPY_PYTHON; skipped when unset)")
    plant.set_defaults(handler=_bench_plant)
    perception = which.add_parser(
        "perception", help="perception cost per IMU sample (both KFs, DM, voter, detector)",
        description="Time the perception pipeline per IMU sample (CPU time) over a recorded "
                    "simulator hover; print the headroom at the companion's IMU rate (the "
                    "RAW_IMU rate it requests), here and on a Raspberry Pi 4 (CPU ratio from "
                    "a published n-body run, lab/bench_perception.py). Ends with a JSON line "
                    "{perception_us_median, perception_us_p99, headroom, pi4_headroom, ...}.")
    perception.add_argument("--vehicle", default="tarot650", choices=VEHICLES,
                            help="vehicle config (default tarot650)")
    perception.add_argument("--duration", type=float, default=20.0,
                            help="simulated seconds of hover to replay (default 20)")
    perception.set_defaults(handler=_bench_perception)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: the process's arguments) and run the subcommand."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    try:
        return args.handler(args)
    except InputError as exc:
        print(f"ftc {args.command}: {exc}", file=sys.stderr)
    except OSError as exc:
        if not _given_path(exc.filename, args):
            raise
        print(f"ftc {args.command}: {exc.filename}: {exc.strerror}", file=sys.stderr)
    return EXIT_USAGE


def _given_path(filename: Any, args: argparse.Namespace) -> bool:
    """Whether ``filename`` (of an OSError) is a path the user gave, or inside one."""
    if not isinstance(filename, (str, bytes, os.PathLike)):
        return False
    failed = Path(os.fsdecode(filename)).absolute()
    given = [v for value in vars(args).values()
             for v in (value if isinstance(value, list) else [value])
             if isinstance(v, (str, Path))]
    return any(failed == Path(v).absolute() or Path(v).absolute() in failed.parents
               for v in given)


if __name__ == "__main__":
    sys.exit(main())
