"""Noise and tuning parameters of the perception branches, from ``configs/perception/filters.toml``.

This module owns the frozen parameter dataclasses of the Kalman branch filters
(:mod:`.branch_filter`) and of the dynamic-model branch (:mod:`.dynamic_model`) and their
loader (through :mod:`companion.config`: a bad value fails naming the file, key and range),
and the link files ``configs/filters/NAME.toml`` (:func:`load_named_link_filter_config`): what
one kind of link's sensor time stamps mean, set over those defaults — today the GNSS receiver
lag between a fix's measurement and its stamp (``ardupilot``: ArduPilot stamps GPS_RAW_INT on
reception).
Values are SI inside (m, s, rad); the TOML keeps degrees in keys named ``_deg``. Each key's
meaning, unit and source is documented in ``configs/perception/filters.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from companion.config import ConfigTable, load_toml
from companion.model.params import config_dir

#: the link files shipped in ``configs/filters/`` (what ``ftc run --link-filters`` accepts)
LINK_FILTERS = ("ardupilot",)


@dataclass(frozen=True)
class ProcessNoise:
    """Continuous white-noise densities of the branch filter's process model."""

    accel_noise_m_s2_rthz: float
    velocity_walk_m_s_rts: float
    gyro_noise_rad_s_rthz: float
    gyro_bias_walk_rad_s2_rthz: float
    max_dt_s: float


@dataclass(frozen=True)
class MeasurementNoise:
    """1σ measurement noises (SI) and the gates that decide when a measurement is used."""

    gps_position_m: tuple[float, float, float]
    gps_velocity_m_s: tuple[float, float]      # north, east: no vertical velocity on the link
    lidar_m: float
    mag_heading_rad: float
    accel_tilt_m_s2: float
    accel_tilt_gate_m_s2: float
    accel_tilt_every: int
    lidar_max_tilt_rad: float
    gps_max_age_s: float
    gps_receiver_lag_s: float


@dataclass(frozen=True)
class InitialUncertainty:
    """1σ of the state of a filter started without a fix."""

    position_m: float
    velocity_m_s: float
    tilt_rad: float
    heading_rad: float
    gyro_bias_rad_s: float


@dataclass(frozen=True)
class DynamicModelConfig:
    """Time constants (s) pulling the DM's velocity and rates toward the voted differences."""

    velocity_tau_s: float
    rate_tau_s: float


@dataclass(frozen=True)
class FilterConfig:
    process: ProcessNoise
    measurement: MeasurementNoise
    initial: InitialUncertainty
    dynamic_model: DynamicModelConfig


def _positive(table: ConfigTable, key: str, hi: float) -> float:
    return table.number(key, 0.0, hi, lo_open=True)


def _positive_deg(table: ConfigTable, key: str, hi: float) -> float:
    return math.radians(_positive(table, key, hi))


def _read_process(t: ConfigTable) -> ProcessNoise:
    config = ProcessNoise(
        accel_noise_m_s2_rthz=_positive(t, "accel_noise_m_s2_rthz", 1.0),
        velocity_walk_m_s_rts=t.number("velocity_walk_m_s_rts", 0.0, 10.0),
        gyro_noise_rad_s_rthz=_positive(t, "gyro_noise_rad_s_rthz", 1.0),
        gyro_bias_walk_rad_s2_rthz=t.number("gyro_bias_walk_rad_s2_rthz", 0.0, 1.0),
        max_dt_s=_positive(t, "max_dt_s", 1.0),
    )
    t.finish()
    return config


def _read_measurement(t: ConfigTable) -> MeasurementNoise:
    gps_pos = t.vector("gps_position_m", 3, 0.0, 100.0, lo_open=True)
    gps_vel = t.vector("gps_velocity_m_s", 2, 0.0, 100.0, lo_open=True)
    config = MeasurementNoise(
        gps_position_m=(gps_pos[0], gps_pos[1], gps_pos[2]),
        gps_velocity_m_s=(gps_vel[0], gps_vel[1]),
        lidar_m=_positive(t, "lidar_m", 10.0),
        mag_heading_rad=_positive_deg(t, "mag_heading_deg", 180.0),
        accel_tilt_m_s2=_positive(t, "accel_tilt_m_s2", 100.0),
        accel_tilt_gate_m_s2=_positive(t, "accel_tilt_gate_m_s2", 100.0),
        accel_tilt_every=t.integer("accel_tilt_every", 1, 1000),
        lidar_max_tilt_rad=_positive_deg(t, "lidar_max_tilt_deg", 89.0),
        gps_max_age_s=t.number("gps_max_age_s", 0.0, 10.0),
        gps_receiver_lag_s=t.number("gps_receiver_lag_s", 0.0, 1.0),
    )
    t.finish()
    return config


def _read_initial(t: ConfigTable) -> InitialUncertainty:
    config = InitialUncertainty(
        position_m=_positive(t, "position_m", 1e5),
        velocity_m_s=_positive(t, "velocity_m_s", 100.0),
        tilt_rad=_positive_deg(t, "tilt_deg", 90.0),
        heading_rad=_positive_deg(t, "heading_deg", 360.0),
        gyro_bias_rad_s=_positive(t, "gyro_bias_rad_s", 1.0),
    )
    t.finish()
    return config


def _read_dynamic_model(t: ConfigTable) -> DynamicModelConfig:
    config = DynamicModelConfig(
        velocity_tau_s=t.number("velocity_tau_s", 0.0, 100.0),
        rate_tau_s=t.number("rate_tau_s", 0.0, 100.0),
    )
    t.finish()
    return config


def load_filter_config(path: str | Path) -> FilterConfig:
    """Read and validate a filter TOML file (keys: ``configs/perception/filters.toml``)."""
    root = load_toml(path)
    config = FilterConfig(
        process=_read_process(root.section("process")),
        measurement=_read_measurement(root.section("measurement")),
        initial=_read_initial(root.section("initial")),
        dynamic_model=_read_dynamic_model(root.section("dynamic_model")),
    )
    root.finish()
    return config


def load_named_filter_config(name: str = "filters") -> FilterConfig:
    """:func:`load_filter_config` of ``configs/perception/NAME.toml``."""
    return load_filter_config(config_dir() / "perception" / f"{name}.toml")


def load_link_filter_config(base: FilterConfig, path: str | Path) -> FilterConfig:
    """``base`` with what a link file sets (``configs/filters/NAME.toml``: ``[measurement]
    gps_receiver_lag_s``, s, 0–1, required); any other key is an error naming the file."""
    root = load_toml(path)
    t = root.section("measurement")
    lag = t.number("gps_receiver_lag_s", 0.0, 1.0)
    t.finish()
    root.finish()
    return replace(base, measurement=replace(base.measurement, gps_receiver_lag_s=lag))


def load_named_link_filter_config(link: str, name: str = "filters") -> FilterConfig:
    """:func:`load_named_filter_config` of ``name`` with ``configs/filters/LINK.toml`` over it."""
    return load_link_filter_config(load_named_filter_config(name),
                                   config_dir() / "filters" / f"{link}.toml")
