"""Simulated IMU (accelerometer + gyroscope, body FRD): white noise, turn-on bias, bias random walk.

Each axis reads ``truth + b + n``: the accelerometer the plant's specific force (m/s², ≈ [0, 0,
−9.81] at rest), the gyro the body rates (rad/s). ``n`` is white noise of standard deviation
``noise_density·√rate_hz`` (a density in units/√Hz sampled at ``rate_hz``); ``b`` is a bias
drawn once at power-on from N(0, bias²) that then random-walks with intensity ``bias_walk``
(units/s/√Hz, i.e. its std grows as ``bias_walk·√t``). The noise comes pre-drawn in blocks
(``noise.py``), so :meth:`Imu.measure` costs a few additions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.samples import ImuSample, Sample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Fields, InstanceTable, Sensor, as_vec3
from sitl.sensors.noise import NoiseBlock, RandomWalk


@dataclass(frozen=True)
class ImuConfig:
    """One IMU's rate, latency and noise parameters (units in the field names; see module doc)."""

    target: str
    rate_hz: float
    latency_s: float
    accel_noise_m_s2_rthz: float
    accel_bias_m_s2: float
    accel_bias_walk_m_s3_rthz: float
    gyro_noise_rad_s_rthz: float
    gyro_bias_rad_s: float
    gyro_bias_walk_rad_s2_rthz: float

    @classmethod
    def from_table(cls, target: str, t: InstanceTable) -> ImuConfig:
        return cls(
            target=target,
            rate_hz=t.number("rate_hz", 200.0, 8000.0),
            latency_s=t.number("latency_s", 0.0, 0.1),
            accel_noise_m_s2_rthz=t.number("accel_noise_m_s2_rthz", 0.0, 1.0),
            accel_bias_m_s2=t.number("accel_bias_m_s2", 0.0, 2.0),
            accel_bias_walk_m_s3_rthz=t.number("accel_bias_walk_m_s3_rthz", 0.0, 0.1),
            gyro_noise_rad_s_rthz=t.number("gyro_noise_rad_s_rthz", 0.0, 0.1),
            gyro_bias_rad_s=t.number("gyro_bias_rad_s", 0.0, 0.5),
            gyro_bias_walk_rad_s2_rthz=t.number("gyro_bias_walk_rad_s2_rthz", 0.0, 0.1),
        )


class Imu(Sensor):
    """Accelerometer and gyro of one IMU; fields ``accel`` (m/s²) and ``gyro`` (rad/s), body FRD."""

    def __init__(self, config: ImuConfig, rng: np.random.Generator) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        c = config
        root_rate = math.sqrt(c.rate_hz)
        self._white = NoiseBlock(rng, [c.accel_noise_m_s2_rthz * root_rate] * 3
                                 + [c.gyro_noise_rad_s_rthz * root_rate] * 3)
        turn_on = rng.standard_normal(6) * ([c.accel_bias_m_s2] * 3 + [c.gyro_bias_rad_s] * 3)
        self._bias = RandomWalk(rng, turn_on, [c.accel_bias_walk_m_s3_rthz / root_rate] * 3
                                + [c.gyro_bias_walk_rad_s2_rthz / root_rate] * 3)

    def _reading(self, truth: TruthState) -> tuple[float, float, float, float, float, float]:
        """Accelerometer x, y, z (m/s²) and gyro x, y, z (rad/s), body FRD: truth + white +
        bias per axis, (t + n) + b as the array sums did, on floats: the IMUs are sampled
        every 400 Hz step, and one numpy call costs more than these sums."""
        fx, fy, fz = truth.specific_force_body
        p, q, r = truth.rates_body
        n = self._white.next_values()
        b = self._bias.next_values()
        return ((fx + n[0]) + b[0], (fy + n[1]) + b[1], (fz + n[2]) + b[2],
                (p + n[3]) + b[3], (q + n[4]) + b[4], (r + n[5]) + b[5])

    def measure(self, truth: TruthState, motors: MotorTruth | None) -> Fields:
        out = np.array(self._reading(truth))
        return {"accel": out[:3], "gyro": out[3:]}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        return [ImuSample(t, self.instance, as_vec3(fields["accel"]), as_vec3(fields["gyro"]))]

    def sample(self, t: float, truth: TruthState, motors: MotorTruth | None) -> list[Sample]:
        # the floats of _reading as they are: what to_samples would read back from the arrays
        ax, ay, az, p, q, r = self._reading(truth)
        return [ImuSample(t, self.instance, (ax, ay, az), (p, q, r))]
