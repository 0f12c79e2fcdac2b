"""Fault injection: the one fault vocabulary shared with the simulator, and its schedule.

:mod:`~companion.faults.vocabulary` says what a fault is (targets, fields, kinds, validation,
reading ``[[faults]]`` tables); :mod:`~companion.faults.schedule` applies faults over time to
sensor samples, motors and estimators.
"""

from companion.faults.schedule import FaultSchedule
from companion.faults.vocabulary import (
    KINDS,
    TARGETS,
    Fault,
    FaultError,
    TargetSpec,
    fault_from_table,
    faults_from_tables,
)

__all__ = [
    "KINDS",
    "TARGETS",
    "Fault",
    "FaultError",
    "FaultSchedule",
    "TargetSpec",
    "fault_from_table",
    "faults_from_tables",
]
