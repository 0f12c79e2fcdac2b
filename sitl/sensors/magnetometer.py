"""Simulated magnetometer (compass): the origin's Earth field seen in body FRD axes, gauss.

The Earth field in NED is ``F·[cos I·cos D, cos I·sin D, sin I]`` from the origin's total
intensity F, inclination I and declination D (:class:`~sitl.sensors.Origin`); it is constant
over the small area a flight covers. The reading is ``R_nbᵀ·field_ned + hard_iron + n``: the
field rotated into the body by the truth attitude, a fixed body-frame hard-iron offset (what is
left after calibration) and white noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.model.frames import rotate_ned_to_body
from companion.samples import MagSample, Sample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Fields, InstanceTable, Origin, Sensor, as_vec3
from sitl.sensors.noise import NoiseBlock


def earth_field_ned(origin: Origin) -> tuple[float, float, float]:
    """The origin's Earth magnetic field in NED axes, gauss."""
    inc = math.radians(origin.inclination_deg)
    dec = math.radians(origin.declination_deg)
    horizontal = origin.field_gauss * math.cos(inc)
    return (horizontal * math.cos(dec), horizontal * math.sin(dec),
            origin.field_gauss * math.sin(inc))


@dataclass(frozen=True)
class MagnetometerConfig:
    """One magnetometer's rate, latency, white noise (gauss) and hard-iron offset (gauss, body)."""

    target: str
    rate_hz: float
    latency_s: float
    noise_gauss: float
    hard_iron_gauss: tuple[float, ...]

    @classmethod
    def from_table(cls, target: str, t: InstanceTable) -> MagnetometerConfig:
        return cls(
            target=target,
            rate_hz=t.number("rate_hz", 1.0, 200.0),
            latency_s=t.number("latency_s", 0.0, 0.5),
            noise_gauss=t.number("noise_gauss", 0.0, 0.1),
            hard_iron_gauss=t.vector("hard_iron_gauss", 3, -1.0, 1.0),
        )


class Magnetometer(Sensor):
    """One magnetometer; field ``field`` (gauss, body FRD)."""

    def __init__(self, config: MagnetometerConfig, origin: Origin,
                 rng: np.random.Generator) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        self._field_ned = earth_field_ned(origin)
        self._hard_iron = tuple(map(float, config.hard_iron_gauss))
        self._white = NoiseBlock(rng, [config.noise_gauss] * 3)

    def _reading(self, truth: TruthState) -> tuple[float, float, float]:
        """The field (gauss, body FRD): (rotated Earth field + hard iron) + white noise per
        axis, on floats (the sums the arrays did: 100 samples a second, numpy costs more)."""
        bx, by, bz = rotate_ned_to_body(truth.quaternion, self._field_ned)
        hx, hy, hz = self._hard_iron
        nx, ny, nz = self._white.next_values()
        return ((bx + hx) + nx, (by + hy) + ny, (bz + hz) + nz)

    def measure(self, truth: TruthState, motors: MotorTruth | None) -> Fields:
        return {"field": np.array(self._reading(truth))}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        return [MagSample(t, self.instance, as_vec3(fields["field"]))]

    def sample(self, t: float, truth: TruthState, motors: MotorTruth | None) -> list[Sample]:
        return [MagSample(t, self.instance, self._reading(truth))]
