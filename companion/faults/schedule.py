"""When faults act and what they do: the schedule the simulator and the companion consult.

This module owns the application over time of the faults of
:mod:`companion.faults.vocabulary`. The simulator's sensors pass each sample through
:meth:`FaultSchedule.apply` (faults inside the vehicle), the companion passes received samples
through its own schedule (faults at reception); the plant asks for the motors' effectiveness
l_i (SPEC §6, eq 1.1: ``F_i ← l_i·F_i``) and which motors are stuck; the estimators ask for the
covariance terms to force (SPEC §7). Several faults on one target and field compose in the order
they were added (an offset then a gain gives ``(x + o)·g``). Motor indices are 0-based
(index 0 = ``motor1``), as in :class:`sitl.physics.state.MotorTruth`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TypeVar

import numpy as np

from companion.faults.vocabulary import (
    MOTOR_KINDS,
    SOFTWARE_KINDS,
    TARGETS,
    Fault,
    motor_index,
    motor_target,
)


_K = TypeVar("_K")
_V = TypeVar("_V")


class _Effect:
    """What one sensor fault does to a sample while it is active (one subclass per kind)."""

    __slots__ = ("fault", "value")

    def __init__(self, fault: Fault, rng: np.random.Generator) -> None:
        self.fault = fault
        # a float for scalar fields (keeps the sample's shape), an array for vector fields
        self.value: float | np.ndarray = (fault.value[0] if len(fault.value) == 1
                                          else np.array(fault.value))

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray | None:
        raise NotImplementedError


class _Offset(_Effect):
    __slots__ = ()

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        return x + self.value


class _Gain(_Effect):
    __slots__ = ()

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        return x * self.value


class _Drift(_Effect):
    __slots__ = ()

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        return x + self.value * (t - self.fault.start)


class _Noise(_Effect):
    __slots__ = ("_rng",)

    def __init__(self, fault: Fault, rng: np.random.Generator) -> None:
        super().__init__(fault, rng)
        self._rng = rng

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        return x + self._rng.standard_normal(np.shape(x)) * self.value


class _Stuck(_Effect):
    """Holds the first sample it sees while active (its own state: a re-added fault starts
    afresh)."""

    __slots__ = ("_held",)

    def __init__(self, fault: Fault, rng: np.random.Generator) -> None:
        super().__init__(fault, rng)
        self._held: np.ndarray | None = None

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        if self._held is None:
            self._held = np.array(x, copy=True)
        return self._held.copy()


class _Dropout(_Effect):
    __slots__ = ()

    def __call__(self, x: np.ndarray, t: float) -> None:
        return None


_EFFECTS: dict[str, type[_Effect]] = {
    "offset": _Offset, "gain": _Gain, "drift": _Drift,
    "noise": _Noise, "stuck": _Stuck, "dropout": _Dropout,
}


def _remove_identical(registry: dict[_K, list[_V]], key: _K, fault: Fault,
                      fault_of: Callable[[_V], Fault]) -> None:
    """Drop the entry of ``registry[key]`` whose fault is the object ``fault``; drop the key
    when its list becomes empty (an absent key is the no-fault fast path)."""
    entries = registry[key]
    del entries[next(i for i, e in enumerate(entries) if fault_of(e) is fault)]
    if not entries:
        del registry[key]


class FaultSchedule:
    """The faults of one run, applied at time ``t`` (s of the run's clock).

    ``rng`` draws the ``noise`` faults' samples, so a seed makes them reproducible.
    """

    def __init__(self, faults: Iterable[Fault], rng: np.random.Generator) -> None:
        self._rng = rng
        self._faults: list[Fault] = []
        self._sensor: dict[tuple[str, str | None], list[_Effect]] = {}
        self._motor: dict[int, list[Fault]] = {}
        self._software: dict[str, list[Fault]] = {}
        for fault in faults:
            self.add(fault)

    @property
    def faults(self) -> tuple[Fault, ...]:
        """Every scheduled fault, in the order added."""
        return tuple(self._faults)

    def add(self, fault: Fault) -> None:
        """Schedule ``fault`` after the ones already there (its stuck state starts empty)."""
        self._faults.append(fault)
        kinds = TARGETS[fault.target].kinds
        if kinds == MOTOR_KINDS:
            self._motor.setdefault(motor_index(fault.target), []).append(fault)
        elif kinds == SOFTWARE_KINDS:
            self._software.setdefault(fault.target, []).append(fault)
        else:
            effect = _EFFECTS[fault.kind](fault, self._rng)
            self._sensor.setdefault((fault.target, fault.field), []).append(effect)

    def clear(self, target: str | None = None) -> None:
        """Remove every fault of ``target`` (of all targets when ``None``)."""
        if target is None:
            self._faults, self._sensor, self._motor, self._software = [], {}, {}, {}
            return
        if target not in TARGETS:
            raise ValueError(f"{target!r} is not a fault target, allowed: " + ", ".join(TARGETS))
        self._faults = [f for f in self._faults if f.target != target]
        self._sensor = {k: v for k, v in self._sensor.items() if k[0] != target}
        self._motor = {i: v for i, v in self._motor.items() if motor_target(i) != target}
        self._software.pop(target, None)

    def remove(self, fault: Fault) -> None:
        """Remove exactly the scheduled object ``fault`` and its state (a stuck fault's held
        value): matched by identity, so an equal fault added separately stays scheduled.

        Raises ValueError when ``fault`` is not scheduled.
        """
        index = next((i for i, f in enumerate(self._faults) if f is fault), None)
        if index is None:
            raise ValueError(f"{fault!r} is not scheduled")
        del self._faults[index]
        kinds = TARGETS[fault.target].kinds
        if kinds == MOTOR_KINDS:
            _remove_identical(self._motor, motor_index(fault.target), fault, lambda f: f)
        elif kinds == SOFTWARE_KINDS:
            _remove_identical(self._software, fault.target, fault, lambda f: f)
        else:
            _remove_identical(self._sensor, (fault.target, fault.field), fault,
                              lambda effect: effect.fault)

    def apply(self, target: str, field: str, t: float, vector: np.ndarray) -> np.ndarray | None:
        """The sample ``vector`` of ``field`` of sensor ``target`` as the active faults make it.

        ``None`` means no sample (dropout). Without an active fault the very input object is
        returned; the input is never modified. Units and frames are the field's (vocabulary).
        """
        effects = self._sensor.get((target, field))
        if effects is None:
            return vector
        out = vector
        for effect in effects:
            if effect.fault.active(t):
                result = effect(out, t)
                if result is None:
                    return None
                out = result
        return out

    def motor_effectiveness(self, n_motors: int, t: float) -> tuple[float, ...]:
        """l_i of each of ``n_motors`` motors at ``t`` (SPEC §6): 1 healthy, 0 failed.

        Several active effectiveness faults on one motor multiply; ``fail`` gives 0.
        """
        if not self._motor:
            return (1.0,) * n_motors
        highest = max(self._motor)
        if highest >= n_motors:
            raise ValueError(f"a fault targets {motor_target(highest)} but the vehicle has "
                             f"{n_motors} motors")
        effectiveness = [1.0] * n_motors
        for index, faults in self._motor.items():
            for fault in faults:
                if fault.kind != "stuck" and fault.active(t):
                    effectiveness[index] *= fault.value[0] if fault.kind == "effectiveness" else 0.0
        return tuple(effectiveness)

    def motors_stuck(self, n_motors: int, t: float) -> tuple[bool, ...]:
        """:meth:`motor_stuck` of each of ``n_motors`` motors at ``t``."""
        if not self._motor:
            return (False,) * n_motors
        return tuple(self.motor_stuck(i, t) for i in range(n_motors))

    def motor_stuck(self, index: int, t: float) -> bool:
        """Whether motor ``index`` (0-based) is stuck at ``t``: the plant then holds its output
        at the value it had when the fault started."""
        return any(f.kind == "stuck" and f.active(t) for f in self._motor.get(index, ()))

    def software_faults(self, target: str, t: float) -> tuple[Fault, ...]:
        """The covariance faults on estimator ``target`` (kf1, kf2) active at ``t``: each
        forces ``value[0]`` onto the covariance term named by its ``field``."""
        return tuple(f for f in self._software.get(target, ()) if f.active(t))
