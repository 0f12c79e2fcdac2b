"""``ftc scenario FILE``: one scenario flown in lockstep — the simulated ArduCopter and the
companion in one process, in simulated time, exchanging real MAVLink bytes (DESIGN.md).

This module owns :func:`run_scenario`: it builds the seeded world (vehicle, sensors, the
scenario's ``[wind]``), the simulated vehicle behind a :class:`~sitl.lockstep.LockstepLink`,
the companion's :class:`~companion.link.ArduPilotLink` and :class:`~companion.app.core.Companion`,
and steps them at the physics rate until the companion has landed. The scenario's
``[[vehicle_faults]]`` are put into the world's fault schedule at scenario τ = 0 (the companion's
``t0``), shifted to run time. It writes the run directory (:mod:`companion.app.run_dir`), scores
the run against the simulator's truth (:mod:`companion.app.summary`) and evaluates the
scenario's checks.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from companion.app.attitude_pilot import AttitudePilot
from companion.app.core import Companion, CoreConfig, Phase
from companion.app.run_dir import RunDirectory, perception_row
from companion.app.scenario import Scenario
from companion.app.summary import ErrorLog, build_summary, evaluate_checks
from companion.link import ArduPilotLink
from companion.model.frames import euler_from_quat
from companion.model.params import load_named_vehicle
from sitl.lockstep import LockstepLink
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.vehicle import SimVehicle
from sitl.wind import load_wind
from sitl.world import World

#: the streams the companion asks for (Hz): duplicated IMUs/compasses, GPS, rangefinders,
#: motor outputs and ESC telemetry
STREAMS = {"RAW_IMU": 50, "SCALED_IMU2": 50, "GPS_RAW_INT": 5, "GPS2_RAW": 5,
           "DISTANCE_SENSOR": 20, "SERVO_OUTPUT_RAW": 25, "ESC_TELEMETRY_1_TO_4": 10,
           "ESC_TELEMETRY_5_TO_8": 10}
TAKEOFF_TIMEOUT_S = 60.0       # waiting, arming and climbing must finish within this
LAND_TIMEOUT_S = 30.0          # after the mission, the vehicle must be down within this


@dataclass
class RunResult:
    summary: dict
    checks: list[dict]
    run_dir: Path

    @property
    def passed(self) -> bool:
        return all(c["passed"] for c in self.checks)


def run_scenario(scenario: Scenario, out_dir: str | Path, seed: int | None = None, *,
                 controller_factory: Callable | None = None,
                 core_config: CoreConfig = CoreConfig()) -> RunResult:
    """Fly ``scenario`` in lockstep with ``seed`` (default: the scenario's); write ``out_dir``.

    Controllers other than ``ardupilot`` fly through :class:`~companion.app.attitude_pilot.AttitudePilot`
    (SET_ATTITUDE_TARGET), built by ``controller_factory(vehicle, scenario)`` (default: the
    scenario's controller with ``configs/control/default.toml``).
    """
    seed = scenario.seed if seed is None else seed
    vehicle = load_named_vehicle(scenario.vehicle)
    sensors = load_sensor_config(default_sensor_config_path())
    wind = None if scenario.wind is None else load_wind(scenario.wind)
    world = World(vehicle, sensors, wind=wind, seed=seed)
    sim = SimVehicle(world)
    lockstep = LockstepLink(sim)
    run = RunDirectory(out_dir)
    link = ArduPilotLink(lockstep, servo_map=vehicle.servo_map, recorder=run.tlog)
    link.request_streams({k: v for k, v in STREAMS.items()
                          if vehicle.n_motors > 4 or not k.endswith("5_TO_8")})
    factory = controller_factory or (lambda v, s: AttitudePilot(v, s.controller))
    controller = None if scenario.controller == "ardupilot" else factory(vehicle, scenario)
    core = Companion(vehicle, scenario, config=core_config, controller=controller,
                     declination_rad=math.radians(sensors.origin.declination_deg))
    errors = ErrorLog()
    end_t = TAKEOFF_TIMEOUT_S
    injected = False
    reference = None
    try:
        while lockstep.t < end_t:
            lockstep.step()
            t = lockstep.t
            samples = link.poll(t)
            started = time.perf_counter_ns()
            result = core.step(samples, t, link.autopilot, link.origin, link.params)
            errors.cpu_us.append((time.perf_counter_ns() - started) / 1e3)
            for command in result.commands:
                link.send_command(command)
            for event in result.events:
                run.event(event)
            if core.t0 is not None and not injected:
                injected = True
                end_t = core.t0 + scenario.duration_s + LAND_TIMEOUT_S
                _inject_vehicle_faults(world, scenario, core.t0)
            reference = result.reference or reference
            truth = world.truth()
            for output in result.outputs:
                row = perception_row(output, core.phase.value)
                row.update(_truth_columns(truth, world, reference))
                run.row(row)
                if core.phase is Phase.MISSION:
                    errors.voter.append(float(np.linalg.norm(
                        output.pose[:3] - np.asarray(truth.position_ned))))
                    if reference is not None:
                        errors.tracking.append(tuple(np.asarray(truth.position_ned)
                                                     - reference.position_ned))
                        errors.control.append(tuple(output.pose[:3] - reference.position_ned))
            if core.phase in (Phase.LAND, Phase.FALLBACK, Phase.LINK_LOST) and not sim.copter.armed:
                break
    finally:
        run.close()
    first_fault_t = (None if core.t0 is None or scenario.first_fault_s is None
                     else core.t0 + scenario.first_fault_s)
    summary = build_summary(
        scenario=scenario.name, seed=seed, vehicle=scenario.vehicle, duration_s=lockstep.t,
        events=core.events, first_fault_t=first_fault_t, errors=errors,
        extra={"controller": scenario.controller, "mission_start_s": core.t0,
               "first_fault_s": first_fault_t, "landed": not sim.copter.armed,
               "link": {"rejected": link.rejected, "refused_streams": link.refused,
                        "bad_frames": link.stats.bad_frames},
               "perception_rejected_samples": core.perception.rejected if core.perception else 0})
    checks = evaluate_checks(scenario.checks, summary, first_fault_t)
    if core.t0 is None:
        checks.append({"check": "mission started", "passed": False,
                       "detail": f"still in phase {core.phase.value} after {TAKEOFF_TIMEOUT_S:g} s"})
    summary["checks"] = checks
    run.write_json("summary.json", summary)
    return RunResult(summary, checks, Path(out_dir))


def _inject_vehicle_faults(world: World, scenario: Scenario, t0: float) -> None:
    for fault in scenario.vehicle_faults:
        world.faults.add(replace(fault, start=fault.start + t0, end=fault.end + t0))


def _truth_columns(truth, world: World, reference) -> dict[str, float]:
    n, e, d = truth.position_ned
    row = {"truth_x": n, "truth_y": e, "truth_z": d, "truth_yaw": euler_from_quat(truth.quaternion)[2],
           "wind_fx": world.wind_force_ned[0], "wind_fy": world.wind_force_ned[1]}
    if reference is not None:
        row.update(dict(zip(("ref_x", "ref_y", "ref_z"), map(float, reference.position_ned))))
    return row
