"""The simulator's world: a deterministic clock stepping plant, wind, faults and sensors.

``World.step(pwm_us)`` advances simulated time by one plant step (default 400 Hz) and returns
the sensor samples delivered during that step. Each sensor samples at its own rate; its
measurement passes through the fault schedule (the shared vocabulary of
:mod:`companion.faults`) and is delivered ``latency_s`` later, stamped with the time it was
measured. Everything random draws from generators spawned from one seed, so the same seed and
the same commands give bit-identical trajectories and sensor streams.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from companion.faults import Fault, FaultSchedule
from companion.model.params import VehicleParams
from companion.samples import Sample
from sitl.physics.plant import Plant
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors.suite import SensorSuite, SensorSuiteConfig
from sitl.wind import WindConfig, WindModel

_ZERO3 = (0.0, 0.0, 0.0)
_EPS_S = 1e-9


class World:
    """Plant + wind + sensors + faults of one vehicle, in simulated time (s)."""

    def __init__(
        self,
        vehicle: VehicleParams,
        sensors: SensorSuiteConfig,
        *,
        wind: WindConfig | None = None,
        faults: Sequence[Fault] = (),
        seed: int = 0,
        rate_hz: float = 400.0,
        position_ned: Sequence[float] = _ZERO3,
        yaw_rad: float = 0.0,
        pwm_us: Sequence[float] | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.seed = seed
        self.plant = Plant(vehicle, rate_hz, position_ned, yaw_rad, pwm_us)
        self.dt = self.plant.dt
        self._steps = 0
        sensor_seed, wind_seed, fault_seed = np.random.SeedSequence(seed).spawn(3)
        self.sensors = SensorSuite(sensors, vehicle.n_motors, vehicle.rotor.f_max_n, sensor_seed)
        self._wind_seed = wind_seed
        self.wind = None if wind is None else WindModel(wind, np.random.default_rng(wind_seed), self.dt)
        self.faults = FaultSchedule(faults, np.random.default_rng(fault_seed))
        self._pending = [(sensor, deque()) for sensor in self.sensors.sensors]
        self.air_velocity_ned: tuple[float, float, float] = _ZERO3
        self.wind_force_ned: tuple[float, float, float] = _ZERO3

    @property
    def t(self) -> float:
        """Simulated time of the last step, s (``k·dt``: no accumulated rounding)."""
        return self._steps * self.dt

    def truth(self) -> TruthState:
        return self.plant.truth()

    def motors(self) -> MotorTruth:
        return self.plant.motors()

    def set_wind(self, config: WindConfig | None) -> None:
        """Fly through the wind of ``config`` from the next step on (``None``: still air).

        The new model's generator comes from the k-th child of the wind's seed sequence at the
        k-th call (``SeedSequence.spawn``), so the same seed and the same changes at the same
        steps give the same wind, and the sensors' and faults' streams are untouched. Gusts and
        the force ramp keep using the run's clock; the turbulence restarts from its stationary
        distribution.
        """
        if config is None:
            self.wind = None
            self.air_velocity_ned = self.wind_force_ned = _ZERO3
            return
        (seed,) = self._wind_seed.spawn(1)
        self.wind = WindModel(config, np.random.default_rng(seed), self.dt)

    def step(self, pwm_us: Sequence[float]) -> list[Sample]:
        """Advance one plant step with motor PWM commands (µs, vehicle motor order)."""
        t0 = self.t
        n = self.vehicle.n_motors
        effectiveness = self.faults.motor_effectiveness(n, t0)
        stuck = self.faults.motors_stuck(n, t0)
        if self.wind is not None:
            s = self.plant.state
            air = self.air_velocity_ned
            airspeed = math.sqrt((s[3] - air[0]) ** 2 + (s[4] - air[1]) ** 2 + (s[5] - air[2]) ** 2)
            self.air_velocity_ned, self.wind_force_ned = self.wind.step(t0, -s[2], airspeed)
        self.plant.step(pwm_us, effectiveness, stuck, self.air_velocity_ned, self.wind_force_ned)
        self._steps += 1
        return self._sample(self.t)

    def _sample(self, t: float) -> list[Sample]:
        """Measure every sensor due at ``t`` (s) and deliver what its latency releases now.

        With no fault scheduled the fault schedule would return every field unchanged, so the
        measurement is queued as it is (this runs every step for every sensor)."""
        truth = self.plant.truth()
        motors = self.plant.motors()
        faulted = bool(self.faults.faults)
        due_by = t + _EPS_S
        delivered: list[Sample] = []
        for sensor, queue in self._pending:
            if sensor.due(t):
                fields = sensor.measure(truth, motors)
                if faulted:
                    fields = self._inject(sensor.target, t, fields)
                if fields is not None:
                    queue.append((t + sensor.latency_s, t, fields))
            while queue and queue[0][0] <= due_by:
                _, t_measured, fields = queue.popleft()
                delivered.extend(sensor.to_samples(t_measured, fields))
        return delivered

    def _inject(self, target: str, t: float, fields: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
        """Pass each measured field through the fault schedule; ``None`` when dropped out."""
        out = {}
        for name, value in fields.items():
            faulted = self.faults.apply(target, name, t, value)
            if faulted is None:
                return None
            out[name] = faulted
        return out
