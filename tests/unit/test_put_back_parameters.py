"""The end of a run puts back the parameters the recovery layer changed, and confirms it.

``companion/app/session.py`` ``_put_back``: PARAM_SET re-sent until the autopilot's PARAM_VALUE
echo shows the original value, for at most UNDO_CONFIRM_S; a parameter never echoed is a
``refused`` event naming it (ArduPilot keeps PARAM_SETs in its EEPROM). Before, the PARAM_SETs
were sent once at the end, unconfirmed: one lost frame left INS_USE = 0 or GPS_PRIMARY changed
on the aircraft for its next flight, silently.
"""

from __future__ import annotations

from types import SimpleNamespace

from companion.app.session import UNDO_CONFIRM_S, UNDO_RETRY_S, LoopParts, _put_back
from companion.link.commands import ParamSet


class FakeLink:
    """Records PARAM_SETs; the autopilot applies (echoes) one only from its ``lose``-th send
    on (``lose`` = 0: the first is echoed; None: never)."""

    def __init__(self, lose: int | None) -> None:
        self.params = {"INS_USE": 0.0, "GPS_PRIMARY": 1.0}   # as the recovery layer left them
        self.sent: list[ParamSet] = []
        self.closed = None
        self._lose = lose

    def send_command(self, command: ParamSet) -> None:
        self.sent.append(command)
        same = sum(c.name == command.name for c in self.sent)
        if self._lose is not None and same > self._lose:
            self.params[command.name] = command.value

    def poll(self, t: float) -> list:
        return []


def _run(lose: int | None):
    link = FakeLink(lose)
    recovery = SimpleNamespace(undo=lambda: [ParamSet("GPS_PRIMARY", 0.0, True),
                                             ParamSet("INS_USE", 1.0, True)])
    recorded: list = []
    session = SimpleNamespace(link=link, core=SimpleNamespace(autopilot_recovery=recovery),
                              record=recorded.append)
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
    assert [c.name for c in link.sent] == ["GPS_PRIMARY", "INS_USE"]
    assert link.params == {"INS_USE": 1.0, "GPS_PRIMARY": 0.0}
    assert recorded == [] and t_end - 10.0 < UNDO_RETRY_S


def test_a_lost_put_back_is_sent_again_until_echoed() -> None:
    """The first two PARAM_SETs of each are lost. Pass: each is re-sent every UNDO_RETRY_S
    until the third is echoed (3 sends each), both end at their original values, no event."""
    link, recorded, t_end = _run(lose=2)
    assert [c.name for c in link.sent].count("INS_USE") == 3
    assert [c.name for c in link.sent].count("GPS_PRIMARY") == 3
    assert link.params == {"INS_USE": 1.0, "GPS_PRIMARY": 0.0} and recorded == []
    assert 2 * UNDO_RETRY_S <= t_end - 10.0 < 3 * UNDO_RETRY_S


def test_never_echoed_is_a_refused_event_naming_the_parameter() -> None:
    """The autopilot never applies them. Pass: re-sent for UNDO_CONFIRM_S, then one ``refused``
    event per parameter naming it, its original value and the value last seen."""
    link, recorded, t_end = _run(lose=None)
    assert abs((t_end - 10.0) - UNDO_CONFIRM_S) < 0.01
    assert len(link.sent) == 2 * round(UNDO_CONFIRM_S / UNDO_RETRY_S)
    assert sorted(e.extra["parameter"] for e in recorded) == ["GPS_PRIMARY", "INS_USE"]
    assert all(e.kind == "refused" for e in recorded)
    (ins,) = [e for e in recorded if e.extra["parameter"] == "INS_USE"]
    assert "INS_USE not put back to 1" in ins.detail and "last seen 0" in ins.detail
