"""Simulated barometer: ISA static pressure at the vehicle's altitude, with noise and slow drift.

Pressure (Pa) is the International Standard Atmosphere's troposphere law at the altitude above
MSL ``h = origin.alt_m − z``:

    p(h) = 101325 · (1 − 0.0065·h / 288.15)^(g0·M / (R·L))       (g0·M/(R·L) ≈ 5.2559)

plus white noise and a random-walk drift (the slow weather/thermal drift that makes a
barometer wander by a metre or so over minutes). The temperature reported is the configured
sensor temperature (°C), constant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import ConfigTable
from companion.model.params import GRAVITY_M_S2
from companion.samples import BaroSample, Sample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Fields, Sensor
from sitl.sensors.noise import NoiseBlock, RandomWalk

ISA_SEA_LEVEL_PA = 101325.0
ISA_SEA_LEVEL_K = 288.15
ISA_LAPSE_K_M = 0.0065
_AIR_MOLAR_MASS_KG_MOL = 0.0289644
_GAS_CONSTANT_J_MOL_K = 8.3144598
_ISA_EXPONENT = GRAVITY_M_S2 * _AIR_MOLAR_MASS_KG_MOL / (_GAS_CONSTANT_J_MOL_K * ISA_LAPSE_K_M)


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure (Pa) at ``alt_m`` metres above mean sea level (troposphere, < 11 km)."""
    return ISA_SEA_LEVEL_PA * (1.0 - ISA_LAPSE_K_M * alt_m / ISA_SEA_LEVEL_K) ** _ISA_EXPONENT


@dataclass(frozen=True)
class BarometerConfig:
    """The barometer's rate, latency, white noise (Pa), drift intensity (Pa/√s), temperature."""

    target: str
    rate_hz: float
    latency_s: float
    noise_pa: float
    drift_pa_rts: float
    temperature_c: float

    @classmethod
    def from_table(cls, t: ConfigTable) -> BarometerConfig:
        return cls(
            target="baro",
            rate_hz=t.number("rate_hz", 1.0, 200.0),
            latency_s=t.number("latency_s", 0.0, 0.5),
            noise_pa=t.number("noise_pa", 0.0, 100.0),
            drift_pa_rts=t.number("drift_pa_rts", 0.0, 10.0),
            temperature_c=t.number("temperature_c", -40.0, 85.0),
        )


class Barometer(Sensor):
    """The barometer; field ``pressure`` (1-vector, Pa)."""

    def __init__(self, config: BarometerConfig, alt0_m: float, rng: np.random.Generator) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        self._temperature_c = config.temperature_c
        self._alt0_m = alt0_m
        self._white = NoiseBlock(rng, [config.noise_pa])
        self._drift = RandomWalk(rng, [0.0], [config.drift_pa_rts / math.sqrt(config.rate_hz)])

    def _reading(self, truth: TruthState) -> float:
        """The pressure (Pa): (ISA pressure + white noise) + drift, on floats."""
        pressure = isa_pressure_pa(self._alt0_m - truth.position_ned[2])
        return (pressure + self._white.next_values()[0]) + self._drift.next_values()[0]

    def measure(self, truth: TruthState, motors: MotorTruth | None) -> Fields:
        return {"pressure": np.array([self._reading(truth)])}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        return [BaroSample(t, self.instance, float(fields["pressure"][0]), self._temperature_c)]

    def sample(self, t: float, truth: TruthState, motors: MotorTruth | None) -> list[Sample]:
        return [BaroSample(t, self.instance, self._reading(truth), self._temperature_c)]
