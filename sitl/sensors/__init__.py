"""The simulator's sensors: the interface every sensor implements, the origin, the config reader.

A sensor turns the plant's truth (:class:`~sitl.physics.state.TruthState`,
:class:`~sitl.physics.state.MotorTruth`) into noisy measurements at its own rate. The world
drives every sensor of a :class:`~sitl.sensors.suite.SensorSuite` the same way::

    for sensor in suite.sensors:
        if sensor.due(t):
            fields = sensor.measure(truth, motors)       # {name: float array}, noise included
            ...                                         # fault injection edits or drops fields
            samples = sensor.to_samples(t, fields)      # list of companion.samples.Sample
            ...                                         # delivered sensor.latency_s later

(``sensor.sample(t, truth, motors)`` is the same without fault injection; the world asks
``due`` only from :meth:`Sensor.next_due_step` on, and builds ``motors`` only for a sensor
that reads them.)

Field names, units and frames per kind: IMU ``accel`` (m/s², body FRD, specific force) and
``gyro`` (rad/s, body FRD); GPS ``position`` (m, NED about the origin) and ``velocity`` (m/s,
NED); magnetometer ``field`` (gauss, body FRD); rangefinder ``distance`` (1-vector, m, along the
body z axis; +inf when the beam misses the ground); barometer ``pressure`` (1-vector, Pa); ESC
``current`` (A) and ``rpm`` (rev/min), one entry per motor.

Sensor kinds live in their own modules (imu, gps, magnetometer, rangefinder, barometer, esc);
each owns its model and its frozen config dataclass. The suite (``suite.py``) reads the TOML
and builds them; noise processes are in ``noise.py``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.config import ConfigError, ConfigTable
from companion.model.geodesy import GeodeticOrigin
from companion.samples import Sample
from sitl.physics.state import MotorTruth, TruthState

Fields = dict[str, np.ndarray]
"""A measurement before fault injection: field name → float array (see module docstring)."""

# Tolerance of the sample clock, in sample periods: absorbs the rounding of a world clock that
# accumulates t = k·dt, so that t = 0.1 (from 40 steps of 0.0025 s) counts as sample time 0.1.
_CLOCK_EPS = 1e-6


@dataclass(frozen=True)
class Origin:
    """Home: the NED origin (WGS-84 lat/lon in deg, altitude in m above MSL) and its Earth field.

    The Earth magnetic field there is given as total intensity (gauss), inclination (deg,
    positive down) and declination (deg, positive east of true north).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    field_gauss: float
    inclination_deg: float
    declination_deg: float

    @property
    def geodetic(self) -> GeodeticOrigin:
        """The NED origin alone (lat/lon deg, altitude m), as the companion's types take it."""
        return GeodeticOrigin(self.lat_deg, self.lon_deg, self.alt_m)

    @classmethod
    def from_table(cls, t: ConfigTable) -> Origin:
        return cls(
            lat_deg=t.number("lat_deg", -90.0, 90.0),
            lon_deg=t.number("lon_deg", -180.0, 180.0),
            alt_m=t.number("alt_m", -500.0, 9000.0),
            field_gauss=t.number("field_gauss", 0.2, 0.7),
            inclination_deg=t.number("inclination_deg", -90.0, 90.0),
            declination_deg=t.number("declination_deg", -180.0, 180.0),
        )


def as_vec3(a: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector field as the plain-float tuple the samples hold."""
    x, y, z = a.tolist()
    return (x, y, z)


class Sensor(ABC):
    """One sensor: its target name, sample rate and latency, its sample clock and its model.

    ``target`` is the fault-injection name ("imu1", "gps2", "baro", "esc", ...); ``instance``
    (0 for "imu1", 1 for "imu2", 0 for unnumbered targets) goes into the samples. Sample times
    are ``k / rate_hz`` for k = 0, 1, 2, ...: computed from k, never accumulated, so they do not
    drift. ``latency_s`` is the delay between measurement and delivery; the world applies it.
    """

    def __init__(self, target: str, rate_hz: float, latency_s: float) -> None:
        self.target = target
        self.instance = int(target[-1]) - 1 if target[-1].isdigit() else 0
        self.rate_hz = rate_hz
        self.latency_s = latency_s
        self._next_k = 0

    #: whether :meth:`measure` reads its ``motors`` argument (the world builds the motors'
    #: truth only for a sensor that does; the others get None)
    reads_motors = False

    def due(self, t: float) -> bool:
        """True when simulated time ``t`` (s) has reached the next sample time.

        Consumes that sample time: call it once per world step. If a step skips several sample
        times, one sample is due and the clock resumes at the first sample time after ``t``.
        """
        periods = t * self.rate_hz + _CLOCK_EPS
        if periods < self._next_k:
            return False
        self._next_k = math.floor(periods) + 1
        return True

    def next_due_step(self, dt: float, step: int) -> int:
        """The first k > ``step`` for which :meth:`due` at ``t = k·dt`` (a world's clock of
        step ``dt``, s) is true, by the same floating-point expression as :meth:`due`: the world
        need not ask before that step (the answer would be False, and change nothing)."""
        rate = self.rate_hz
        k = step + 1
        if (k * dt) * rate + _CLOCK_EPS >= self._next_k:
            return k          # due every step (a sensor at the world's rate)
        k = max(k, math.floor((self._next_k - _CLOCK_EPS) / (rate * dt)) - 1)   # ≤ the answer
        while (k * dt) * rate + _CLOCK_EPS < self._next_k:
            k += 1
        return k

    @abstractmethod
    def measure(self, truth: TruthState, motors: MotorTruth | None) -> Fields:
        """The sensor's reading of ``truth``/``motors`` now, with noise, bias and offsets
        (``motors`` may be None for a sensor that does not read them, :attr:`reads_motors`).

        Advances the sensor's noise processes; called once per due sample time.
        """

    @abstractmethod
    def to_samples(self, t: float, fields: Fields) -> list[Sample]:
        """Typed samples time-stamped ``t`` (s) of (possibly fault-injected) ``fields``.

        Empty when the reading is not valid (e.g. a rangefinder out of its range).
        """

    def sample(self, t: float, truth: TruthState, motors: MotorTruth | None) -> list[Sample]:
        """``to_samples(t, measure(truth, motors))``: the samples of a reading no fault edits
        (a sensor may override it to build the same values on floats, without the fields'
        arrays: the world calls it at every sample time of every untargeted sensor)."""
        return self.to_samples(t, self.measure(truth, motors))


class InstanceTable:
    """Reads one sensor instance's key from its own table, else from its kind's shared table.

    In ``[imu]`` every key is required and applies to all IMUs; ``[imu.imu2]`` may override any
    of them for IMU2 alone. Both values are range-checked, and errors name the table the value
    came from (``imu.accel_noise_density`` or ``imu.imu2.accel_noise_density``).
    """

    def __init__(self, shared: ConfigTable, own: ConfigTable) -> None:
        self.shared = shared
        self.own = own

    def number(self, key: str, lo: float | None = None, hi: float | None = None,
               **kwargs: Any) -> float:
        """See :meth:`companion.config.ConfigTable.number`."""
        fallback = self.shared.number(key, lo, hi, **kwargs)
        return self.own.number(key, lo, hi, default=fallback, **kwargs)

    def integer(self, key: str, lo: int | None = None, hi: int | None = None) -> int:
        """See :meth:`companion.config.ConfigTable.integer`."""
        return self.own.integer(key, lo, hi, default=self.shared.integer(key, lo, hi))

    def vector(self, key: str, length: int | None = None, lo: float | None = None,
               hi: float | None = None, **kwargs: Any) -> tuple[float, ...]:
        """See :meth:`companion.config.ConfigTable.vector`."""
        fallback = self.shared.vector(key, length, lo, hi, **kwargs)
        return self.own.vector(key, length, lo, hi, default=fallback, **kwargs)

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` naming the table that gave ``key``'s value."""
        return (self.own if self.own.has(key) else self.shared).error(key, message)
