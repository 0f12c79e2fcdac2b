"""The companion-side motor guard (companion/app/motor_guard.py): FDI events stamped with the
run time, the response policy's command once near the fault-tolerance limit, none otherwise."""

from __future__ import annotations

from dataclasses import replace

import pytest

from companion.app.motor_guard import MotorGuard
from companion.link.commands import SetMode
from tests.unit.test_motor_fdi import CONFIG, X8, esc_samples

RUN_OFFSET_S = 100.0        # run time = sample time + this (the clocks differ)
TOP = (6, 2, 4, 8)          # the thesis's top-motor sequence


def losses(failures: dict[int, float]):
    """Effectiveness over time: motor m (1-based) dead from ``failures[m]`` s."""
    return lambda t: [0.0 if t >= failures.get(i + 1, float("inf")) else 1.0 for i in range(8)]


def guard_flight(guard: MotorGuard, failures: dict[int, float], duration_s: float = 20.0):
    """(events as summary.json records, [(run time, command)]) of ``guard`` over a synthetic
    ESC flight."""
    events, commands = [], []
    for samples in esc_samples(losses(failures), duration_s):
        t = (samples[0].t if samples else 0.0) + RUN_OFFSET_S
        new, command = guard.step(samples, t)
        events += [e.to_dict() for e in new]
        if command is not None:
            commands.append((t, command))
    return events, commands


def test_a_failure_within_tolerance_is_reported_only() -> None:
    guard = MotorGuard(X8, CONFIG)
    events, commands = guard_flight(guard, {6: 5.0})
    assert [(e["kind"], e["sensor"], e["state"]) for e in events] == [
        ("motor_failure", "motor6", "failed")]
    assert events[0]["t"] == pytest.approx(events[0]["sample_t"] + RUN_OFFSET_S, abs=0.03)
    assert commands == [] and guard.response is not None and guard.response.action == "report"


def test_the_limit_commands_land_once() -> None:
    guard = MotorGuard(X8, CONFIG)              # motor.toml: land at 4 failed motors
    failures = {m: 3.0 + 3.0 * k for k, m in enumerate(TOP)}
    events, commands = guard_flight(guard, failures | {1: 16.0})   # a fifth one after
    assert [c for _, c in commands] == [SetMode("LAND")]
    fallback = [e for e in events if e["kind"] == "fallback"]
    assert len(fallback) == 1 and fallback[0]["fault"] == "motor"
    assert "4 motors failed" in fallback[0]["detail"]
    # decided at the fourth detection, after the fourth failure (12 s)
    assert fallback[0]["t"] == commands[0][0] > 12.0 + RUN_OFFSET_S
    assert [e["sensor"] for e in events if e["kind"] == "motor_failure"] == [
        f"motor{m}" for m in (*TOP, 1)]
    assert guard.decided is not None and guard.decided.failed_motors == (2, 4, 6, 8)


def test_report_only_never_commands() -> None:
    config = replace(CONFIG, response=replace(CONFIG.response, action="report", mode=None))
    events, commands = guard_flight(MotorGuard(X8, config),
                                    {m: 3.0 + 3.0 * k for k, m in enumerate(TOP)})
    assert commands == [] and len(events) == 4


def test_a_mode_change_is_the_configured_mode() -> None:
    config = replace(CONFIG, response=replace(CONFIG.response, action="mode", mode="RTL",
                                              max_failed_motors=2))
    _, commands = guard_flight(MotorGuard(X8, config), {6: 3.0, 2: 6.0})
    assert [c for _, c in commands] == [SetMode("RTL")]


def test_an_unknown_mode_is_refused_on_the_ground() -> None:
    config = replace(CONFIG, response=replace(CONFIG.response, action="mode", mode="FLIP_OUT"))
    with pytest.raises(ValueError, match="FLIP_OUT"):
        MotorGuard(X8, config)


def test_the_guard_names_the_table_entry_of_the_motors_failed_so_far() -> None:
    """Motors 6 then 2 dead (synthetic ESC flight). Pass: no entry before the first detection;
    after it the table's feasible entry {6}; after the second {2, 6}; no command (within the
    tolerance: the mixer switch is the recovery layer's, not a mode change)."""
    guard = MotorGuard(X8, CONFIG)
    seen = []
    for samples in esc_samples(losses({6: 3.0, 2: 8.0}), 14.0):
        _, command = guard.step(samples, samples[0].t if samples else 0.0)
        assert command is None
        entry = guard.mixing
        if entry is not None and (not seen or seen[-1] != entry.failed):
            seen.append(entry.failed)
    assert seen == [frozenset({6}), frozenset({2, 6})]
    assert guard.mixing is not None and guard.mixing.feasible


def test_an_infeasible_combination_lands_on_the_last_feasible_entry() -> None:
    """Motors 1, 3, then 2 (1&2&3: no solution, Table 5.3). Pass: one LAND, decided at the
    third detection with "no feasible mixing entry" in its reason; the entry stays {1, 3}."""
    guard = MotorGuard(X8, CONFIG)
    events, commands = guard_flight(guard, {1: 3.0, 3: 6.0, 2: 9.0}, 14.0)
    assert [c for _, c in commands] == [SetMode("LAND")]
    fallback = [e for e in events if e["kind"] == "fallback"]
    assert len(fallback) == 1 and "no feasible mixing entry for motors [1, 2, 3]" in \
        fallback[0]["detail"]
    assert guard.mixing is not None and guard.mixing.failed == frozenset({1, 3})


def test_a_partial_loss_keeps_the_nominal_matrix() -> None:
    """Motor 6 at 50 % (partially failed, above failed_max_effectiveness). Pass: its
    ``motor_failure`` event says partial, and no table entry is named (the matrix stays as it
    is: README "Octorotor FTC on ArduPilot")."""
    guard = MotorGuard(X8, CONFIG)
    effectiveness = lambda t: [0.5 if i == 5 and t >= 3.0 else 1.0 for i in range(8)]  # noqa: E731
    events = []
    for samples in esc_samples(effectiveness, 10.0):
        new, _ = guard.step(samples, samples[0].t if samples else 0.0)
        events += [e.to_dict() for e in new]
    assert [(e["sensor"], e["state"]) for e in events] == [("motor6", "partial")]
    assert guard.mixing is None


def test_a_quad_has_no_mixing_entry() -> None:
    """Pass: the Tarot (no table) names no entry after a failure."""
    from companion.model.params import load_named_vehicle
    quad = load_named_vehicle("tarot650")
    assert MotorGuard(quad, CONFIG).policy.evaluate([0.0, 1.0, 1.0, 1.0]).mixing is None
