"""The ``ftc`` command line (DESIGN.md "Contracts"): one subcommand per way of running.

Exit codes: 0 success; 1 the run completed but failed its own checks; 2 usage or config error
(the message names the file and key). Subcommands that drive the simulator import ``sitl``
lazily, so the deployable companion never loads it.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import PackageNotFoundError, version

from companion.config import ConfigError

EXIT_OK, EXIT_CHECKS_FAILED, EXIT_USAGE = 0, 1, 2


def _version() -> str:
    try:
        return version("ftc-companion")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _bench_plant(args: argparse.Namespace) -> int:
    from sitl import bench

    return bench.run(args.vehicle, args.duration, args.repeats, args.rotorpy_python)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ftc",
        description="Fault-tolerant perception and control for ArduPilot multirotors, "
                    "with an ArduPilot-compatible simulator.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    bench = commands.add_parser("bench", help="measure the speed of a component")
    which = bench.add_subparsers(dest="bench", metavar="WHAT", required=True)
    plant = which.add_parser(
        "plant", help="simulator steps per second (plant + all sensors)",
        description="Simulator steps per second: a hover of the world (plant + all sensors) at "
                    "400 Hz, optionally beside RotorPy run in another venv. Ends with a JSON line.")
    plant.add_argument("--vehicle", default="tarot650", choices=("tarot650", "dji_s500", "modulo_x8"),
                       help="vehicle config (default tarot650)")
    plant.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    plant.add_argument("--repeats", type=int, default=3, help="runs; the best is reported (default 3)")
    plant.add_argument("--rotorpy-python", default=os.environ.get("FTC_ROTORPY_PYTHON"),
                       help="python of a venv with rotorpy installed, to run RotorPy's hover beside "
                            "ours (default $FTC_ROTORPY_PYTHON; skipped when unset)")
    plant.set_defaults(handler=_bench_plant)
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
    except ConfigError as exc:
        print(f"ftc: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
