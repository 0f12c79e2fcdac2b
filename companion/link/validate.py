"""Validation at the link's edge: which decoded samples are passed on, and which streams are stale.

This module owns the plausibility ("likelihood") checks of single samples
(:class:`SampleValidator`, one per sensor stream, and :class:`StreamValidators`, the set of
them), their limits (:class:`Limits`) and the temporal watchdog (:class:`Watchdog`). A sample
is rejected, and counted under the first reason that applies, when:

* ``"nan"`` — its time or any value is NaN or infinite (a GPS's unknown HDOP excepted);
* ``"no_fix"`` — a GPS fix worse than ``Limits.gps_min_fix`` (3 = 3D);
* ``"range"`` — a value outside its physical range: ‖accel‖ ≥ 16 g, ‖gyro‖ ≥ 35 rad/s
  (2000 °/s), field outside 0.05–4 G, latitude/longitude outside ±90°/±180°, altitude or
  ground speed implausible, a rangefinder reading outside its own min/max, PWM outside
  800–2200 µs, ESC values outside theirs;
* ``"duplicate"`` — its time equals the last accepted sample's of the stream (a repeated fix);
* ``"backwards"`` — its time is older than that.

Nothing here raises on bad data. Streams are named like the fault vocabulary's targets:
``imu1``, ``gps2``, ``mag1``, ``lidar2``, ``baro1``, ``esc3`` (motor 3), ``motors`` (PWM).

The watchdog runs on the caller's clock (the time samples were *received*, not their stamps):
a stream is stale when no sample was accepted for ``max(3 periods, timeout_s)``; each
fresh→stale and stale→fresh transition is an event with its time.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

from companion.model.params import GRAVITY_M_S2
from companion.samples import (BaroSample, EscSample, GpsSample, ImuSample, MagSample,
                               MotorPwmSample, RangeSample, Sample)

NAN, NO_FIX, RANGE, DUPLICATE, BACKWARDS = "nan", "no_fix", "range", "duplicate", "backwards"
REASONS = (NAN, NO_FIX, RANGE, DUPLICATE, BACKWARDS)
_STREAM_PREFIX = {ImuSample: "imu", GpsSample: "gps", MagSample: "mag", RangeSample: "lidar",
                  BaroSample: "baro", EscSample: "esc"}


@dataclass(frozen=True, slots=True)
class Limits:
    """Physical ranges a sample must be inside (SI units; bounds are exclusive for norms)."""

    accel_max_m_s2: float = 16.0 * GRAVITY_M_S2
    gyro_max_rad_s: float = 35.0
    field_gauss: tuple[float, float] = (0.05, 4.0)
    gps_min_fix: int = 3
    gps_alt_m: tuple[float, float] = (-500.0, 10000.0)
    gps_speed_max_m_s: float = 100.0
    pressure_pa: tuple[float, float] = (10_000.0, 120_000.0)
    temperature_c: tuple[float, float] = (-60.0, 150.0)
    pwm_us: tuple[float, float] = (800.0, 2200.0)
    esc_rpm_max: float = 100_000.0
    esc_voltage_max_v: float = 100.0
    esc_current_a: tuple[float, float] = (-20.0, 500.0)


def stream_name(sample: Sample) -> str:
    """``imu1``, ``gps2``, … (instance + 1), ``esc<motor>``, ``motors`` for PWM."""
    if isinstance(sample, MotorPwmSample):
        return "motors"
    return f"{_STREAM_PREFIX[type(sample)]}{sample.instance + 1}"


def _finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def _norm(v: Iterable[float]) -> float:
    return math.sqrt(sum(x * x for x in v))


def _inside(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


def _values(sample: Sample) -> tuple[float, ...]:
    """Every number of ``sample`` that must be finite."""
    if isinstance(sample, ImuSample):
        return (*sample.accel, *sample.gyro)
    if isinstance(sample, MagSample):
        return sample.field
    if isinstance(sample, GpsSample):
        return (sample.lat_deg, sample.lon_deg, sample.alt_m, *sample.vel_ned)
    if isinstance(sample, RangeSample):
        return (sample.distance_m, sample.min_m, sample.max_m)
    if isinstance(sample, BaroSample):
        return (sample.pressure_pa, sample.temperature_c)
    if isinstance(sample, EscSample):
        return (sample.rpm, sample.current_a, sample.voltage_v, sample.temperature_c)
    return sample.pwm_us


def _in_range(sample: Sample, lim: Limits) -> bool:
    if isinstance(sample, ImuSample):
        return _norm(sample.accel) < lim.accel_max_m_s2 and _norm(sample.gyro) < lim.gyro_max_rad_s
    if isinstance(sample, MagSample):
        return lim.field_gauss[0] < _norm(sample.field) < lim.field_gauss[1]
    if isinstance(sample, GpsSample):
        return (abs(sample.lat_deg) <= 90.0 and abs(sample.lon_deg) <= 180.0
                and _inside(sample.alt_m, lim.gps_alt_m)
                and _norm(sample.vel_ned[:2]) < lim.gps_speed_max_m_s)
    if isinstance(sample, RangeSample):
        return 0.0 <= sample.min_m < sample.max_m and _inside(
            sample.distance_m, (sample.min_m, sample.max_m))
    if isinstance(sample, BaroSample):
        return (_inside(sample.pressure_pa, lim.pressure_pa)
                and _inside(sample.temperature_c, lim.temperature_c))
    if isinstance(sample, EscSample):
        return (0.0 <= sample.rpm <= lim.esc_rpm_max
                and 0.0 <= sample.voltage_v <= lim.esc_voltage_max_v
                and _inside(sample.current_a, lim.esc_current_a)
                and _inside(sample.temperature_c, lim.temperature_c))
    return all(_inside(p, lim.pwm_us) for p in sample.pwm_us)


class SampleValidator:
    """The checks of one stream: values, then time order against the last accepted sample."""

    def __init__(self, name: str, limits: Limits | None = None) -> None:
        self.name = name
        self.limits = limits or Limits()
        self.last_t: float | None = None
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def reason(self, sample: Sample) -> str | None:
        """Why ``sample`` would be rejected (None: it would be accepted); changes nothing."""
        if not math.isfinite(sample.t) or not _finite(_values(sample)):
            return NAN
        if isinstance(sample, GpsSample) and sample.fix_type < self.limits.gps_min_fix:
            return NO_FIX
        if not _in_range(sample, self.limits):
            return RANGE
        if self.last_t is not None:
            if sample.t == self.last_t:
                return DUPLICATE
            if sample.t < self.last_t:
                return BACKWARDS
        return None

    def accept(self, sample: Sample) -> bool:
        """Whether ``sample`` passes; counts it either way."""
        why = self.reason(sample)
        if why is not None:
            self.rejected[why] += 1
            return False
        self.last_t = sample.t
        self.accepted += 1
        return True


class StreamValidators:
    """One :class:`SampleValidator` per stream, created at the stream's first sample."""

    def __init__(self, limits: Limits | None = None) -> None:
        self.limits = limits or Limits()
        self.streams: dict[str, SampleValidator] = {}

    def accept(self, sample: Sample) -> bool:
        name = stream_name(sample)
        validator = self.streams.get(name)
        if validator is None:
            validator = self.streams[name] = SampleValidator(name, self.limits)
        return validator.accept(sample)

    @property
    def rejected(self) -> dict[str, dict[str, int]]:
        """Per stream, the rejected samples per reason (streams with none are omitted)."""
        return {name: dict(v.rejected) for name, v in self.streams.items() if v.rejected}


@dataclass(frozen=True, slots=True)
class WatchdogEvent:
    """Stream ``stream`` became stale (``stale`` True) or fresh again at time ``t`` (s)."""

    t: float
    stream: str
    stale: bool


class Watchdog:
    """Per-stream temporal watchdog on the caller's clock (see the module docstring).

    A stream is watched from its first :meth:`feed`; ``period_s`` (the stream's expected
    interval, None when unknown) sets its deadline to ``max(3·period_s, timeout_s)``.
    """

    def __init__(self, timeout_s: float = 0.5) -> None:
        self.timeout_s = timeout_s
        self._last: dict[str, float] = {}
        self._deadline: dict[str, float] = {}
        self.stale: set[str] = set()

    def feed(self, stream: str, now: float, period_s: float | None = None) -> WatchdogEvent | None:
        """An accepted sample of ``stream`` at ``now``: the stale→fresh event, if it was stale."""
        self._last[stream] = now
        self._deadline[stream] = max(3.0 * period_s if period_s else 0.0, self.timeout_s)
        if stream in self.stale:
            self.stale.discard(stream)
            return WatchdogEvent(now, stream, False)
        return None

    @property
    def streams(self) -> tuple[str, ...]:
        """The streams watched so far (first accepted sample seen)."""
        return tuple(self._last)

    def check(self, now: float) -> list[WatchdogEvent]:
        """The streams that went stale by ``now`` (each reported once per outage)."""
        events = []
        for stream, last in self._last.items():
            if stream not in self.stale and now - last > self._deadline[stream]:
                self.stale.add(stream)
                events.append(WatchdogEvent(now, stream, True))
        return events
