"""The companion's response to a combination with no feasible mixing entry but a yaw-free one
(companion/app/motor_guard.py, the mixer request of companion/app/autopilot_recovery.py): the
yaw-free entry requested together with the LAND, and the events that say so."""

from __future__ import annotations

from companion.app.motor_guard import MotorGuard
from companion.control.mixing import MixingEntry, YawFreeEntry, yaw_free_entry
from companion.link.commands import ParamSet, SetMode
from tests.unit.test_autopilot_recovery import SCRIPT, X8, _mixer_run
from tests.unit.test_motor_fdi import CONFIG
from tests.unit.test_motor_guard import guard_flight


def test_a_yaw_free_combination_lands_on_its_yaw_free_entry() -> None:
    """Motors 1, 4, then 5 dead (synthetic ESC flight; 1&4&5 has no feasible entry, a
    yaw-free one). Pass: one LAND, at the third detection; its ``fallback`` event names the
    infeasible combination, the yaw-free entry for motors [1, 4, 5] and "yaw given up";
    the guard's entry is that YawFreeEntry (the two before: the table's {1} and {1, 4})."""
    guard = MotorGuard(X8, CONFIG)
    seen = []
    original = guard.step

    def step(samples, t):
        out = original(samples, t)
        if guard.mixing is not None and (not seen or seen[-1] != guard.mixing):
            seen.append(guard.mixing)
        return out
    guard.step = step
    events, commands = guard_flight(guard, {1: 3.0, 4: 6.0, 5: 9.0}, 14.0)
    assert [c for _, c in commands] == [SetMode("LAND")]
    fallback = [e for e in events if e["kind"] == "fallback"]
    assert len(fallback) == 1
    detail = fallback[0]["detail"]
    assert "no feasible mixing entry for motors [1, 4, 5]" in detail
    assert "yaw-free entry for motors [1, 4, 5]" in detail and "yaw given up" in detail
    assert [type(e) for e in seen] == [MixingEntry, MixingEntry, YawFreeEntry]
    assert [e.failed for e in seen] == [frozenset({1}), frozenset({1, 4}), frozenset({1, 4, 5})]


def test_a_combination_without_a_yaw_free_entry_keeps_the_last_feasible_one() -> None:
    """Motors 1, 3, then 2 (1&2&3: not even yaw-free). Pass: the LAND's ``fallback`` says
    nothing of a yaw-free entry and the guard's entry stays the table's {1, 3}."""
    guard = MotorGuard(X8, CONFIG)
    events, _ = guard_flight(guard, {1: 3.0, 3: 6.0, 2: 9.0}, 14.0)
    fallback = [e for e in events if e["kind"] == "fallback"]
    assert len(fallback) == 1 and "yaw-free" not in fallback[0]["detail"]
    assert isinstance(guard.mixing, MixingEntry) and guard.mixing.failed == frozenset({1, 3})


def test_the_yaw_free_entry_is_sent_and_its_load_says_yaw_is_given_up() -> None:
    """The recovery layer given 1&4&5's yaw-free entry (fake autopilot running the script).
    Pass: PARAM_SET FTC_MIX = 0x45 (SERVO1, 3, 7); once FTC_MIX_LD echoes it one
    ``recovered`` event (action switch_mixer, motors [1, 4, 5], SERVO [1, 7, 3]) whose detail
    names the yaw-free entry and "yaw given up", notice "MIX off 1,4,5 yaw-free"."""
    entry = yaw_free_entry(X8, frozenset({1, 4, 5}))
    assert entry is not None
    _, sent, events = _mixer_run(SCRIPT, {1.0: entry})
    assert [c for _, c in sent if isinstance(c, ParamSet)] == [ParamSet("FTC_MIX", 69.0, True)]
    assert [(e.kind, e.extra["action"]) for e in events] == [("recovered", "switch_mixer")]
    event = events[0]
    assert event.extra["motors"] == [1, 4, 5] and event.extra["servos"] == [1, 7, 3]
    assert "yaw-free entry" in event.detail and "yaw given up" in event.detail
    assert event.extra["notice"] == "MIX off 1,4,5 yaw-free"
