"""Parameters of the fault-tolerant perception (SPEC §7): voter, detector, recovery choices.

This module owns the frozen parameter dataclasses and their loader from
``configs/perception/*.toml`` (read through :mod:`companion.config`, so every bad value fails
with an error naming the file, the key and the allowed range). Values are SI inside
(m, rad, s); the TOML keeps degrees in keys named ``_deg``. The meaning of each key is
documented in ``configs/perception/thesis.toml``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from companion.config import ConfigTable, load_toml
from companion.model.params import config_dir

#: The voted quantities (SPEC §7, Table 6.2) and the horizontal distance of Fig 6.13.
LINEAR_QUANTITIES = ("x", "y", "z", "horizontal")
ANGULAR_QUANTITIES = ("roll", "pitch", "yaw")
QUANTITIES = ("x", "y", "z", "roll", "pitch", "yaw", "horizontal")

#: Residual kinds between the redundant sensors of B1 and B2 (Table 6.3) and the TOML unit
#: suffix of their threshold; ``mag`` and ``gyro`` are converted from degrees.
RESIDUAL_UNITS = {"gps": "m", "mag": "deg", "lidar": "m", "accel": "m_s2", "gyro": "deg_s"}

#: sensor kinds whose readings are checked for freezing (noisy enough never to repeat exactly)
FROZEN_KINDS = ("lidar", "gyro", "accel")
#: residual kinds isolated against a held reference (held_reference.py), not the DM's pose
HELD_KINDS = ("lidar", "accel", "gyro")
#: sensor kinds whose silence is checked (the fault vocabulary's sensor families)
STALE_KINDS = ("imu", "gps", "mag", "lidar")

HARDWARE_RECOVERIES = ("sol1", "sol2", "sol3")
SOFTWARE_RECOVERIES = ("sol1", "sol2", "sol2_virtual", "sol3")


@dataclass(frozen=True)
class SoftThreshold:
    """Soft threshold (a, n) of one voted quantity (thesis eq 6.1, Table 6.2); ``a`` in SI."""

    a: float
    n: float

    def agreement(self, d: float) -> float:
        """Agreement indicator s_ij of a distance ``d`` ≥ 0 (thesis eq 6.1)."""
        if d <= self.a:
            return 1.0
        if d <= self.n * self.a:
            return self.n / (self.n - 1.0) * (1.0 - d / (self.n * self.a))
        return 0.0


@dataclass(frozen=True)
class VoterConfig:
    """One :class:`SoftThreshold` per name of :data:`QUANTITIES`."""

    thresholds: Mapping[str, SoftThreshold]


@dataclass(frozen=True)
class DetectorConfig:
    """Detection, isolation and identification parameters (SPEC §7 steps 1–4, Table 6.3).

    ``residual_thresholds`` and ``residual_tau_s`` are keyed by the names of
    :data:`RESIDUAL_UNITS`, thresholds in SI (m, rad, m/s², rad/s); a time constant of 0
    means the residual is used unfiltered.
    """

    isolation_epsilon: float
    confirm_cycles: int
    residual_thresholds: Mapping[str, float]
    residual_tau_s: Mapping[str, float]
    residual_detection: bool = False   # beyond the thesis: see detector.py "residual path"
    covariance_check: bool = False     # beyond the thesis: see detector.py "integrity path"
    #: beyond the thesis (detector.py "frozen path"): per FROZEN_KINDS, seconds of bit-identical
    #: readings after which the sensor is declared stuck; absent = not checked
    frozen_after_s: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: per FROZEN_KINDS, the least spread of the twin's readings (m, rad/s, m/s²) over the frozen
    #: time, net of one LSB per axis, that makes it a stuck sensor rather than a quiet vehicle
    frozen_twin_span: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: per FROZEN_KINDS, one LSB of the reading's wire encoding (m, rad/s, m/s²): readings are
    #: compared in these units (detector.py "frozen path")
    frozen_lsb: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: beyond the thesis (detector.py "stale path"): per STALE_KINDS, seconds without a sample
    #: after which a sensor whose twin still reports is faulty; absent = not checked
    stale_after_s: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    #: beyond the thesis (held_reference.py): the lidar, accelerometer and gyro references are
    #: held when the two sensors' readings differ by more than this fraction of the threshold…
    hold_fraction: float = 0.5
    #: beyond the thesis (detector.py ResidualFilter): the filtered residuals are RMS, not means
    residual_rms: bool = False
    #: … for at most this long (s), per HELD_KINDS (absent: the kind is not held, its deviations
    #: are NaN and the voter's DM test isolates it, as in the thesis)
    max_hold_s: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class RecoveryConfig:
    """Recovery solution chosen per fault type (SPEC §7, thesis §6.6.1–6.6.2), and after how
    many seconds of agreement a sensor recovered from is taken back (0: never, the thesis)."""

    hardware: str
    software: str
    restore_after_s: float = 0.0


@dataclass(frozen=True)
class PerceptionConfig:
    voter: VoterConfig
    detector: DetectorConfig
    recovery: RecoveryConfig


def _read_voter(table: ConfigTable) -> VoterConfig:
    thresholds: dict[str, SoftThreshold] = {}
    for name in QUANTITIES:
        q = table.section(name)
        if name in ANGULAR_QUANTITIES:
            a = math.radians(q.number("a_deg", 0.0, 180.0, lo_open=True))
        else:
            a = q.number("a_m", 0.0, 100.0, lo_open=True)
        # n > 1: eq 6.1 divides by n − 1, and n = 1 is the hard threshold.
        thresholds[name] = SoftThreshold(a=a, n=q.number("n", 1.0, 100.0, lo_open=True))
        q.finish()
    table.finish()
    return VoterConfig(MappingProxyType(thresholds))


def _read_detector(table: ConfigTable) -> DetectorConfig:
    epsilon = table.number("isolation_epsilon", 0.0, 1.0, hi_open=True)
    cycles = table.integer("confirm_cycles", 1, 1000)
    residual_detection = table.boolean("residual_detection", default=False)
    covariance_check = table.boolean("covariance_check", default=False)
    residual_rms = table.boolean("residual_rms", default=False)
    hold_fraction = table.number("hold_fraction", 0.0, 1.0, lo_open=True,
                                 default=DetectorConfig.hold_fraction)
    th_table = table.section("residual_threshold")
    tau_table = table.section("residual_tau_s")
    thresholds: dict[str, float] = {}
    taus: dict[str, float] = {}
    for kind, unit in RESIDUAL_UNITS.items():
        value = th_table.number(f"{kind}_{unit}", 0.0, 1000.0, lo_open=True)
        thresholds[kind] = math.radians(value) if unit.startswith("deg") else value
        taus[kind] = tau_table.number(kind, 0.0, 60.0)
    th_table.finish()
    tau_table.finish()
    frozen_table = table.table("frozen_after_s", optional=True)
    frozen: dict[str, float] = {}
    spans: dict[str, float] = {}
    lsbs: dict[str, float] = {}
    if frozen_table is not None:
        span_table = table.section("frozen_twin_span")
        lsb_table = table.section("frozen_lsb")
        for kind in FROZEN_KINDS:
            if frozen_table.has(kind):
                frozen[kind] = frozen_table.number(kind, 0.0, 60.0, lo_open=True)
                spans[kind] = span_table.number(kind, 0.0, 100.0)
                lsbs[kind] = lsb_table.number(kind, 0.0, 1.0, lo_open=True)
        frozen_table.finish()
        span_table.finish()
        lsb_table.finish()
    max_hold = _seconds_per_kind(table, "max_hold_s", HELD_KINDS)
    stale = _seconds_per_kind(table, "stale_after_s", STALE_KINDS)
    table.finish()
    return DetectorConfig(epsilon, cycles, MappingProxyType(thresholds), MappingProxyType(taus),
                          residual_detection, covariance_check, MappingProxyType(frozen),
                          MappingProxyType(spans), MappingProxyType(lsbs),
                          stale_after_s=MappingProxyType(stale), hold_fraction=hold_fraction,
                          residual_rms=residual_rms, max_hold_s=MappingProxyType(max_hold))


def _seconds_per_kind(table: ConfigTable, name: str, kinds: Sequence[str]) -> dict[str, float]:
    """The optional sub-table ``name`` of per-kind durations (s, in (0, 60]): the kinds it
    names; an unknown key is an error naming it."""
    sub = table.table(name, optional=True)
    if sub is None:
        return {}
    out = {kind: sub.number(kind, 0.0, 60.0, lo_open=True) for kind in kinds if sub.has(kind)}
    sub.finish()
    return out


def _read_recovery(table: ConfigTable) -> RecoveryConfig:
    config = RecoveryConfig(
        hardware=table.string("hardware", HARDWARE_RECOVERIES),
        software=table.string("software", SOFTWARE_RECOVERIES),
        restore_after_s=table.number("restore_after_s", 0.0, 600.0),
    )
    table.finish()
    return config


def load_perception_config(path: str | Path) -> PerceptionConfig:
    """Read and validate a perception TOML file (keys: ``configs/perception/thesis.toml``)."""
    root = load_toml(path)
    config = PerceptionConfig(
        voter=_read_voter(root.section("voter")),
        detector=_read_detector(root.section("detector")),
        recovery=_read_recovery(root.section("recovery")),
    )
    root.finish()
    return config


def perception_config_names() -> tuple[str, ...]:
    """The names of the perception configurations in ``configs/perception/`` (its
    ``filters.toml`` is the Kalman filters' own, :mod:`.filter_config`)."""
    return tuple(sorted(p.stem for p in (config_dir() / "perception").glob("*.toml")
                        if p.stem != "filters"))


def load_named_perception_config(name: str = "default") -> PerceptionConfig:
    """:func:`load_perception_config` of ``configs/perception/NAME.toml``."""
    return load_perception_config(config_dir() / "perception" / f"{name}.toml")
