"""Scenario files (``configs/scenarios/NAME.toml``; format: ``configs/scenarios/README.md``).

This module owns :class:`Scenario` and :func:`load_scenario`: a vehicle, a take-off, a
trajectory, the faults at the companion's reception and inside the vehicle, a wind, which
controller flies it and the checks the run must pass. Times are seconds from the scenario's
t = 0, the moment the vehicle has reached its take-off altitude and settled. Positions are
local NED (m) about the take-off point. The ``[wind]`` table is kept as it is for the simulator
(``sitl.wind.load_wind`` validates it; the companion never imports the simulator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.config import ConfigError, ConfigTable, load_toml
from companion.control.trajectory import Circle, Hold, Offset, Setpoints, Trajectory, Waypoints
from companion.estimation.perception_config import perception_config_names
from companion.faults import Fault
from companion.faults.vocabulary import (MOTOR_KINDS, SOFTWARE_KINDS, TARGETS,
                                         faults_from_tables, motor_index)
from companion.model.params import VEHICLES, VehicleParams, config_dir, load_named_vehicle

#: who flies the trajectory: ArduPilot's own position controller fed position targets (plain,
#: or with the wind observer's acceleration feed-forward), or one of our position controllers
#: through SET_ATTITUDE_TARGET (companion/control)
CONTROLLERS = ("ardupilot", "ardupilot_ff", "obs_sta", "sta", "adaptive_sta", "pid")
TRAJECTORIES = ("hold", "waypoints", "setpoints", "circle")
EVENT_KINDS = ("detected", "isolated", "identified", "recovered")
#: how a run may end (``[expect] outcome``; companion/app/session.py computes the run's)
OUTCOMES = ("landed", "fallback", "link_lost", "vehicle_disarmed", "pilot_takeover")


@dataclass(frozen=True)
class Expectation:
    """One event the run must produce (``[[expect.events]]``): its kind and, when given, the
    branch / fault / sensor it names, no later than ``within_s`` after the first fault's start."""

    kind: str
    within_s: float
    branch: str | None = None
    fault: str | None = None
    sensor: str | None = None

    def matches(self, event: dict[str, Any]) -> bool:
        """Whether ``event`` (a summary.json event) is of this kind and names the same things."""
        return event.get("kind") == self.kind and all(
            want is None or event.get(key) == want
            for key, want in (("branch", self.branch), ("fault", self.fault),
                              ("sensor", self.sensor)))


@dataclass(frozen=True)
class Checks:
    """The run's own pass/fail checks (``[expect]``); a failed check makes ``ftc scenario``
    exit with code 1. ``outcome``: how the run must end (:data:`OUTCOMES`; a run that ends
    otherwise — a fallback, a lost link, a vehicle not landed — fails).
    ``max_wrong_identifications``: identifications, at any time of the run, of a branch,
    sensor or fault class that was not faulted then (companion/app/summary.py,
    ``wrong_identifications``)."""

    events: tuple[Expectation, ...] = ()
    max_false_alarms: int = 0
    max_wrong_identifications: int = 0
    max_voter_error_rms_m: float = math.inf
    outcome: str = "landed"


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file (module docstring)."""

    name: str
    description: str
    source: Path
    vehicle: str
    duration_s: float
    controller: str
    perception: str
    takeoff_altitude_m: float
    settle_s: float
    trajectory: Trajectory
    companion_faults: tuple[Fault, ...]
    vehicle_faults: tuple[Fault, ...]
    wind: ConfigTable | None   # validated by the simulator (sitl.wind.load_wind)
    checks: Checks
    seed: int = 1

    @property
    def first_fault_s(self) -> float | None:
        """When the first injected fault starts (scenario time, s); None without faults."""
        starts = [f.start for f in self.companion_faults + self.vehicle_faults]
        return min(starts) if starts else None


def scenarios_dir() -> Path:
    return config_dir() / "scenarios"


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file by path, or by name in ``configs/scenarios/``."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return path
    return scenarios_dir() / f"{name_or_path}.toml"


def trajectory_from_table(t: ConfigTable, altitude_m: float) -> Trajectory:
    """The trajectory of a scenario's ``[trajectory]`` table (README), at ``altitude_m``."""
    kind = t.string("kind", TRAJECTORIES)
    yaw = math.radians(t.number("yaw_deg", -360, 360, default=0.0))
    start_s = t.number("start_s", 0, 3600, default=0.0)
    down = -altitude_m

    def points(key: str) -> list[list[float]]:
        """[north, east] points at the take-off altitude, or [north, east, down]."""
        return [[*p, down] if len(p) == 2 else list(p)
                for p in t.vectors(key, (2, 3), -10_000, 10_000)]

    if kind == "hold":
        north, east = t.vector("position_ne", 2, -10_000, 10_000, default=(0.0, 0.0))
        trajectory: Trajectory = Hold((north, east, down), yaw)
    elif kind == "waypoints":
        trajectory = Waypoints(points("points"), t.number("speed_m_s", 0, 20, lo_open=True),
                               t.number("dwell_s", 0, 600, default=0.0), yaw)
    elif kind == "setpoints":
        trajectory = Setpoints(points("points"), t.number("hold_s", 0, 600, lo_open=True), yaw)
    else:
        center_n, center_e = t.vector("center_ne", 2, -10_000, 10_000)
        start_n, start_e = t.vector("start_ne", 2, -10_000, 10_000, default=(0.0, 0.0))
        if math.hypot(center_n - start_n, center_e - start_e) < 0.1:
            raise t.error("center_ne", "the centre must be at least 0.1 m from start_ne")
        trajectory = Circle((center_n, center_e, down), (start_n, start_e, down),
                            t.number("speed_m_s", 0, 20, lo_open=True),
                            t.number("turns", 0, 100, lo_open=True, default=1.0),
                            t.number("ramp_s", 0, 60, default=3.0),
                            t.boolean("clockwise", default=True), yaw)
    t.finish()
    return Offset(trajectory, start_s)


def _faults(root: ConfigTable, key: str, vehicle: VehicleParams) -> tuple[Fault, ...]:
    """The ``[[key]]`` faults, each where it acts and, on a motor, on one ``vehicle`` has."""
    faults = faults_from_tables(root.tables(key))
    n_motors = vehicle.n_motors
    for i, fault in enumerate(faults):
        motor = fault.kind in MOTOR_KINDS
        software = fault.kind in SOFTWARE_KINDS
        if key == "faults" and motor:
            raise root.error(f"{key}[{i}].target", f"{fault.target!r}: motor faults act inside "
                             "the vehicle; put them in [[vehicle_faults]]")
        if TARGETS[fault.target].kinds == MOTOR_KINDS and motor_index(fault.target) >= n_motors:
            raise root.error(f"{key}[{i}].target", f"{fault.target!r}: the {vehicle.name} has "
                             f"{n_motors} motors, allowed motor1..motor{n_motors}")
        if key == "vehicle_faults" and software:
            raise root.error(f"{key}[{i}].target", f"{fault.target!r}: estimator faults act in "
                             "the companion; put them in [[faults]]")
    return faults


def _checks(table: ConfigTable | None) -> Checks:
    if table is None:
        return Checks()
    events = []
    for e in table.tables("events"):
        events.append(Expectation(
            e.string("kind", EVENT_KINDS), e.number("within_s", 0, 3600, lo_open=True),
            e.string("branch", ("B1", "B2", "DM"), default=None) if e.has("branch") else None,
            e.string("fault", ("hardware", "software"), default=None) if e.has("fault") else None,
            e.string("sensor") if e.has("sensor") else None))
        e.finish()
    checks = Checks(tuple(events), table.integer("max_false_alarms", 0, 10_000, default=0),
                    table.integer("max_wrong_identifications", 0, 10_000, default=0),
                    table.number("max_voter_error_rms_m", 0, 1000, lo_open=True)
                    if table.has("max_voter_error_rms_m") else math.inf,
                    table.string("outcome", OUTCOMES, default="landed"))
    table.finish()
    return checks


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario; any bad or unknown key raises a ConfigError naming the
    file, the key and what is allowed."""
    path = scenario_path(name_or_path)
    if not path.is_file():
        available = ", ".join(sorted(p.stem for p in scenarios_dir().glob("*.toml")))
        raise ConfigError(str(path), "(file)", f"no such scenario; available: {available}")
    root = load_toml(path)
    if root.has("ftc"):
        raise root.error("ftc", "an octorotor FTC scenario: its FTC strategy is the vehicle's "
                         "own inner loop, flown by lab/ftc_flight.py — run it with "
                         "`ftc reproduce ftc`")
    takeoff = root.section("takeoff")
    altitude = takeoff.number("altitude_m", 0.5, 100)
    settle = takeoff.number("settle_s", 0, 120, default=5.0)
    takeoff.finish()
    wind = root.table("wind", optional=True)
    vehicle = root.string("vehicle", VEHICLES)
    vehicle_params = load_named_vehicle(vehicle)
    scenario = Scenario(
        name=root.string("name"),
        description=root.string("description", default=""),
        source=path,
        vehicle=vehicle,
        duration_s=root.number("duration_s", 0, 3600, lo_open=True),
        controller=root.string("controller", CONTROLLERS, default="ardupilot"),
        perception=root.string("perception", perception_config_names(), default="default"),
        takeoff_altitude_m=altitude,
        settle_s=settle,
        trajectory=trajectory_from_table(root.section("trajectory"), altitude),
        companion_faults=_faults(root, "faults", vehicle_params),
        vehicle_faults=_faults(root, "vehicle_faults", vehicle_params),
        wind=wind,
        checks=_checks(root.table("expect", optional=True)),
        seed=root.integer("seed", 0, 2 ** 32 - 1, default=1),
    )
    root.finish()
    return scenario
