"""``correct_targets = "until_settled"`` (companion/app/autopilot_recovery.py): the position
targets are corrected by ArduPilot's estimate minus ours from the identification until
``settle_s`` after the receiver switch's PARAM_VALUE echoes, then faded out over ``fade_s``;
a switch that is never echoed keeps the correction for the whole episode. Synthetic inputs
(the real autopilot's response is tests/ardupilot/test_recovery.py's)."""

from __future__ import annotations

import numpy as np
import pytest

from companion.app.autopilot_recovery import AutopilotRecovery, AutopilotRecoveryConfig
from companion.estimation.perception import PerceptionOutput
from companion.events import Event
from companion.samples import NavSample

KNOWN = {"GPS_AUTO_SWITCH": 1.0, "GPS_PRIMARY": 0.0, "INS_USE": 1.0, "INS_USE2": 1.0,
         "EK3_SRC1_POSZ": 1.0}
SWITCHED = {**KNOWN, "GPS_AUTO_SWITCH": 0.0, "GPS_PRIMARY": 1.0}
IDENTIFIED = Event(1.0, "identified", branch="B1", fault="hardware", sensor="gps1")
CONFIG = AutopilotRecoveryConfig(correct_targets="until_settled", settle_s=0.5, fade_s=1.0)
#: ArduPilot's estimate 2 m north of ours after the identification (the glitch it took)
DRIFT_N = 2.0


def _step(recovery: AutopilotRecovery, t: float, params, events=()):
    """One step at ``t``: ours at (2, 1), ArduPilot's at (2, 1) until 1.0 s and DRIFT_N m
    north of it from then on."""
    nav_n = 2.0 + (DRIFT_N if t > 1.0 else 0.0)
    pose = np.array([2.0, 1.0, -3.0, 0.0, 0.0, 0.0])
    output = PerceptionOutput(t, pose, {"B1": pose, "B2": pose, "DM": pose}, {}, {}, False,
                              list(events))
    return recovery.step(t, [NavSample(t, 0, (nav_n, 1.0, -3.0), (0.0, 0.0, 0.0))], [output],
                         params)


def _identified() -> AutopilotRecovery:
    recovery = AutopilotRecovery(CONFIG, steers_targets=True)
    for k in range(50):                           # 1 s of agreement: the baseline is zero
        _step(recovery, k * 0.02, KNOWN)
    _, events = _step(recovery, 1.0, KNOWN, [IDENTIFIED])
    assert [(e.kind, e.extra["action"]) for e in events] == [
        ("recovered", "switch_receiver"), ("recovered", "correct_targets")]
    return recovery


def _north(recovery: AutopilotRecovery) -> float:
    return recovery.target((5.0, 0.0, -3.0))[0] - 5.0


def test_the_correction_is_held_until_settled_then_faded_out() -> None:
    """Pass: the full correction (DRIFT_N north) before the echo and for settle_s after it
    (echo at 1.2 s: full at 1.7 s), half of it half-way through the fade (2.2 s), none at its
    end (2.7 s) with one ``restored`` correct_targets event; nothing more after that, and
    perception's later ``restored`` of gps1 takes back only the switch."""
    recovery = _identified()
    _step(recovery, 1.1, KNOWN)                              # not echoed yet
    assert _north(recovery) == pytest.approx(DRIFT_N, abs=1e-9)
    _, events = _step(recovery, 1.2, SWITCHED)               # echoed
    assert events == [] and _north(recovery) == pytest.approx(DRIFT_N, abs=1e-9)
    _step(recovery, 1.7, SWITCHED)
    assert _north(recovery) == pytest.approx(DRIFT_N, abs=1e-9)
    _step(recovery, 2.2, SWITCHED)
    assert _north(recovery) == pytest.approx(DRIFT_N / 2, abs=1e-9)
    _, events = _step(recovery, 2.7, SWITCHED)
    assert [(e.kind, e.extra["action"]) for e in events] == [("restored", "correct_targets")]
    assert _north(recovery) == 0.0
    _, events = _step(recovery, 2.8, SWITCHED)
    assert events == [] and _north(recovery) == 0.0
    _, events = _step(recovery, 3.0, SWITCHED, [Event(3.0, "restored", "B1", "hardware",
                                                      "gps1")])
    assert [(e.kind, e.extra["action"]) for e in events] == [("restored", "switch_receiver")]


def test_a_switch_never_echoed_keeps_the_correction() -> None:
    """The autopilot never echoes GPS_PRIMARY = 1 (max_attempts 5, retry_s 1 s: refused at
    6 s). Pass: the correction stays whole through and after the refusal (10 s)."""
    recovery = _identified()
    refused = []
    for k in range(1, 451):
        t = 1.0 + k * 0.02
        refused += [e for e in _step(recovery, t, KNOWN)[1] if e.kind == "refused"]
    assert {e.extra["action"] for e in refused} == {"switch_receiver"}
    assert _north(recovery) == pytest.approx(DRIFT_N, abs=1e-9)
