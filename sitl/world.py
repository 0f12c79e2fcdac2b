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
from sitl.sensors import Sensor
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
        self._n_motors = vehicle.n_motors
        self._steps = 0
        sensor_seed, wind_seed, fault_seed = np.random.SeedSequence(seed).spawn(3)
        self.sensors = SensorSuite(sensors, vehicle.n_motors, vehicle.rotor.f_max_n, sensor_seed)
        self._wind_seed = wind_seed
        self.wind = None if wind is None else WindModel(wind, np.random.default_rng(wind_seed), self.dt)
        self.faults = FaultSchedule(faults, np.random.default_rng(fault_seed))
        self._feeds = [_Feed(sensor) for sensor in self.sensors.sensors]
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
        t0 = self._steps * self.dt     # self.t, inlined: this runs every step
        n = self._n_motors
        effectiveness = self.faults.motor_effectiveness(n, t0)
        stuck = self.faults.motors_stuck(n, t0)
        if self.wind is not None:
            s = self.plant.state
            air = self.air_velocity_ned
            airspeed = math.sqrt((s[3] - air[0]) ** 2 + (s[4] - air[1]) ** 2 + (s[5] - air[2]) ** 2)
            self.air_velocity_ned, self.wind_force_ned = self.wind.step(t0, -s[2], airspeed)
        self.plant.step(pwm_us, effectiveness, stuck, self.air_velocity_ned, self.wind_force_ned)
        self._steps += 1
        return self._sample(self._steps * self.dt)

    def _sample(self, t: float) -> list[Sample]:
        """Measure every sensor due at ``t`` (s) and deliver what its latency releases now.

        This runs every step for every sensor, so it does no work it need not: a sensor is
        asked whether it is due only from the step its clock can be due at
        (:meth:`Sensor.next_due_step`); the motors' truth is built only for a sensor that
        reads it; a sensor no scheduled fault targets gives its samples directly
        (:meth:`Sensor.sample`: the fault schedule would return its fields unchanged), and
        one whose latency releases them at once skips its queue."""
        truth = self.plant.truth()
        motors = None
        faults = self.faults.faults
        targeted = {fault.target for fault in faults} if faults else ()
        step = self._steps
        due_by = t + _EPS_S
        delivered: list[Sample] = []
        for feed in self._feeds:
            sensor, queue = feed.sensor, feed.queue
            if step >= feed.next_step:
                if sensor.due(t):
                    if motors is None and sensor.reads_motors:
                        motors = self.plant.motors()
                    if sensor.target in targeted:
                        fields = self._inject(sensor.target, t,
                                              sensor.measure(truth, motors))
                        samples = [] if fields is None else sensor.to_samples(t, fields)
                    else:
                        samples = sensor.sample(t, truth, motors)
                    released = t + sensor.latency_s
                    if not queue and released <= due_by:
                        delivered.extend(samples)
                    else:
                        queue.append((released, samples))
                feed.next_step = sensor.next_due_step(self.dt, step)
            while queue and queue[0][0] <= due_by:
                delivered.extend(queue.popleft()[1])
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


class _Feed:
    """One sensor of the world, its samples in flight (delivery time s, samples) and the
    first world step at which it can be due (:meth:`Sensor.next_due_step`)."""

    __slots__ = ("sensor", "queue", "next_step")

    def __init__(self, sensor: Sensor) -> None:
        self.sensor = sensor
        self.queue: deque[tuple[float, list[Sample]]] = deque()
        self.next_step = 0
