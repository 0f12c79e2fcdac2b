"""The end of a run puts back the parameters the recovery layer changed, and confirms it.

:meth:`companion.app.autopilot_recovery.AutopilotRecovery.put_back` (the one PARAM_SET-until-
echoed driver, also the in-flight actions'), driven after the last tick by
``companion/app/session.py`` ``_put_back``: PARAM_SET re-sent every UNDO_RETRY_S until the
autopilot's PARAM_VALUE echo shows the original value, for at most UNDO_CONFIRM_S; a parameter
never echoed is a ``refused`` event naming it (ArduPilot keeps PARAM_SETs in its EEPROM).
Before, the PARAM_SETs were sent once at the end, unconfirmed: one lost frame left INS_USE = 0
or GPS_PRIMARY changed on the aircraft for its next flight, silently.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from companion.app.autopilot_recovery import (UNDO_CONFIRM_S, UNDO_RETRY_S, AutopilotRecovery,
                                              AutopilotRecoveryConfig)
from companion.app.notices import OperatorNotices
from companion.app.session import LoopParts, _put_back
from companion.estimation.perception import PerceptionOutput
from companion.events import Event
from companion.link.commands import ParamSet

#: the autopilot's parameters when the run started
STARTED = {"GPS_AUTO_SWITCH": 1.0, "GPS_PRIMARY": 0.0, "INS_USE": 1.0, "INS_USE2": 1.0,
           "EK3_SRC1_POSZ": 1.0}


class FakeLink:
    """Records PARAM_SETs; the autopilot applies (echoes) one only from its ``lose``-th send
    on (``lose`` = 0: the first is echoed; None: never)."""

    def __init__(self, lose: int | None) -> None:
        # as the recovery layer left them (switched to GPS2, IMU1 excluded)
        self.params = {**STARTED, "GPS_AUTO_SWITCH": 0.0, "GPS_PRIMARY": 1.0, "INS_USE": 0.0}
        self.sent: list[ParamSet] = []
        self.closed = None
        self._lose = lose

    def send_command(self, command) -> None:
        if not isinstance(command, ParamSet):
            return                                # the operator's notices
        self.sent.append(command)
        same = sum(c.name == command.name for c in self.sent)
        if self._lose is not None and same > self._lose:
            self.params[command.name] = command.value

    def poll(self, t: float) -> list:
        return []


def _changed_recovery() -> AutopilotRecovery:
    """A recovery layer that read STARTED, then switched off GPS1 and excluded IMU1 (both
    echoed): GPS_AUTO_SWITCH, GPS_PRIMARY and INS_USE to put back."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=False)
    recovery.step(0.0, [], [], STARTED)
    pose = np.zeros(6)
    identified = [Event(1.0, "identified", "B1", "hardware", sensor) for sensor in ("gps1", "imu1")]
    output = PerceptionOutput(1.0, pose, {"B1": pose}, {}, {}, False, identified)
    recovery.step(1.0, [], [output], STARTED)
    recovery.step(1.1, [], [], FakeLink(None).params)            # echoed
    return recovery


def _run(lose: int | None):
    link = FakeLink(lose)
    recorded: list = []
    session = SimpleNamespace(link=link,
                              core=SimpleNamespace(autopilot_recovery=_changed_recovery()),
                              record=recorded.append, notices=OperatorNotices(2.0, 4, 16))
    clock = {"t": 10.0}

    def between() -> None:
        clock["t"] += 0.0025                      # one lockstep tick

    parts = LoopParts(clock=lambda: clock["t"], between=between, deadline=lambda core: 0.0)
    t_end = _put_back(session, parts, clock["t"])
    return link, recorded, t_end


def test_echoed_at_once_sent_once_and_nothing_refused() -> None:
    """Pass: each parameter is sent once, both echo their original value, no event, and the
    run ends within one retry period."""
    link, recorded, t_end = _run(lose=0)
    assert [c.name for c in link.sent] == ["GPS_AUTO_SWITCH", "GPS_PRIMARY", "INS_USE"]
    assert link.params == STARTED
    assert recorded == [] and t_end - 10.0 < UNDO_RETRY_S


def test_a_lost_put_back_is_sent_again_until_echoed() -> None:
    """The first two PARAM_SETs of each are lost. Pass: each is re-sent every UNDO_RETRY_S
    until the third is echoed (3 sends each), both end at their original values, no event."""
    link, recorded, t_end = _run(lose=2)
    assert [c.name for c in link.sent].count("INS_USE") == 3
    assert [c.name for c in link.sent].count("GPS_PRIMARY") == 3
    assert link.params == STARTED and recorded == []
    assert 2 * UNDO_RETRY_S <= t_end - 10.0 < 3 * UNDO_RETRY_S


def test_never_echoed_is_a_refused_event_naming_the_parameter() -> None:
    """The autopilot never applies them. Pass: re-sent for UNDO_CONFIRM_S, then one ``refused``
    event per parameter naming it, its original value and the value last seen."""
    link, recorded, t_end = _run(lose=None)
    assert abs((t_end - 10.0) - UNDO_CONFIRM_S) < 0.01
    assert len(link.sent) == 3 * round(UNDO_CONFIRM_S / UNDO_RETRY_S)
    assert sorted(e.extra["parameter"] for e in recorded) == ["GPS_AUTO_SWITCH", "GPS_PRIMARY",
                                                             "INS_USE"]
    assert all(e.kind == "refused" for e in recorded)
    (ins,) = [e for e in recorded if e.extra["parameter"] == "INS_USE"]
    assert "INS_USE not put back to 1" in ins.detail and "last seen 0" in ins.detail


def test_a_closed_link_gets_one_last_try_then_refused_events() -> None:
    """The connection has ended before the put-back. Pass: each parameter is sent exactly once
    (a half-closed link may pass it), then one ``refused`` event per parameter, at once (the
    run clock does not advance)."""
    link = FakeLink(None)
    link.closed = "reset"
    recorded: list = []
    session = SimpleNamespace(link=link,
                              core=SimpleNamespace(autopilot_recovery=_changed_recovery()),
                              record=recorded.append, notices=OperatorNotices(2.0, 4, 16))
    parts = LoopParts(clock=lambda: 10.0, between=lambda: None, deadline=lambda core: 0.0)
    assert _put_back(session, parts, 10.0) == 10.0
    assert sorted(c.name for c in link.sent) == ["GPS_AUTO_SWITCH", "GPS_PRIMARY", "INS_USE"]
    assert sorted(e.extra["parameter"] for e in recorded) == ["GPS_AUTO_SWITCH", "GPS_PRIMARY",
                                                             "INS_USE"]
