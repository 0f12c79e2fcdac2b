"""A hostile value for a parameter the recovery layer reads (companion/app/autopilot_recovery.py
PARAM_RANGES): a PARAM_VALUE is any float32 on the wire. Such a value is never taken as the value
to put back, so the action that needs it is refused (nothing sent), as for a parameter never
reported. Before, a NaN GPS_PRIMARY was kept as the original and put back at the end of the run
as NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.app.autopilot_recovery import AutopilotRecovery, AutopilotRecoveryConfig
from companion.estimation.perception import PerceptionOutput
from companion.events import Event
from companion.link.commands import ParamSet

KNOWN = {"GPS_AUTO_SWITCH": 1.0, "GPS_PRIMARY": 0.0, "INS_USE": 1.0, "INS_USE2": 1.0,
         "EK3_SRC1_POSZ": 1.0}


def _identify(recovery: AutopilotRecovery, params, sensor: str):
    pose = np.zeros(6)
    output = PerceptionOutput(1.0, pose, {"B1": pose}, {}, {}, False,
                              [Event(1.0, "identified", "B1", "hardware", sensor)])
    recovery.step(0.0, [], [], params)
    return recovery.step(1.0, [], [output], params)


@pytest.mark.parametrize(("name", "value", "sensor", "action"), [
    ("GPS_PRIMARY", math.nan, "gps1", "switch_receiver"),
    ("GPS_AUTO_SWITCH", 1e30, "gps1", "switch_receiver"),
    ("INS_USE", 0.5, "imu1", "exclude_imu"),
    ("INS_USE", -3.0, "imu1", "exclude_imu"),
])
def test_a_hostile_original_refuses_its_action(name, value, sensor, action) -> None:
    """``name`` reported as ``value`` (NaN, 1e30, not an integer, out of range). Pass: the
    identification of ``sensor`` sends no PARAM_SET, its ``action`` is one ``refused`` event
    naming the parameter and the value, and nothing is left to put back."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=False)
    commands, events = _identify(recovery, {**KNOWN, name: value}, sensor)
    assert not [c for c in commands if isinstance(c, ParamSet)]
    refused = [e for e in events if e.kind == "refused"]
    assert [e.extra["action"] for e in refused] == [action]
    assert name in refused[0].detail and f"{value:g}" in refused[0].detail
    assert recovery.undo() == []
