"""The fault vocabulary shared by the simulator and the companion (DESIGN "Fault injection").

This module owns what a fault *is*: the targets that can fail, the fields of each target, the
kinds of fault valid for each, and the validation of a fault's value and time window. A fault
is data, written in a scenario as::

    [[faults]]
    target = "gps1"          # see TARGETS
    kind = "offset"          # see KINDS, and TARGETS[target].kinds
    field = "position"       # optional, the target's first field by default
    value = [5.0, 5.0, 0.0]  # 3 numbers for a vector field, one number for a scalar field
    start = 7.0              # s, optional (default 0: from the start of the run)
    end = 15.8               # s, optional (default: forever); active for start <= t < end

Targets, fields (units, frames) and kinds:

- ``gps1``, ``gps2``: ``position`` (NED, m), ``velocity`` (NED, m/s);
- ``imu1``..``imu3``: ``accel`` (body FRD specific force, m/s²), ``gyro`` (body FRD, rad/s);
- ``mag1``, ``mag2``: ``field`` (body FRD, gauss);
- ``lidar1``, ``lidar2``: ``distance`` (m); ``baro``: ``pressure`` (Pa);
- ``esc``: ``current`` (A, every motor's ESC alike);
- sensor kinds: ``offset`` (add value), ``gain`` (multiply by value), ``stuck`` (hold the first
  value seen in the window), ``drift`` (add value·(t − start), value per second), ``noise``
  (add zero-mean Gaussian noise of standard deviation value), ``dropout`` (no sample);
- ``motor1``..``motor8`` (the vehicle's own motor numbering), field ``output``: ``effectiveness``
  (value = l_i in [0, 1], SPEC §6 eq 1.1), ``fail`` (l_i = 0), ``stuck`` (output frozen);
- ``kf1``, ``kf2``: ``covariance`` with ``field`` naming the covariance term of the position
  block (``xx``, ``yy``, ``zz``, ``xy``, ``xz``, ``yz``; required) and value the number forced
  onto it (SPEC §7: P_zz = −0.1).

``stuck``, ``dropout`` and ``fail`` take no value. Applying faults over time is
:mod:`companion.faults.schedule`'s job.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import KW_ONLY, dataclass
from numbers import Real

from companion.config import ConfigTable

SENSOR_KINDS = ("offset", "gain", "stuck", "drift", "noise", "dropout")
MOTOR_KINDS = ("effectiveness", "fail", "stuck")
SOFTWARE_KINDS = ("covariance",)
#: every kind, in documentation order
KINDS = tuple(dict.fromkeys(SENSOR_KINDS + MOTOR_KINDS + SOFTWARE_KINDS))
#: kinds whose fault has no value
VALUELESS_KINDS = frozenset({"stuck", "dropout", "fail"})
#: the most motors a vehicle has (coaxial X8)
MAX_MOTORS = 8

_NO_VALUE = "kind {!r} takes no value"
#: allowed range of each entry of a value, by kind (unbounded when absent)
_VALUE_RANGES = {"effectiveness": (0.0, 1.0), "noise": (0.0, math.inf)}


class FaultError(ValueError):
    """A fault is malformed; ``key`` names the offending entry (target, kind, field, value...)."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.message = message
        super().__init__(f"fault key '{key}': {message}")

    def __reduce__(self):   # picklable across process pools despite the custom __init__
        return (type(self), (self.key, self.message))


@dataclass(frozen=True)
class TargetSpec:
    """What can fail on one target: its fields (name → value length; the first is the default
    field unless ``field_required``) and the kinds of fault valid for it."""

    fields: dict[str, int]
    kinds: tuple[str, ...]
    field_required: bool = False


def motor_target(index: int) -> str:
    """The target name of the motor with 0-based ``index`` (0 → ``motor1``)."""
    return f"motor{index + 1}"


def motor_index(target: str) -> int:
    """The 0-based index of a ``motorN`` target (``motor1`` → 0)."""
    return int(target.removeprefix("motor")) - 1


_GPS = TargetSpec({"position": 3, "velocity": 3}, SENSOR_KINDS)
_IMU = TargetSpec({"accel": 3, "gyro": 3}, SENSOR_KINDS)
_MAG = TargetSpec({"field": 3}, SENSOR_KINDS)
_LIDAR = TargetSpec({"distance": 1}, SENSOR_KINDS)
_MOTOR = TargetSpec({"output": 1}, MOTOR_KINDS)
_KF = TargetSpec(dict.fromkeys(("xx", "yy", "zz", "xy", "xz", "yz"), 1), SOFTWARE_KINDS,
                 field_required=True)

#: every fault target and what can fail on it
TARGETS: dict[str, TargetSpec] = {
    "gps1": _GPS, "gps2": _GPS,
    "imu1": _IMU, "imu2": _IMU, "imu3": _IMU,
    "mag1": _MAG, "mag2": _MAG,
    "lidar1": _LIDAR, "lidar2": _LIDAR,
    "baro": TargetSpec({"pressure": 1}, SENSOR_KINDS),
    "esc": TargetSpec({"current": 1}, SENSOR_KINDS),
    **{motor_target(i): _MOTOR for i in range(MAX_MOTORS)},
    "kf1": _KF, "kf2": _KF,
}


def resolve(target: str, kind: str, field: str | None) -> tuple[str, int]:
    """Check that ``kind`` and ``field`` exist for ``target``; return the field (the target's
    default when ``None``) and the length its value must have (0 for a valueless kind)."""
    spec = TARGETS.get(target)
    if spec is None:
        raise FaultError("target", f"{target!r} is not a fault target, allowed: "
                         + ", ".join(TARGETS))
    if kind not in KINDS:
        raise FaultError("kind", f"{kind!r} is not a fault kind, allowed: " + ", ".join(KINDS))
    if kind not in spec.kinds:
        raise FaultError("kind", f"{kind!r} is not valid for target {target!r}, allowed: "
                         + ", ".join(spec.kinds))
    fields = ", ".join(spec.fields)
    if field is None:
        if spec.field_required:
            raise FaultError("field", f"missing (required for target {target!r}), allowed: "
                             + fields)
        field = next(iter(spec.fields))
    elif field not in spec.fields:
        raise FaultError("field", f"{field!r} is not a field of target {target!r}, allowed: "
                         + fields)
    return field, 0 if kind in VALUELESS_KINDS else spec.fields[field]


def _is_number(v: object) -> bool:
    return isinstance(v, Real) and not isinstance(v, bool)


def _check_value(kind: str, target: str, field: str, length: int,
                 value: float | Iterable[float]) -> tuple[float, ...]:
    if isinstance(value, Real):
        values: tuple[object, ...] = (value,)
    else:
        try:
            values = tuple(value)
        except TypeError:
            raise FaultError("value", f"{value!r} is not a number or a list of numbers") from None
    if length == 0:
        if values:
            raise FaultError("value", _NO_VALUE.format(kind))
        return ()
    if len(values) != length:
        raise FaultError("value", f"has {len(values)} entries, expected {length} "
                         f"(field {field!r} of target {target!r})")
    lo, hi = _VALUE_RANGES.get(kind, (-math.inf, math.inf))
    for i, v in enumerate(values):
        key = "value" if length == 1 else f"value[{i}]"
        if not _is_number(v) or not math.isfinite(v):
            raise FaultError(key, f"{v!r} is not a finite number")
        if not lo <= v <= hi:
            raise FaultError(key, f"{v!r} is out of range for kind {kind!r}, "
                             f"allowed [{lo}, {hi}]")
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` on ``field`` of ``target`` with ``value``, active for start <= t < end.

    ``value`` is a tuple of floats of the field's length (a single number is accepted for a
    scalar field; empty for valueless kinds); ``field = None`` selects the target's default;
    ``start`` and ``end`` are seconds of the run's clock (``end = inf``: forever). Invalid
    combinations raise :class:`FaultError` naming the offending key.
    """

    target: str
    kind: str
    value: tuple[float, ...] = ()
    _: KW_ONLY
    field: str | None = None
    start: float = 0.0
    end: float = math.inf

    def __post_init__(self) -> None:
        field, length = resolve(self.target, self.kind, self.field)
        object.__setattr__(self, "field", field)
        object.__setattr__(self, "value",
                           _check_value(self.kind, self.target, field, length, self.value))
        if not _is_number(self.start) or not math.isfinite(self.start) or self.start < 0:
            raise FaultError("start", f"{self.start!r} is out of range, allowed [0, inf)")
        if not _is_number(self.end) or math.isnan(self.end) or self.end <= self.start:
            raise FaultError("end", f"{self.end!r} is out of range, allowed ({self.start}, inf]")
        object.__setattr__(self, "start", float(self.start))
        object.__setattr__(self, "end", float(self.end))

    def active(self, t: float) -> bool:
        """Whether the fault acts at time ``t`` (s): start <= t < end."""
        return self.start <= t < self.end


def fault_from_table(table: ConfigTable) -> Fault:
    """Read one fault table (module docstring); errors name the file and the table's key."""
    target = table.string("target")
    kind = table.string("kind")
    field_name = table.string("field") if table.has("field") else None
    try:
        field, length = resolve(target, kind, field_name)
    except FaultError as exc:
        raise table.error(exc.key, exc.message) from None
    value: tuple[float, ...]
    if length == 0:
        if table.has("value"):
            raise table.error("value", _NO_VALUE.format(kind))
        value = ()
    elif length == 1:
        value = (table.number("value"),)
    else:
        value = table.vector("value", length)
    start = table.number("start", default=0.0)
    end = table.number("end") if table.has("end") else math.inf
    table.finish()
    try:
        return Fault(target, kind, value, field=field, start=start, end=end)
    except FaultError as exc:
        raise table.error(exc.key, exc.message) from None


def faults_from_tables(tables: Iterable[ConfigTable]) -> tuple[Fault, ...]:
    """Read an array of fault tables (``[[faults]]``), in order."""
    return tuple(fault_from_table(t) for t in tables)
