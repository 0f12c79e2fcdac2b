"""The one flight loop, shared by lockstep (``ftc scenario``) and live (``ftc run``) runs.

This module owns :func:`fly`, the loop — a clock, a link, a core, a run directory, the stop
policy — with what differs between lockstep and live runs injected as :class:`LoopParts`: the
clock (simulated time; the autopilot's time, :mod:`companion.link.clock`), what happens between
ticks (one physics step; a sleep), the vehicle faults (the world's fault schedule;
``SIM_*`` PARAM_SETs, :mod:`companion.faults.sim_params`), the truth (the world's; SIMSTATE,
:func:`simstate_truth`) and the time limit. Lockstep plugs its parts in from
``lab/scenario_run.py``, live ones are :mod:`companion.app.live`'s.

It also owns :class:`FlightSession`, the loop's body: each :meth:`FlightSession.tick` polls the
link, steps the :class:`~companion.app.core.Companion`, sends its commands and each event as a
STATUSTEXT for the ground station (:class:`~companion.app.notices.OperatorNotices`), and records the run
— events and one time-series row per perception cycle into the
:class:`~companion.app.run_dir.RunDirectory`, errors and CPU per step into an
:class:`~companion.app.summary.ErrorLog`. Where a truth is available ``truth`` supplies it per
tick (the simulator's in lockstep: 3-D; SIMSTATE's live: horizontal only, its down component NaN,
so the voted error is then horizontal and ``rms_m.z`` null); without one only the control error
(voted estimate vs reference) is measured and the voted-error check is "not evaluable".
:meth:`FlightSession.summary` builds ``summary.json`` (its ``truth`` says which) and evaluates
the scenario's checks.

It also owns the **stop policy** both runners use (:meth:`FlightSession.over`) and the run's
**outcome** (:func:`outcome`), which the scenario's ``[expect] outcome`` must match:

=====================  ============================================  =========================
outcome                the run ended …                               it is over
=====================  ============================================  =========================
``landed``             in LAND, the vehicle disarmed                 at the disarmed HEARTBEAT
``fallback``           in FALLBACK (blind, perception unusable,      once disarmed, or in the
                       motors)                                       fallback mode if not LAND
``link_lost``          in LINK_LOST                                  at once if the connection
                                                                     ended, else after
                                                                     ``link_timeout_s`` more
``vehicle_disarmed``,  ABORTED: disarmed / out of GUIDED in flight   at once
``pilot_takeover``
``unfinished``         anywhere else (still waiting, flying, or      (the runner's time limit)
                       landing when the time ran out)
=====================  ============================================  =========================
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from companion.app.autopilot_recovery import UNDO_CONFIRM_S
from companion.app.core import Companion, Phase, StepResult
from companion.app.notices import OperatorNotices
from companion.app.run_dir import RunDirectory, perception_row
from companion.app.summary import ErrorLog, build_summary, evaluate_checks, fault_windows
from companion.events import Event
from companion.link.commands import COPTER_MODES
from companion.control.reference import Reference
from companion.link import ArduPilotLink
from companion.link.decode import truth_ne

#: truth(reference) → (true NED position, m — NaN where the truth does not say —, extra
#: time-series columns), or None while there is no truth yet
Truth = Callable[[Reference | None], tuple[np.ndarray, Mapping[str, Any]] | None]


class VehicleFaults(Protocol):
    """How a run's ``[[vehicle_faults]]`` reach the vehicle (lockstep: the world's fault
    schedule; live: SIM_* parameters)."""

    def update(self, session: FlightSession) -> None:
        """After each tick: inject what is due at the session's run time."""

    def restore(self, session: FlightSession) -> None:
        """At the end of the run, whatever ended it: undo what was injected."""


@dataclass
class LoopParts:
    """What differs between lockstep and live runs (module docstring).

    ``clock()``: the run time now (s). ``between()``: called before each tick (lockstep: one
    physics step; live: a sleep). ``deadline(core)``: the run time (s) at which the run stops
    unfinished. ``observer(session)``: after each tick (dashboards, real-time pacing).
    ``status(line)``: a line per phase change. (The truth is the session's.)
    """

    clock: Callable[[], float]
    between: Callable[[], None]
    deadline: Callable[[Companion], float]
    vehicle_faults: VehicleFaults | None = None
    observer: Callable[[FlightSession], None] | None = None
    status: Callable[[str], None] | None = None


def fly(session: FlightSession, parts: LoopParts) -> float:
    """Tick ``session`` until its stop policy (:attr:`FlightSession.over`) or the deadline says
    the run is over, or Ctrl-C (a ``link_lost`` event: the operator interrupted); the vehicle
    faults and the parameters the recovery layer changed are restored in every case. Returns
    the run time (s) at the end."""
    core = session.core
    phase, t = core.phase, 0.0
    try:
        while True:
            parts.between()
            t = parts.clock()
            if t >= parts.deadline(core):
                break
            session.tick(t)
            if core.phase is not phase and parts.status is not None:
                parts.status(f"{t:7.2f} s  {core.phase.value}")
            phase = core.phase
            if parts.observer is not None:
                parts.observer(session)
            if parts.vehicle_faults is not None:
                parts.vehicle_faults.update(session)
            if session.over:
                break
    except KeyboardInterrupt:
        session.record(core.interrupted(t))
    finally:
        if parts.vehicle_faults is not None:
            parts.vehicle_faults.restore(session)
        if core.autopilot_recovery is not None:   # ArduPilot keeps PARAM_SETs in its EEPROM
            t = _put_back(session, parts, t)
    return t


def _put_back(session: FlightSession, parts: LoopParts, t: float) -> float:
    """After the last tick: drive the recovery layer's put-back
    (:meth:`~companion.app.autopilot_recovery.AutopilotRecovery.put_back`, which owns the
    PARAM_SETs, their echoes and the ``refused`` events) — polling the link between calls (the
    loop's ``between`` keeps a lockstep vehicle stepping), for at most
    :data:`~companion.app.autopilot_recovery.UNDO_CONFIRM_S` of wall time too (a lost
    autopilot's clock stands still); a closed link gets one last try (a half-closed one may
    pass it). Its events are recorded and sent as notices. Returns the run time at the end."""
    link = session.link
    recovery = session.core.autopilot_recovery
    assert recovery is not None
    wall_end = time.monotonic() + UNDO_CONFIRM_S
    while True:
        final = link.closed is not None or time.monotonic() >= wall_end
        commands, events = recovery.put_back(t, link.params, final=final)
        for command in commands + session.notices.step(events, t):
            link.send_command(command)
        for event in events:
            session.record(event)
        if final or not recovery.putting_back:
            return t
        parts.between()
        t = parts.clock()
        link.poll(t)


def simstate_truth(link: ArduPilotLink) -> Truth:
    """The :data:`Truth` of a simulator's SIMSTATE on ``link``: north, east about the link's
    origin, down unknown (SIMSTATE has no altitude); columns truth_x, truth_y, truth_yaw. The
    latest SIMSTATE is used (requested at the IMUs' rate, it is at most one period old)."""
    def truth(reference: Reference | None) -> tuple[np.ndarray, Mapping[str, Any]] | None:
        fix, origin = link.truth, link.origin
        if fix is None or origin is None:
            return None
        n, e = truth_ne(fix, origin)
        return (np.array([n, e, math.nan]),
                {"truth_x": n, "truth_y": e, "truth_yaw": fix.yaw})
    return truth


@dataclass
class RunResult:
    """A finished run: its summary.json, the scenario's checks, its directory."""

    summary: dict
    checks: list[dict]
    run_dir: Path

    @property
    def passed(self) -> bool:
        """No check failed (a check that could not be evaluated, ``passed`` null, is not a
        failure)."""
        return all(c["passed"] is not False for c in self.checks)


def outcome(core: Companion, landed: bool) -> str:
    """How the run ended (module docstring's table); ``landed``: the vehicle is disarmed."""
    phase = core.phase
    if phase is Phase.LAND and landed:
        return "landed"
    if phase is Phase.ABORTED and core.ended_by is not None:
        return core.ended_by
    return {Phase.FALLBACK: "fallback", Phase.LINK_LOST: "link_lost"}.get(phase, "unfinished")


class FlightSession:
    """``core`` flying over ``link``, recorded in ``run``, scored against ``truth`` — what
    it is, for ``summary.json``: ``truth_source`` (``"simulator"``, ``"SIMSTATE"``) — when
    there is one (module docstring)."""

    def __init__(self, link: ArduPilotLink, core: Companion, run: RunDirectory,
                 truth: Truth | None = None, truth_source: str | None = None) -> None:
        self.link, self.core, self.run, self.truth = link, core, run, truth
        self.truth_source = truth_source if truth is not None else None
        self.errors = ErrorLog()
        self.reference: Reference | None = None
        self.last_output = None     # the latest PerceptionOutput
        recovery = core.configs.recovery
        self.notices = OperatorNotices(recovery.notices_rate_hz, recovery.notices_burst,
                                       recovery.notices_queue)   # events → STATUSTEXT
        self.t = 0.0

    def tick(self, t: float) -> StepResult:
        """One pass at run time ``t`` (s)."""
        link, core = self.link, self.core
        self.t = t
        samples = link.poll(t)
        started = time.perf_counter_ns()
        result = core.step(samples, t, link.autopilot, link.origin, link.params,
                           watchdog=link.watchdog, link_closed=link.closed)
        self.errors.cpu_us.append((time.perf_counter_ns() - started) / 1e3)
        for command in result.commands + self.notices.step(result.events, t):
            link.send_command(command)
        for event in result.events:
            self.run.event(event)
        self.reference = result.reference or self.reference
        if result.outputs:
            self.last_output = result.outputs[-1]
            self._record(result)
        return result

    def record(self, event: Event) -> None:
        """Write an event the core recorded outside :meth:`tick` (an interrupted run)."""
        self.run.event(event)

    @property
    def over(self) -> bool:
        """Whether the run is over at the latest :meth:`tick` (module docstring's table)."""
        core, autopilot = self.core, self.link.autopilot
        disarmed = autopilot is not None and not autopilot.armed
        if core.phase is Phase.ABORTED:
            return True
        if core.phase is Phase.LINK_LOST:
            return (self.link.closed is not None
                    or self.t - core.phase_since > core.config.link_timeout_s)
        if core.phase is Phase.FALLBACK:
            mode = core.config.fallback_mode
            return disarmed or (mode != "LAND" and autopilot is not None
                                and autopilot.custom_mode == COPTER_MODES[mode])
        return core.phase is Phase.LAND and disarmed

    def _record(self, result: StepResult) -> None:
        reference, errors = self.reference, self.errors
        truth, columns = (self.truth(reference) if self.truth is not None else None) or (None, {})
        wind = getattr(self.core.controller, "wind_estimate_n", None)
        mission = self.core.phase is Phase.MISSION
        for output in result.outputs:
            row = perception_row(output, self.core.phase.value)
            row.update(columns)
            if reference is not None:
                row.update(zip(("ref_x", "ref_y", "ref_z"), map(float, reference.position_ned)))
            if wind is not None:
                row.update({"wind_est_fx": float(wind[0]), "wind_est_fy": float(wind[1])})
            self.run.row(row)
            if not mission:
                continue
            if truth is not None:
                error = output.pose[:3] - truth
                errors.voter.append(float(np.linalg.norm(error[np.isfinite(truth)])))
            if reference is not None:
                errors.control.append(tuple(output.pose[:3] - reference.position_ned))
                if truth is not None:
                    errors.tracking.append(tuple(truth - reference.position_ned))

    def summary(self, *, seed: int | None, duration_s: float, landed: bool,
                extra: Mapping[str, Any] | None = None,
                first_fault_t: float | None = None) -> tuple[dict, list[dict]]:
        """(summary.json, checks) of the run so far; also writes ``summary.json``.
        ``first_fault_t``: run time of the first injected fault when the scenario does not say
        (the console's operator injections); latencies are measured from it."""
        core, scenario, link = self.core, self.core.scenario, self.link
        injected = scenario.companion_faults + scenario.vehicle_faults
        # the operator's injections (first_fault_t given) are not known here: no fault windows
        faults = (None if first_fault_t is not None and not injected
                  else fault_windows(injected, core.t0))
        if core.t0 is not None and scenario.first_fault_s is not None:
            first_fault_t = core.t0 + scenario.first_fault_s
        summary = build_summary(
            scenario=scenario.name, seed=seed, vehicle=scenario.vehicle, duration_s=duration_s,
            events=[e.to_dict() for e in core.events], first_fault_t=first_fault_t,
            errors=self.errors, faults=faults,
            extra={"controller": scenario.controller, "truth": self.truth_source,
                   "mission_start_s": core.t0,
                   "anchor_ned": [round(float(v), 4) for v in core.anchor_ned],
                   "first_fault_s": first_fault_t, "landed": landed,
                   "outcome": outcome(core, landed), "waiting_for": core.waiting_for,
                   "link": {"rejected": link.rejected, "refused_streams": link.refused,
                            "origin_refused": link.origin_refused, "closed": link.closed,
                            "params_refused": core.params_refused,
                            "bad_frames": link.stats.bad_frames, "signed": link.signing},
                   "perception_rejected_samples": (core.perception.rejected
                                                   if core.perception else 0),
                   **(extra or {})})
        checks = evaluate_checks(scenario.checks, summary, first_fault_t)
        if core.t0 is None:
            waiting = "; ".join(filter(None, [*core.waiting_for, link.origin_refused]))
            checks.append({"check": "mission started", "passed": False,
                           "detail": f"ended in phase {core.phase.value}"
                           + (f", waiting for {waiting}" if waiting else "")})
        expected, ended = scenario.checks.outcome, summary["outcome"]
        if not core.monitor:           # the operator flies a monitored vehicle
            checks.append({"check": f"outcome {expected}", "passed": ended == expected,
                           "detail": f"ended {ended} in phase {core.phase.value}, "
                           f"landed: {str(landed).lower()}"})
        summary["checks"] = checks
        self.run.write_json("summary.json", summary)
        return summary, checks
