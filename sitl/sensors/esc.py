"""Simulated ESC telemetry per motor: rpm, current following the motor's load, voltage, temperature.

Per motor i (SPEC §6):

* rpm = |ω_i|·60/(2π) + white noise, from the rotor's actual speed (a failed rotor coasts
  down over about a second, :mod:`sitl.physics.plant`);
* current: the target ``I_target = l_i · expected_current_a(healthy_thrust_i)`` — what a
  healthy motor would draw for the same command (:mod:`companion.model.esc`, shared with the
  companion's FDI), scaled by the motor's effectiveness l_i: the motor's current is its drive
  torque, which a failure removes at once (the coasting rotor draws none) — is followed
  through a first-order lag of time constant ``current_time_constant_s``, the ESC's current
  filtering (after a complete failure the reading decays to zero in about a second, as the
  thesis's ESCs did, while the rotor's thrust and rpm fall on the same time scale), plus
  white noise;
* voltage and temperature: configured constants.

Readings below zero (noise about a stopped motor) are clipped to 0. :meth:`EscTelemetry.measure`
runs only at the telemetry rate, so the lag is advanced exactly over the time since the
previous call (first-order hold: the target is taken to vary linearly between the two calls,
which is exact for ramps and puts a step that happened somewhere in between at its midpoint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import ConfigTable
from companion.model.esc import expected_current_a
from companion.samples import EscSample, Sample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Fields, Sensor
from sitl.sensors.noise import NoiseBlock

_RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class EscConfig:
    """ESC telemetry rate, latency, current model and lag, noise and the constant readings."""

    target: str
    rate_hz: float
    latency_s: float
    idle_current_a: float
    max_current_a: float
    current_time_constant_s: float
    current_noise_a: float
    rpm_noise: float
    voltage_v: float
    temperature_c: float

    @classmethod
    def from_table(cls, t: ConfigTable) -> EscConfig:
        config = cls(
            target="esc",
            rate_hz=t.number("rate_hz", 1.0, 100.0),
            latency_s=t.number("latency_s", 0.0, 0.5),
            idle_current_a=t.number("idle_current_a", 0.0, 10.0),
            max_current_a=t.number("max_current_a", 0.0, 200.0, lo_open=True),
            current_time_constant_s=t.number("current_time_constant_s", 0.0, 10.0,
                                             lo_open=True),
            current_noise_a=t.number("current_noise_a", 0.0, 10.0),
            rpm_noise=t.number("rpm_noise", 0.0, 1000.0),
            voltage_v=t.number("voltage_v", 0.0, 100.0, lo_open=True),
            temperature_c=t.number("temperature_c", -40.0, 150.0),
        )
        if config.max_current_a <= config.idle_current_a:
            raise t.error("max_current_a", f"{config.max_current_a} must be greater than "
                                           f"idle_current_a {config.idle_current_a}")
        return config


class EscTelemetry(Sensor):
    """Telemetry of ``n_motors`` ESCs; fields ``current`` (A) and ``rpm``, one entry per motor.

    ``f_max_n`` is the vehicle's per-motor thrust limit (N), the scale of the current model.
    """

    reads_motors = True

    def __init__(self, config: EscConfig, n_motors: int, f_max_n: float,
                 rng: np.random.Generator) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        self._config = config
        self._f_max_n = f_max_n
        self._n = n_motors
        self._white = NoiseBlock(rng, [config.current_noise_a] * n_motors
                                 + [config.rpm_noise] * n_motors)
        self._t_last: float | None = None
        self._target = np.zeros(n_motors)
        self._current = np.zeros(n_motors)

    def _target_current_a(self, motors: MotorTruth) -> np.ndarray:
        c = self._config
        healthy = expected_current_a(motors.healthy_thrust_n, self._f_max_n,
                                     c.idle_current_a, c.max_current_a)
        return np.asarray(motors.effectiveness) * healthy

    def _advance_lag(self, t: float, target: np.ndarray) -> None:
        """Move the lagged current from the last call to ``t`` under a linear target ramp."""
        if self._t_last is None:
            self._current = target  # steady state at switch-on
        elif t > self._t_last:
            ratio = (t - self._t_last) / self._config.current_time_constant_s
            decay = math.exp(-ratio)
            ramp = -math.expm1(-ratio) / ratio  # τ/h·(1 − e^(−h/τ))
            self._current = (target + (self._current - self._target) * decay
                             - (target - self._target) * ramp)
        self._t_last = t
        self._target = target

    def measure(self, truth: TruthState, motors: MotorTruth) -> Fields:
        self._advance_lag(truth.t, self._target_current_a(motors))
        noise = self._white.next()
        n = self._n
        current = np.maximum(self._current + noise[:n], 0.0)
        rpm = np.maximum(np.abs(np.asarray(motors.speed_rad_s)) * _RPM_PER_RAD_S + noise[n:], 0.0)
        return {"current": current, "rpm": rpm}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        c = self._config
        return [EscSample(t, i, rpm, current, c.voltage_v, c.temperature_c)
                for i, (rpm, current) in enumerate(zip(fields["rpm"].tolist(),
                                                       fields["current"].tolist()))]
