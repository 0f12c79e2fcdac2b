"""``ftc run --connect URL --scenario FILE``: a scenario flown live (DESIGN.md "Three ways").

This module owns :func:`run_live`: the companion against a real-time MAVLink link — ArduPilot
(SITL or an aircraft) or ``ftc sitl`` — through the loop lockstep runs share
(:func:`~companion.app.session.fly`) with the live parts: the autopilot's clock
(:class:`~companion.link.clock.AutopilotClock`, or the wall with ``clock="wall"``), a sleep
between ticks, the simulator's SIMSTATE as the truth when the vehicle sends it (requested
with the streams; an aircraft refuses it and the voted-error check is then not evaluable),
and :class:`SimParamFaults`. The scenario's ``[[vehicle_faults]]`` are injected through the
vehicle's ``SIM_*`` parameters (:mod:`companion.faults.sim_params`; refused unless
``allow_vehicle_faults``: a real aircraft has no SIM_* and must not be sent any), its
``[[faults]]`` by the companion; its ``[wind]`` is the simulator's business (``ftc sitl
--scenario``). The run ends when the stop policy lockstep runs share says so
(:attr:`~companion.app.session.FlightSession.over`: landed and disarmed, a fallback done, the
link lost, the vehicle disarmed or taken out of GUIDED in flight), after ``max_duration_s``, or
on Ctrl-C — the run directory is complete in every case. A URL that cannot be opened (connection
refused, unknown host) raises before the run directory is created: ``ftc run`` exits 2, a usage
error (the command line names no reachable vehicle), with no directory left behind.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

from companion.app.core import Companion, CompanionConfigs, CoreConfig, Phase
from companion.app.position_pilot import build_pilot
from companion.app.run_dir import RunDirectory
from companion.app.scenario import Scenario
from companion.app.session import FlightSession, LoopParts, RunResult, fly, simstate_truth
from companion.faults.sim_params import VehicleFaultInjector, check_supported
from companion.link import ArduPilotLink, load_freshness, open_transport, signing_timestamp
from companion.link.clock import AutopilotClock, WallClock
from companion.model.params import load_named_vehicle

#: the streams the companion asks for (Hz)
STREAMS = {"RAW_IMU": 50, "SCALED_IMU2": 50, "GPS_RAW_INT": 5, "GPS2_RAW": 5,
           "DISTANCE_SENSOR": 20, "SERVO_OUTPUT_RAW": 25, "ESC_TELEMETRY_1_TO_4": 10,
           "ESC_TELEMETRY_5_TO_8": 10, "LOCAL_POSITION_NED": 25}


def streams_for(n_motors: int) -> dict[str, float]:
    """:data:`STREAMS` without ESC_TELEMETRY_5_TO_8 for vehicles of four motors or fewer."""
    return {k: v for k, v in STREAMS.items() if n_motors > 4 or not k.endswith("5_TO_8")}


#: the simulators' truth (ArduPilot SITL, ``ftc sitl``), requested live at the IMUs' rate: an
#: aircraft refuses it and the voted error is then not evaluable
TRUTH_STREAMS = {"SIMSTATE": 50}
#: the run clocks ``run_live`` knows
CLOCKS = ("autopilot", "wall")


class SimParamFaults:
    """The scenario's ``[[vehicle_faults]]`` as SIM_* PARAM_SETs
    (:class:`~companion.faults.sim_params.VehicleFaultInjector`), on the scenario's clock from
    the mission's start, set while the core flies the mission or lands; neutral values at the
    end."""

    def __init__(self, faults, servo_map) -> None:
        self._faults, self._servo_map = faults, servo_map
        self._injector: VehicleFaultInjector | None = None

    def update(self, session: FlightSession) -> None:
        """Send the PARAM_SETs due at the session's run time (once the origin is known)."""
        core, link = session.core, session.link
        if core.t0 is None or link.origin is None:
            return
        self._injector = self._injector or VehicleFaultInjector(
            self._faults, self._servo_map, link.origin)
        live = core.phase in (Phase.MISSION, Phase.LAND)
        for command in self._injector.commands(session.t - core.t0 if live else None):
            link.send_command(command)

    def restore(self, session: FlightSession) -> None:
        """Restore the neutral values of whatever was set."""
        if self._injector is not None:
            for command in self._injector.commands(None):
                session.link.send_command(command)


def run_live(url: str, scenario: Scenario, out_dir: str | Path, *,
             signing_key: bytes | None = None, allow_vehicle_faults: bool = False,
             core_config: CoreConfig = CoreConfig(), max_duration_s: float = 600.0,
             clock: str = "autopilot", wall: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep, period_s: float = 0.0025,
             status: Callable[[str], None] | None = None,
             link_filters: str | None = None) -> RunResult:
    """Fly ``scenario`` over ``url`` (module docstring); ``signing_key``: sign from the start
    (the autopilot already has the key). ``clock``: ``"autopilot"`` — run time follows the
    autopilot's boot time (:class:`~companion.link.clock.AutopilotClock`: phase timers,
    latencies and ``max_duration_s`` stay right with ArduPilot SITL's ``--speedup N``) — or
    ``"wall"``; ``wall``: the wall clock either is watched by; ``period_s``: the wall time
    slept between ticks. ``link_filters``: ``configs/filters/NAME.toml`` over the default
    filters — what this link's sensor stamps mean (``"ardupilot"``: ArduPilot stamps its GPS
    fixes on reception, its receiver's lag after the measurement); None for a link stamped at
    the measurement, as ``ftc sitl`` is. Raises ValueError for an unknown ``clock``,
    FaultError before connecting when a vehicle fault has no SIM_* parameter, ConfigError for
    a bad link file, PermissionError when vehicle
    faults are not allowed, :class:`~companion.link.TransportError` (a ValueError) when
    ``url`` cannot be opened — each before the run directory exists."""
    if clock not in CLOCKS:
        raise ValueError(f"clock {clock!r}: one of {', '.join(CLOCKS)}")
    vehicle = load_named_vehicle(scenario.vehicle)
    if scenario.vehicle_faults:
        if not allow_vehicle_faults:
            raise PermissionError(f"{scenario.source}: [[vehicle_faults]] are injected through "
                                  "SIM_* parameters, which only simulators have; pass "
                                  "--allow-vehicle-faults against ArduPilot SITL or ftc sitl")
        check_supported(scenario.vehicle_faults, vehicle.servo_map)
    freshness = load_freshness()
    configs = CompanionConfigs.for_scenario(scenario, link_filters)
    controller = build_pilot(vehicle, scenario.controller)
    transport = open_transport(url)
    run = RunDirectory(out_dir, epoch_unix_s=time.time())
    link = ArduPilotLink(transport, servo_map=vehicle.servo_map, recorder=run.tlog,
                         freshness=freshness,
                         signing_key=signing_key,
                         signing_time=signing_timestamp(time.time()) if signing_key else 0)
    link.request_streams({**streams_for(vehicle.n_motors), **TRUTH_STREAMS})
    core = Companion(vehicle, scenario, configs, config=core_config, controller=controller)
    session = FlightSession(link, core, run, simstate_truth(link), "SIMSTATE")
    run_clock = (AutopilotClock(lambda: link.autopilot_time_s, wall=wall) if clock == "autopilot"
                 else WallClock(wall))
    parts = LoopParts(clock=run_clock, between=lambda: sleep(period_s),
                      deadline=lambda core: max_duration_s,
                      vehicle_faults=(SimParamFaults(scenario.vehicle_faults, vehicle.servo_map)
                                      if scenario.vehicle_faults else None),
                      status=status)
    t = 0.0
    try:
        t = fly(session, parts)
    finally:
        try:
            autopilot = link.autopilot
            summary, checks = session.summary(
                seed=None, duration_s=t,
                landed=autopilot is not None and not autopilot.armed,
                extra={"connect": url, "clock": clock,
                       "max_duration_s": max_duration_s if math.isfinite(max_duration_s)
                       else None})
        finally:
            run.close()
            link.close()
    return RunResult(summary, checks, Path(out_dir))
