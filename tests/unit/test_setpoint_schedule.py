"""The companion's set-point schedule (companion/app/core.py ``Companion._fly``): 25 Hz on
the run clock whatever the clock's step, as long as it steps finer than the period."""

from __future__ import annotations

import numpy as np
import pytest

from companion.app.core import Companion, CompanionConfigs, CoreConfig, StepResult
from companion.app.scenario import load_scenario
from companion.control.reference import Reference
from companion.model.params import load_named_vehicle


def _sent_at(step_s: float, duration_s: float) -> list[float]:
    """Run times (s) at which set-points went out when the run clock moves in ``step_s``."""
    scenario = load_scenario("nofault_hover")
    core = Companion(load_named_vehicle(scenario.vehicle), scenario,
                     CompanionConfigs.for_scenario(scenario))
    reference = Reference(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    sent = []
    for k in range(round(duration_s / step_s)):
        t = 100.0 + k * step_s + 1e-4 * ((k * 7) % 3)      # jitter of the stamps: 0–0.2 ms
        result = StepResult()
        core._fly(t, reference, result)
        sent += [t] * len(result.commands)
    return sent


@pytest.mark.parametrize("step_s", [0.0025, 0.02])
def test_setpoints_go_out_at_the_configured_rate_on_a_coarse_clock(step_s: float) -> None:
    """Pass: over 10 s of run clock moving in 2.5 ms ticks (lockstep) or in the 20 ms steps of
    ArduPilot's IMU stream (live on the autopilot's clock), the companion sends
    setpoint_hz · 10 s set-points ± 1, none closer than a clock step less than the period
    apart. (Before: the next was due a period after the tick that carried the last, 60 ms
    apart on the 20 ms clock: 167 in 10 s instead of 250.)"""
    hz = CoreConfig().setpoint_hz
    sent = _sent_at(step_s, 10.0)
    assert abs(len(sent) - 10.0 * hz) <= 1, len(sent)
    gaps = np.diff(sent)
    assert gaps.min() >= 1.0 / hz - step_s - 1e-3 and gaps.max() <= 1.0 / hz + step_s + 1e-3


def test_a_late_setpoint_restarts_the_schedule_rather_than_bursting() -> None:
    """Pass: after 1 s with no tick (a stalled clock), one set-point goes out, and the next
    a full period later — not the 25 missed ones back to back."""
    scenario = load_scenario("nofault_hover")
    core = Companion(load_named_vehicle(scenario.vehicle), scenario,
                     CompanionConfigs.for_scenario(scenario))
    reference = Reference(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    sent = []
    for t in (10.0, 10.02, 10.04, 11.04, 11.06, 11.08, 11.10):
        result = StepResult()
        core._fly(t, reference, result)
        sent += [t] * len(result.commands)
    assert sent == [10.0, 10.04, 11.04, 11.08]
