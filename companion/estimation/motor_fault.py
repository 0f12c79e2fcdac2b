"""Motor fault events and the decision rule shared by the motor detectors (SPEC §6).

This module owns :class:`MotorFaultEvent` (what a motor detector reports; as a ``summary.json``
event, DESIGN.md "Contracts": kind ``motor_failure``, fault ``motor``, sensor ``motorN``) and
:class:`MotorClassifier`, which turns a detector's running effectiveness estimate ``l_i`` of
each motor into events:

* ``failed`` — ``l_i ≤ failed_max_effectiveness`` (a drop of ≥ 80 %, SPEC §6) continuously for
  ``failed_persist_s``;
* ``partial`` — ``l_i ≤ partial_max_effectiveness`` continuously for ``partial_persist_s``,
  reported once, with the estimate at that instant; a partial loss can still be escalated to
  ``failed`` later, a failed motor is never reported again.

The persistence is measured on the estimates' own time stamps. A detector calls
:meth:`MotorClassifier.clear` when it has no meaningful estimate of a motor (low throttle,
no candidate): the motor's timers restart.
"""

from __future__ import annotations

from dataclasses import dataclass
from companion.estimation.motor_fdi_config import DecisionConfig
from companion.events import Event
from companion.model.servo_map import ServoMap

FAILED, PARTIAL = "failed", "partial"
DETECTORS = ("current", "model")


@dataclass(frozen=True)
class MotorFaultEvent:
    """A motor detected failed or partially lost.

    ``t``: s (the samples' clock); ``motor``: our motor number, 1-based (the thesis numbering
    on the X8); ``servo``: the ArduPilot SERVO output driving it; ``kind``: ``failed`` or
    ``partial``; ``effectiveness``: the estimate l_i ∈ [0, 1] when decided; ``detector``:
    ``current`` (ESC telemetry) or ``model`` (commands against measured motion).
    """

    t: float
    motor: int
    servo: int
    kind: str
    effectiveness: float
    detector: str

    def event(self) -> Event:
        """The ``summary.json`` event: the contract's keys plus motor, servo, state,
        effectiveness and detector."""
        return Event(self.t, "motor_failure", fault="motor", sensor=f"motor{self.motor}",
                     detail=(f"{self.kind} (l = {self.effectiveness:.2f}, SERVO{self.servo}, "
                             f"{self.detector} detector)"),
                     extra={"motor": self.motor, "servo": self.servo, "state": self.kind,
                            "effectiveness": round(self.effectiveness, 3),
                            "detector": self.detector})


class MotorClassifier:
    """Per-motor persistence of one detector's estimates → :class:`MotorFaultEvent` s.

    ``effectiveness`` holds the declared effectiveness of each motor (1 until an event, then
    the event's estimate; 0 once failed), ``reported`` the last event kind of each motor.
    """

    def __init__(self, config: DecisionConfig, servo_map: ServoMap, detector: str) -> None:
        if detector not in DETECTORS:
            raise ValueError(f"unknown detector {detector!r}, known: {', '.join(DETECTORS)}")
        self._config = config
        self._servo_map = servo_map
        self._detector = detector
        n = len(servo_map.channels)
        self.effectiveness = [1.0] * n
        self.reported: list[str | None] = [None] * n
        self._below_failed: list[float | None] = [None] * n    # since when l ≤ failed level
        self._below_partial: list[float | None] = [None] * n   # since when l ≤ partial level

    def update(self, t: float, motor: int, estimate: float) -> MotorFaultEvent | None:
        """Feed the estimate of ``motor`` (0-based) at ``t``; the event it completes, if any."""
        c = self._config
        if self.reported[motor] == FAILED:
            return None
        failed_since = self._since(self._below_failed, motor, t,
                                   estimate <= c.failed_max_effectiveness)
        partial_since = self._since(self._below_partial, motor, t,
                                    estimate <= c.partial_max_effectiveness)
        if failed_since is not None and t - failed_since >= c.failed_persist_s:
            return self._declare(t, motor, FAILED, estimate)
        if (self.reported[motor] is None and partial_since is not None
                and t - partial_since >= c.partial_persist_s):
            return self._declare(t, motor, PARTIAL, estimate)
        return None

    def declare_failed(self, t: float, motor: int, estimate: float) -> MotorFaultEvent | None:
        """Declare ``motor`` (0-based) failed at ``t`` now, for a detector that has applied its
        own persistence (the model detector's complete-loss path); None if it already was."""
        if self.reported[motor] == FAILED:
            return None
        return self._declare(t, motor, FAILED, estimate)

    def clear(self, motor: int) -> None:
        """No meaningful estimate of ``motor`` now: its persistence timers restart."""
        self._below_failed[motor] = None
        self._below_partial[motor] = None

    def suspect(self, motor: int) -> bool:
        """Whether ``motor``'s estimate is below the partial level, not yet reported failed."""
        return self._below_partial[motor] is not None and self.reported[motor] != FAILED

    @staticmethod
    def _since(timers: list[float | None], motor: int, t: float, below: bool) -> float | None:
        if not below:
            timers[motor] = None
        elif timers[motor] is None:
            timers[motor] = t
        return timers[motor]

    def _declare(self, t: float, motor: int, kind: str, estimate: float) -> MotorFaultEvent:
        value = min(1.0, max(0.0, float(estimate)))
        self.reported[motor] = kind
        self.effectiveness[motor] = 0.0 if kind == FAILED else value
        self.clear(motor)
        return MotorFaultEvent(t, motor + 1, self._servo_map.channels[motor], kind, value,
                               self._detector)
