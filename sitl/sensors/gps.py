"""Simulated GNSS receiver: NED position and velocity with receiver errors, as WGS-84 fixes.

Position (m, NED about the origin) reads ``truth + offset + n + g + c``: ``offset`` a fixed
per-receiver NED offset, ``n`` white noise and ``g`` a first-order Gauss–Markov error of
correlation time ``position_gm_tau_s`` — the receiver's own error (multipath, tracking noise)
— and ``c`` the error every receiver of the vehicle shares (:class:`CommonGpsError`: the
atmosphere's delays and the satellites' orbit and clock errors, which side-by-side receivers
tracking the same satellites see alike). Velocity (m/s, NED) reads ``truth + white noise``. :meth:`Gps.to_samples` converts the
position to latitude/longitude/altitude with ``pymap3d.ned2geodetic``'s WGS-84 conversion
(:meth:`companion.model.geodesy.GeodeticOrigin.to_geodetic`) about the origin (the
origin's altitude is used as the height of the reference point, so the altitude out is on the
same datum as the origin's: MSL in this simulator, which has no geoid model).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from companion.config import ConfigTable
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


@dataclass(frozen=True)
class GpsCommonConfig:
    """The position error shared by every receiver (``[gps_common]``): a first-order
    Gauss–Markov process per NED axis, stationary 1σ ``position_gm_m`` (m), correlation time
    ``position_gm_tau_s`` (s)."""

    position_gm_m: tuple[float, ...]
    position_gm_tau_s: float

    @classmethod
    def from_table(cls, t: ConfigTable) -> GpsCommonConfig:
        return cls(position_gm_m=t.vector("position_gm_m", 3, 0.0, 100.0),
                   position_gm_tau_s=t.number("position_gm_tau_s", 0.0, 36000.0, lo_open=True))


class CommonGpsError:
    """One realisation of the error the receivers share, as a function of time: every receiver
    sampled at time t reads the same value (m, NED), whatever its rate.

    Between two reads dt apart the process steps by the exact discretisation of
    ``ẋ = −x/τ + noise``: ``x ← a·x + σ·√(1 − a²)·w``, ``a = exp(−dt/τ)``; it starts in its
    stationary distribution N(0, σ²) at t = 0. Reads must come in non-decreasing time (a
    receiver asking at an earlier time gets the latest value).
    """

    def __init__(self, config: GpsCommonConfig, rng: np.random.Generator) -> None:
        self._std = np.array(config.position_gm_m, dtype=float)
        self._tau_s = config.position_gm_tau_s
        self._rng = rng
        self._t = 0.0
        self._value = self._std * rng.standard_normal(3)

    def at(self, t: float) -> np.ndarray:
        """The shared error at time ``t`` (s; read-only: add it into a fresh array)."""
        if t > self._t:
            a = math.exp(-(t - self._t) / self._tau_s)
            self._value = (a * self._value
                           + self._std * math.sqrt(1.0 - a * a) * self._rng.standard_normal(3))
            self._t = t
        return self._value


class Gps(Sensor):
    """One GNSS receiver; fields ``position`` (m, NED about the origin), ``velocity`` (m/s, NED).
    ``common``: the error it shares with the vehicle's other receivers (None: none)."""

    def __init__(self, config: GpsConfig, origin: Origin, rng: np.random.Generator,
                 common: CommonGpsError | None = None) -> None:
        super().__init__(config.target, config.rate_hz, config.latency_s)
        self._config = config
        self._origin = origin.geodetic
        self._offset = np.array(config.offset_ned_m)
        self._white = NoiseBlock(rng, config.position_white_m + config.velocity_white_m_s)
        self._wander = GaussMarkov(rng, config.position_gm_m, config.position_gm_tau_s,
                                   1.0 / config.rate_hz)
        self._common = common

    def measure(self, truth: TruthState, motors: MotorTruth | None) -> Fields:
        white = self._white.next()
        position = np.array(truth.position_ned) + self._offset + white[:3] + self._wander.next()
        if self._common is not None:
            position += self._common.at(truth.t)
        velocity = np.array(truth.velocity_ned) + white[3:]
        return {"position": position, "velocity": velocity}

    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        lat, lon, alt = self._origin.to_geodetic(*fields["position"].tolist())
        c = self._config
        return [GpsSample(t, self.instance, lat, lon, alt,
                          as_vec3(fields["velocity"]), c.fix_type, c.satellites, c.hdop)]
