"""Simulated downward rangefinder (Lidar Lite v3 class): distance along body z to flat ground.

The ground is the plane NED z = 0. The lens sits ``mount_height_m`` above the vehicle's
reference point along the body −z axis, and the beam points along body +z, so with
``cos(tilt) = R_nb[2][2]`` (the down component of the body z axis)

    d = −z / cos(tilt) + mount_height_m        (+ white noise)

which for a level vehicle is its height plus the mount height. When the beam points within
``max_tilt_deg`` of the horizon or upward (``cos(tilt) ≤ cos(max_tilt_deg)``) it misses the
ground: the distance is +inf. :meth:`Rangefinder.to_samples` returns no sample for a (possibly
fault-injected) distance outside ``[min_m, max_m]``, as a real rangefinder reports no valid
reading there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.samples import RangeSample, Sample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Fields, InstanceTable, Sensor
from sitl.sensors.noise import NoiseBlock


@dataclass(frozen=True)
class RangefinderConfig:
    """One rangefinder's rate, latency, noise (m), valid range (m), mount and tilt limit."""

    target: str
    rate_hz: float
    latency_s: float
    noise_m: float
    min_m: float
    max_m: float
    mount_height_m: float
    max_tilt_deg: float

    @classmethod
    def from_table(cls, target: str, t: InstanceTable) -> RangefinderConfig:
        config = cls(
            target=target,
            rate_hz=t.number("rate_hz", 1.0, 500.0),
            latency_s=t.number("latency_s", 0.0, 0.5),
            noise_m=t.number("noise_m", 0.0, 1.0),
            min_m=t.number("min_m", 0.0, 10.0),
            max_m=t.number("max_m", 0.0, 200.0, lo_open=True),
            mount_height_m=t.number("mount_height_m", -1.0, 1.0),
            max_tilt_deg=t.number("max_tilt_deg", 0.0, 90.0, lo_open=True, hi_open=True),
        )
        if config.max_m <= config.min_m:
            raise t.error("max_m", f"{config.max_m} must be greater than min_m {config.min_m}")
        return config


class Rangefinder(Sensor):
    """One downward rangefinder; field ``distance`` (1-vector, m, +inf when the beam misses)."""

    def __init__(self, config: RangefinderConfig, rng: np.random.Generator) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        self._config = config
        self._min_cos_tilt = math.cos(math.radians(config.max_tilt_deg))
        self._white = NoiseBlock(rng, [config.noise_m])

    def _reading(self, truth: TruthState) -> float:
        """The distance (m; +inf when the beam misses), on floats."""
        _, x, y, _ = truth.quaternion
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)
        # drawn every time: the stream must not depend on attitude
        (noise,) = self._white.next_values()
        if cos_tilt <= self._min_cos_tilt:
            return math.inf
        return (-truth.position_ned[2] / cos_tilt + self._config.mount_height_m) + noise

    def measure(self, truth: TruthState, motors: MotorTruth | None) -> Fields:
        return {"distance": np.array([self._reading(truth)])}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        return self._samples(t, float(fields["distance"][0]))

    def sample(self, t: float, truth: TruthState, motors: MotorTruth | None) -> list[Sample]:
        return self._samples(t, self._reading(truth))

    def _samples(self, t: float, distance: float) -> list[Sample]:
        """The sample of a ``distance`` (m) within the valid range, else none."""
        c = self._config
        if not c.min_m <= distance <= c.max_m:
            return []
        return [RangeSample(t, self.instance, distance, c.min_m, c.max_m)]
