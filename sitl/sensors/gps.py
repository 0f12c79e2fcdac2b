"""Simulated GNSS receiver: NED position and velocity with receiver errors, as WGS-84 fixes.

Position (m, NED about the origin) reads ``truth + offset + n + g``: ``offset`` a fixed
per-receiver NED offset, ``n`` white noise, ``g`` a first-order Gauss–Markov error of
correlation time ``position_gm_tau_s`` (the slowly wandering error of a real receiver).
Velocity (m/s, NED) reads ``truth + white noise``. :meth:`Gps.to_samples` converts the
position to latitude/longitude/altitude with ``pymap3d.ned2geodetic`` about the origin (the
origin's altitude is used as the height of the reference point, so the altitude out is on the
same datum as the origin's: MSL in this simulator, which has no geoid model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

from companion.samples import GpsSample, Sample
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Fields, InstanceTable, Origin, Sensor, as_vec3
from sitl.sensors.noise import GaussMarkov, NoiseBlock


@dataclass(frozen=True)
class GpsConfig:
    """One receiver's rate, latency, error model (per NED axis) and fix report."""

    target: str
    rate_hz: float
    latency_s: float
    position_white_m: tuple[float, ...]
    position_gm_m: tuple[float, ...]
    position_gm_tau_s: float
    velocity_white_m_s: tuple[float, ...]
    offset_ned_m: tuple[float, ...]
    fix_type: int
    satellites: int
    hdop: float

    @classmethod
    def from_table(cls, target: str, t: InstanceTable) -> GpsConfig:
        return cls(
            target=target,
            rate_hz=t.number("rate_hz", 1.0, 20.0),
            latency_s=t.number("latency_s", 0.0, 1.0),
            position_white_m=t.vector("position_white_m", 3, 0.0, 100.0),
            position_gm_m=t.vector("position_gm_m", 3, 0.0, 100.0),
            position_gm_tau_s=t.number("position_gm_tau_s", 0.0, 3600.0, lo_open=True),
            velocity_white_m_s=t.vector("velocity_white_m_s", 3, 0.0, 10.0),
            offset_ned_m=t.vector("offset_ned_m", 3, -1000.0, 1000.0),
            fix_type=t.integer("fix_type", 0, 6),
            satellites=t.integer("satellites", 0, 64),
            hdop=t.number("hdop", 0.0, 99.99),
        )


class Gps(Sensor):
    """One GNSS receiver; fields ``position`` (m, NED about the origin), ``velocity`` (m/s, NED)."""

    def __init__(self, config: GpsConfig, origin: Origin, rng: np.random.Generator) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        self._config = config
        self._origin = origin
        self._offset = np.array(config.offset_ned_m)
        self._white = NoiseBlock(rng, config.position_white_m + config.velocity_white_m_s)
        self._wander = GaussMarkov(rng, config.position_gm_m, config.position_gm_tau_s,
                                   1.0 / config.rate_hz)

    def measure(self, truth: TruthState, motors: MotorTruth) -> Fields:
        white = self._white.next()
        position = np.array(truth.position_ned) + self._offset + white[:3] + self._wander.next()
        velocity = np.array(truth.velocity_ned) + white[3:]
        return {"position": position, "velocity": velocity}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        north, east, down = fields["position"].tolist()
        o = self._origin
        lat, lon, alt = pymap3d.ned2geodetic(north, east, down, o.lat_deg, o.lon_deg, o.alt_m)
        c = self._config
        return [GpsSample(t, self.instance, float(lat), float(lon), float(alt),
                          as_vec3(fields["velocity"]), c.fix_type, c.satellites, c.hdop)]
