"""Validation at the link's edge: which decoded samples are passed on, and which streams are stale.

This module owns the plausibility ("likelihood") checks of single samples
(:class:`SampleValidator`, one per sensor stream, and :class:`StreamValidators`, the set of
them), their limits (:class:`Limits`), the check of the NED origin (:func:`origin_refusal`) and of a
parameter's reported value (:func:`param_refusal`),
the freshness contract (:class:`Freshness`, ``configs/link/default.toml``) and the temporal
watchdog that enforces it (:class:`Watchdog`). A sample is rejected, and counted under the
first reason that applies, when:

* ``"nan"`` — its time or any value is NaN or infinite (a GPS's unknown HDOP excepted);
* ``"no_fix"`` — a GPS fix worse than ``Limits.gps_min_fix`` (3 = 3D);
* ``"range"`` — a value outside its physical range: ‖accel‖ ≥ 16 g, ‖gyro‖ ≥ 35 rad/s
  (2000 °/s), field outside 0.05–4 G, latitude/longitude outside ±90°/±180°, altitude or
  ground speed implausible, a rangefinder reading outside its own min/max, PWM outside
  800–2200 µs, ESC values outside theirs, the autopilot's estimate (LOCAL_POSITION_NED) farther
  than 100 km from its origin or faster than the GPS speed limit;
* ``"clock"`` — its time stamp is far from the stream's recent clock: the offset between its
  stamp and the time it was received (the caller's clock) differs from the last accepted
  sample's by more than ``Freshness.max_clock_jump_s``. Such a sample is rejected and changes
  nothing, so one far-future stamp cannot make every later sample "backwards". When the clock
  really moved (an autopilot reboot), ``Freshness.reanchor_samples`` consecutive samples that
  agree with each other (increasing stamps, offsets within the jump of one another) re-anchor
  the stream: the last of them is accepted. Without a receipt time (offline checks of a log's
  samples) this check is skipped;
* ``"duplicate"`` — its time equals the last accepted sample's of the stream (a repeated fix);
* ``"backwards"`` — its time is older than that.

A NED origin (GPS_GLOBAL_ORIGIN, or HOME_POSITION in a check) is refused, and counted under the pseudo-stream
``origin``, when a coordinate is non-finite (``"nan"``) or outside ±90°/±180° or the GPS
altitude range (``"range"``).

Nothing here raises on bad data. Streams are named like the fault vocabulary's targets:
``imu1``, ``gps2``, ``mag1``, ``lidar2``, ``baro1``, ``esc3`` (motor 3), ``motors`` (PWM),
``nav1`` (the autopilot's estimate).

The watchdog runs on the caller's clock (the time samples were *received*, not their stamps):
a stream is stale when no sample was *accepted* for its limit (so a stream whose samples are
all rejected goes stale too) — by default ``max(Freshness.periods × its requested period,
Freshness.min_s)``, or ``Freshness.limits_s[stream]``; each fresh→stale and stale→fresh
transition is an event with its time. ``Freshness.required`` are the streams the flight depends
on (perception's inputs); the companion's core falls back when one of them is stale.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from companion.config import load_toml
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import GRAVITY_M_S2, config_dir
from companion.samples import (BaroSample, EscSample, GpsSample, ImuSample, MagSample,
                               MotorPwmSample, NavSample, RangeSample, Sample, finite)

NAN, NO_FIX, RANGE, CLOCK = "nan", "no_fix", "range", "clock"
DUPLICATE, BACKWARDS = "duplicate", "backwards"
REASONS = (NAN, NO_FIX, RANGE, CLOCK, DUPLICATE, BACKWARDS)
ORIGIN = "origin"          # the pseudo-stream under which refused origins are counted
#: perception's inputs: the streams every controller's flight depends on
FLIGHT_STREAMS = ("imu1", "imu2", "gps1", "gps2", "mag1", "mag2", "lidar1", "lidar2")
#: ArduPilot's estimate (LOCAL_POSITION_NED): its freshness is asked of the watchdog by the
#: core (arming, the take-off point) and the recovery layer (corrected targets)
NAV_STREAM = "nav1"
_STREAM_NAME = r"^(imu|gps|mag|lidar|baro|esc|nav)[1-9]$|^motors$"
_STREAM_PREFIX = {ImuSample: "imu", GpsSample: "gps", MagSample: "mag", RangeSample: "lidar",
                  BaroSample: "baro", EscSample: "esc", NavSample: "nav"}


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
    nav_distance_max_m: float = 100_000.0     # the autopilot's estimate, from its EKF origin


@dataclass(frozen=True)
class Freshness:
    """The freshness contract of the streams and the clock check (s; module docstring)."""

    periods: float = 5.0             # a stream is stale after this many requested periods …
    min_s: float = 0.5               # … but never sooner than this
    limits_s: Mapping[str, float] = field(default_factory=dict)   # per-stream limits
    required: tuple[str, ...] = FLIGHT_STREAMS
    max_clock_jump_s: float = 2.0    # stamp-vs-receipt offset change that rejects a sample
    reanchor_samples: int = 5        # consistent samples that re-anchor a jumped clock

    def limit_s(self, stream: str, period_s: float | None) -> float:
        """How long ``stream`` (requested every ``period_s``, None: unknown) may go without
        an accepted sample."""
        if stream in self.limits_s:
            return self.limits_s[stream]
        return max(self.periods * period_s if period_s else 0.0, self.min_s)


def default_freshness_path() -> Path:
    return config_dir() / "link" / "default.toml"


def load_freshness(path: str | Path | None = None) -> Freshness:
    """The ``[freshness]`` table of a link config (default ``configs/link/default.toml``);
    bad or unknown keys raise a ConfigError naming the file, the key and the allowed range."""
    root = load_toml(path or default_freshness_path())
    table = root.section("freshness")
    limits = table.table("limits_s", optional=True)
    per_stream: dict[str, float] = {}
    if limits is not None:
        for stream in list(limits.keys()):
            if not re.match(_STREAM_NAME, stream):
                raise limits.error(stream, "not a stream name (imu1, gps2, mag1, lidar2, baro1, "
                                   "esc3, motors, nav1)")
            per_stream[stream] = limits.number(stream, 0.01, 60.0)
        limits.finish()
    freshness = Freshness(
        periods=table.number("periods", 1.0, 100.0),
        min_s=table.number("min_s", 0.01, 60.0),
        limits_s=per_stream,
        max_clock_jump_s=table.number("max_clock_jump_s", 0.01, 3600.0),
        reanchor_samples=table.integer("reanchor_samples", 1, 1000))
    table.finish()
    root.finish()
    return freshness


def param_refusal(value: float, low: float, high: float, integral: bool) -> str | None:
    """Why a parameter's PARAM_VALUE (any float32 on the wire: NaN, 1e30) cannot be used as a
    value in [``low``, ``high``] (an integer when ``integral``), or None when it can."""
    if math.isfinite(value) and low <= value <= high and (not integral or value == int(value)):
        return None
    return f"{value:g} is not {'an integer' if integral else 'a number'} in [{low:g}, {high:g}]"


def origin_refusal(origin: GeodeticOrigin, limits: Limits) -> tuple[str, str] | None:
    """(reason, why) ``origin`` is refused as the NED origin, or None when it is usable."""
    problem = origin.problem()   # not a point on Earth (GeodeticOrigin owns that rule)
    if problem is not None:
        kind, why = problem
        return {"nan": NAN, "range": RANGE}[kind], why
    if not _inside(origin.alt_m, limits.gps_alt_m):
        return RANGE, f"altitude {origin.alt_m:g} m outside {limits.gps_alt_m} m"
    return None


def stream_name(sample: Sample) -> str:
    """``imu1``, ``gps2``, … (instance + 1), ``esc<motor>``, ``motors`` for PWM."""
    if isinstance(sample, MotorPwmSample):
        return "motors"
    return f"{_STREAM_PREFIX[type(sample)]}{sample.instance + 1}"


def _norm(v: Iterable[float]) -> float:
    return math.sqrt(sum(x * x for x in v))


def _inside(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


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
    if isinstance(sample, NavSample):
        return (_norm(sample.position_ned) < lim.nav_distance_max_m
                and _norm(sample.velocity_ned) < lim.gps_speed_max_m_s)
    return all(_inside(p, lim.pwm_us) for p in sample.pwm_us)


class SampleValidator:
    """The checks of one stream: values, then its clock and time order against the last
    accepted sample (module docstring)."""

    def __init__(self, name: str, limits: Limits | None = None,
                 freshness: Freshness | None = None) -> None:
        self.name = name
        self.limits = limits or Limits()
        self.freshness = freshness or Freshness()
        self.last_t: float | None = None
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self._offset_s: float | None = None          # stamp − receipt of the last accepted
        self._jumped: list[tuple[float, float]] = []  # (stamp, offset) rejected as CLOCK

    def reason(self, sample: Sample, received_s: float | None = None) -> str | None:
        """Why ``sample`` received at ``received_s`` (the caller's clock, s; None: unknown)
        would be rejected (None: it would be accepted); changes nothing."""
        if not finite(sample):
            return NAN
        if isinstance(sample, GpsSample) and sample.fix_type < self.limits.gps_min_fix:
            return NO_FIX
        if not _in_range(sample, self.limits):
            return RANGE
        if received_s is not None and self._offset_s is not None:
            offset = sample.t - received_s
            if abs(offset - self._offset_s) > self.freshness.max_clock_jump_s:
                return None if self._reanchors(sample.t, offset) else CLOCK
        if self.last_t is not None:
            if sample.t == self.last_t:
                return DUPLICATE
            if sample.t < self.last_t:
                return BACKWARDS
        return None

    def _reanchors(self, t: float, offset_s: float) -> bool:
        """Whether this sample completes ``reanchor_samples`` consistent jumped samples."""
        run = self._consistent(t, offset_s)
        return len(run) + 1 >= self.freshness.reanchor_samples

    def _consistent(self, t: float, offset_s: float) -> list[tuple[float, float]]:
        """The jumped samples so far if (t, offset_s) continues them, else none."""
        if not self._jumped:
            return []
        last_t, last_offset = self._jumped[-1]
        if t > last_t and abs(offset_s - last_offset) <= self.freshness.max_clock_jump_s:
            return self._jumped
        return []

    def accept(self, sample: Sample, received_s: float | None = None) -> bool:
        """Whether ``sample`` (received at ``received_s``, see :meth:`reason`) passes; counts
        it either way."""
        why = self.reason(sample, received_s)
        offset = None if received_s is None else sample.t - received_s
        if why is not None:
            self.rejected[why] += 1
            if why == CLOCK:
                self._jumped = [*self._consistent(sample.t, offset), (sample.t, offset)]
            return False
        self._jumped.clear()
        self.last_t = sample.t
        self._offset_s = offset
        self.accepted += 1
        return True


class StreamValidators:
    """One :class:`SampleValidator` per stream, created at the stream's first sample, and the
    origin's check."""

    def __init__(self, limits: Limits | None = None, freshness: Freshness | None = None) -> None:
        self.limits = limits or Limits()
        self.freshness = freshness or Freshness()
        self.streams: dict[str, SampleValidator] = {}
        self.origin_rejected: Counter[str] = Counter()
        self.origin_refused: str | None = None       # why the latest origin was refused

    def accept(self, sample: Sample, received_s: float | None = None) -> bool:
        name = stream_name(sample)
        validator = self.streams.get(name)
        if validator is None:
            validator = self.streams[name] = SampleValidator(name, self.limits, self.freshness)
        return validator.accept(sample, received_s)

    def accept_origin(self, origin: GeodeticOrigin, source: str) -> bool:
        """Whether ``origin`` (from message ``source``) may be the NED origin; counts it."""
        refusal = origin_refusal(origin, self.limits)
        if refusal is None:
            return True
        self.origin_rejected[refusal[0]] += 1
        self.origin_refused = f"{source} refused: {refusal[1]}"
        return False

    @property
    def rejected(self) -> dict[str, dict[str, int]]:
        """Per stream, the rejected samples per reason (streams with none are omitted);
        refused origins under ``origin``."""
        out = {name: dict(v.rejected) for name, v in self.streams.items() if v.rejected}
        if self.origin_rejected:
            out[ORIGIN] = dict(self.origin_rejected)
        return out


@dataclass(frozen=True, slots=True)
class WatchdogEvent:
    """Stream ``stream`` became stale (``stale`` True) or fresh again at time ``t`` (s)."""

    t: float
    stream: str
    stale: bool


class Watchdog:
    """Per-stream temporal watchdog on the caller's clock (see the module docstring).

    A stream is watched from its first :meth:`feed`; ``period_s`` (the stream's requested
    interval, None when unknown) and ``freshness`` set its limit
    (:meth:`Freshness.limit_s`).
    """

    def __init__(self, freshness: Freshness | None = None) -> None:
        self.freshness = freshness or Freshness()
        self._last: dict[str, float] = {}
        self._deadline: dict[str, float] = {}
        self.stale: set[str] = set()

    def feed(self, stream: str, now: float, period_s: float | None = None) -> WatchdogEvent | None:
        """An accepted sample of ``stream`` at ``now``: the stale→fresh event, if it was stale."""
        self._last[stream] = now
        self._deadline[stream] = self.freshness.limit_s(stream, period_s)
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

    def overdue(self, streams: Iterable[str], now: float, *, unseen: bool) -> list[str]:
        """Of ``streams``, those past their limit at ``now`` (s) — and, when ``unseen``, those
        never fed."""
        return [s for s in streams if (s not in self._last and unseen) or (
            s in self._last and now - self._last[s] > self._deadline[s])]

    def describe(self, stream: str, now: float) -> str:
        """``"imu1: no accepted sample for 0.52 s (limit 0.5 s)"`` (or ``never``)."""
        if stream not in self._last:
            return f"{stream}: no accepted sample yet"
        return (f"{stream}: no accepted sample for {now - self._last[stream]:.2f} s "
                f"(limit {self._deadline[stream]:g} s)")
