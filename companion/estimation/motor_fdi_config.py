"""Parameters of motor fault detection and isolation (SPEC §6) and of the response policy.

This module owns the frozen parameter dataclasses and their loader from
``configs/fdi/*.toml`` (read through :mod:`companion.config`: a bad value fails with an error
naming the file, the key and the allowed range). The meaning of every key is documented in
``configs/fdi/motor.toml``. Units: s, A, N, N·m, µs; effectiveness l ∈ [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from companion.config import ConfigTable, load_toml
from companion.model.params import config_dir

RESPONSE_ACTIONS = ("report", "land", "mode")


@dataclass(frozen=True)
class DecisionConfig:
    """Levels of the effectiveness estimate and how long it must stay below them."""

    failed_max_effectiveness: float
    partial_max_effectiveness: float
    failed_persist_s: float
    partial_persist_s: float


@dataclass(frozen=True)
class CurrentConfig:
    """ESC-current detector: current model, validity gate, filters, liveness of an ESC."""

    idle_current_a: float
    max_current_a: float
    min_expected_current_a: float
    expected_time_constant_s: float
    ratio_time_constant_s: float
    live_tolerance: float
    live_s: float


@dataclass(frozen=True)
class ModelConfig:
    """Model-based detector: filters, thrust scale, residual weights, tests and gates."""

    imu_instance: int
    derivative_time_constant_s: float
    command_lag_s: float
    residual_time_constant_s: float
    thrust_scale_time_constant_s: float
    thrust_scale_range: tuple[float, float]
    sigma: tuple[float, float, float, float]     # [N, N·m, N·m, N·m]
    min_fit: float
    min_significance: float
    divergence_us: float
    baseline_time_constant_s: float
    min_throttle: float
    airborne_settle_s: float
    max_gap_s: float
    # the complete-loss path: its own filters, bars and persistence
    fast_derivative_time_constant_s: float
    fast_command_lag_s: float
    fast_residual_time_constant_s: float
    fast_min_fit: float
    fast_min_significance: float
    fast_persist_s: float


@dataclass(frozen=True)
class ResponseConfig:
    """What the response policy returns near the fault-tolerance limit."""

    action: str               # one of RESPONSE_ACTIONS
    mode: str | None          # the flight mode for action "mode" ("LAND" for "land")
    max_failed_motors: int
    min_thrust_margin: float


@dataclass(frozen=True)
class MotorFdiConfig:
    decision: DecisionConfig
    current: CurrentConfig
    model: ModelConfig
    response: ResponseConfig
    source: str


def _decision(t: ConfigTable) -> DecisionConfig:
    config = DecisionConfig(
        failed_max_effectiveness=t.number("failed_max_effectiveness", 0.0, 1.0, hi_open=True),
        partial_max_effectiveness=t.number("partial_max_effectiveness", 0.0, 1.0, hi_open=True),
        failed_persist_s=t.number("failed_persist_s", 0.0, 10.0),
        partial_persist_s=t.number("partial_persist_s", 0.0, 10.0),
    )
    if config.partial_max_effectiveness <= config.failed_max_effectiveness:
        raise t.error("partial_max_effectiveness",
                      f"{config.partial_max_effectiveness} must be greater than "
                      f"failed_max_effectiveness {config.failed_max_effectiveness}")
    t.finish()
    return config


def _current(t: ConfigTable) -> CurrentConfig:
    config = CurrentConfig(
        idle_current_a=t.number("idle_current_a", 0.0, 10.0),
        max_current_a=t.number("max_current_a", 0.0, 200.0, lo_open=True),
        min_expected_current_a=t.number("min_expected_current_a", 0.0, 200.0, lo_open=True),
        expected_time_constant_s=t.number("expected_time_constant_s", 0.0, 10.0),
        ratio_time_constant_s=t.number("ratio_time_constant_s", 0.0, 10.0),
        live_tolerance=t.number("live_tolerance", 0.0, 1.0, lo_open=True),
        live_s=t.number("live_s", 0.0, 60.0),
    )
    if config.max_current_a <= config.idle_current_a:
        raise t.error("max_current_a", f"{config.max_current_a} must be greater than "
                                       f"idle_current_a {config.idle_current_a}")
    t.finish()
    return config


def _model(t: ConfigTable) -> ModelConfig:
    scale = t.vector("thrust_scale_range", 2, 0.0, 100.0, lo_open=True)
    if scale[1] < scale[0]:
        raise t.error("thrust_scale_range", f"{list(scale)} must be [low, high]")
    sigma = t.vector("sigma", 4, 0.0, 1000.0, lo_open=True)
    config = ModelConfig(
        imu_instance=t.integer("imu_instance", 0, 2),
        derivative_time_constant_s=t.number("derivative_time_constant_s", 0.0, 1.0,
                                            lo_open=True),
        command_lag_s=t.number("command_lag_s", 0.0, 1.0),
        residual_time_constant_s=t.number("residual_time_constant_s", 0.0, 10.0),
        thrust_scale_time_constant_s=t.number("thrust_scale_time_constant_s", 0.0, 600.0,
                                              lo_open=True),
        thrust_scale_range=(scale[0], scale[1]),
        sigma=(sigma[0], sigma[1], sigma[2], sigma[3]),
        min_fit=t.number("min_fit", 0.0, 1.0, lo_open=True),
        min_significance=t.number("min_significance", 0.0, 1000.0),
        divergence_us=t.number("divergence_us", 0.0, 1000.0),
        baseline_time_constant_s=t.number("baseline_time_constant_s", 0.0, 60.0),
        min_throttle=t.number("min_throttle", 0.0, 1.0, lo_open=True, hi_open=True),
        airborne_settle_s=t.number("airborne_settle_s", 0.0, 60.0),
        max_gap_s=t.number("max_gap_s", 0.0, 10.0, lo_open=True),
        fast_derivative_time_constant_s=t.number("fast_derivative_time_constant_s", 0.0, 1.0,
                                                 lo_open=True),
        fast_command_lag_s=t.number("fast_command_lag_s", 0.0, 1.0),
        fast_residual_time_constant_s=t.number("fast_residual_time_constant_s", 0.0, 10.0),
        fast_min_fit=t.number("fast_min_fit", 0.0, 1.0, lo_open=True),
        fast_min_significance=t.number("fast_min_significance", 0.0, 1000.0),
        fast_persist_s=t.number("fast_persist_s", 0.0, 10.0),
    )
    t.finish()
    return config


def _response(t: ConfigTable) -> ResponseConfig:
    action = t.string("action", RESPONSE_ACTIONS)
    if action == "mode":
        mode: str | None = t.string("mode")
        if not mode:
            raise t.error("mode", "must name a flight mode (e.g. 'RTL')")
    else:
        if t.has("mode"):
            raise t.error("mode", f"only used with action = 'mode', not {action!r}")
        mode = "LAND" if action == "land" else None
    config = ResponseConfig(
        action=action, mode=mode,
        max_failed_motors=t.integer("max_failed_motors", 1, 8),
        min_thrust_margin=t.number("min_thrust_margin", 0.0, 10.0),
    )
    t.finish()
    return config


def load_motor_fdi_config(path: str | Path) -> MotorFdiConfig:
    """Read and validate a motor FDI file (see ``configs/fdi/motor.toml``)."""
    root = load_toml(path)
    config = MotorFdiConfig(
        decision=_decision(root.section("decision")),
        current=_current(root.section("current")),
        model=_model(root.section("model")),
        response=_response(root.section("response")),
        source=str(path),
    )
    root.finish()
    return config


def load_named_motor_fdi_config(name: str = "motor") -> MotorFdiConfig:
    """:func:`load_motor_fdi_config` of ``configs/fdi/NAME.toml``."""
    return load_motor_fdi_config(config_dir() / "fdi" / f"{name}.toml")
