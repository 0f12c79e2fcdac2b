"""The world's per-step shortcuts deliver exactly the samples of asking every sensor every step.

World._sample skips sensors whose clock cannot be due yet (Sensor.next_due_step), builds the
motors' truth only for the ESC, lets a sensor no fault targets build its samples directly
(Sensor.sample) and skips the latency queue when nothing waits in it (issue 11's speed-up).
:class:`_ReferenceWorld` below is the plain algorithm those replace: every sensor asked
``due`` every step, every reading measured into arrays, passed through the fault schedule,
queued with its latency and converted at delivery. The comparisons are exact (``==`` on the
samples' floats), because the claim is bit-identity (the golden outputs pin these streams).
Seeded worlds; commands vary per step so that every sensor sees a moving vehicle.
"""

from __future__ import annotations

import math
from collections import deque

import pytest

from companion.faults import Fault
from companion.model.params import load_named_vehicle
from companion.samples import Sample
from sitl.sensors import Sensor
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.wind import WindConfig
from sitl.world import World

SENSORS = load_sensor_config(default_sensor_config_path())


class _ReferenceWorld(World):
    """A world sampling its sensors the plain way (module docstring)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._queues = [(sensor, deque()) for sensor in self.sensors.sensors]

    def _sample(self, t: float) -> list[Sample]:
        truth, motors = self.plant.truth(), self.plant.motors()
        delivered: list[Sample] = []
        for sensor, queue in self._queues:
            if sensor.due(t):
                fields = self._inject(sensor.target, t, sensor.measure(truth, motors))
                if fields is not None:
                    queue.append((t + sensor.latency_s, t, fields))
            while queue and queue[0][0] <= t + 1e-9:
                _, t_measured, fields = queue.popleft()
                delivered.extend(sensor.to_samples(t_measured, fields))
        return delivered


def _fly(world_type: type[World], vehicle: str, seconds: float, faults: tuple[Fault, ...],
         wind: WindConfig | None, late: tuple[tuple[int, Fault], ...] = ()) -> list[Sample]:
    params = load_named_vehicle(vehicle)
    hover = list(params.hover_pwm_us())
    world = world_type(params, SENSORS, seed=5, wind=wind, faults=faults,
                       position_ned=(0.0, 0.0, -5.0), pwm_us=hover)
    samples: list[Sample] = []
    for k in range(round(seconds / world.dt)):
        for step, fault in late:
            if k == step:
                world.faults.add(fault)
        samples += world.step([p + 40.0 * math.sin(0.01 * k + i) for i, p in enumerate(hover)])
    return samples


FAULTS = (Fault("gps1", "offset", (2.0, 0.0, 0.0), start=1.0),
          Fault("mag2", "dropout", start=1.5, end=2.5),
          Fault("lidar1", "noise", (0.3,), start=0.5),
          Fault("imu2", "stuck", field="gyro", start=2.0),
          Fault("esc", "offset", (1.0,), field="current", start=0.5),
          Fault("motor2", "effectiveness", (0.6,), start=3.0))


@pytest.mark.parametrize("vehicle, faults, wind, late", [
    ("tarot650", (), None, ()),
    ("modulo_x8", (), WindConfig(steady_speed_m_s=3.0, turbulence_sigma_m_s=0.5), ()),
    ("tarot650", FAULTS, WindConfig(turbulence_sigma_m_s=0.5),
     ((600, Fault("baro", "offset", (50.0,), start=2.0)),
      (1000, Fault("imu1", "dropout", start=2.6, end=2.7)))),
])
def test_samples_equal_the_plain_algorithm(vehicle: str, faults: tuple[Fault, ...],
                                           wind: WindConfig | None,
                                           late: tuple[tuple[int, Fault], ...]) -> None:
    """Pass: 4 s of a seeded world (400 Hz; IMUs, GPS with 0.12 s latency, compasses, lidars,
    barometer, ESC with 0.05 s latency) deliver the same samples, in the same order, with the
    same floats, as the plain algorithm — without faults, in wind, and with sensor and motor
    faults on some targets (two of them added mid-flight), the other sensors untargeted."""
    fast = _fly(World, vehicle, 4.0, faults, wind, late)
    plain = _fly(_ReferenceWorld, vehicle, 4.0, faults, wind, late)
    assert len(fast) > 4_000      # ≈ 1,080 samples per simulated second
    assert fast == plain


class _Clock(Sensor):
    """A sensor with nothing but its sample clock."""

    def measure(self, truth, motors):   # pragma: no cover - never measured
        raise NotImplementedError

    def to_samples(self, t, fields):    # pragma: no cover
        raise NotImplementedError


@pytest.mark.parametrize("rate_hz", [1.0, 5.0, 10.0, 50.0, 333.3, 400.0, 1000.0])
@pytest.mark.parametrize("world_hz", [400.0, 1000.0])
def test_next_due_step_is_the_first_step_due_fires(rate_hz: float, world_hz: float) -> None:
    """Pass: over 20 s of world steps, at every step where ``due`` fires, ``next_due_step``
    computed after the previous firing named exactly that step (a clock faster than the
    world fires every step)."""
    dt = 1.0 / world_hz
    clock, probe = _Clock("x", rate_hz, 0.0), _Clock("x", rate_hz, 0.0)
    expected = probe.next_due_step(dt, 0)
    fired = 0
    for step in range(1, round(20.0 * world_hz)):
        if clock.due(step * dt):
            fired += 1
            assert step == expected
            assert probe.due(step * dt)
            expected = probe.next_due_step(dt, step)
        else:
            assert step < expected
    assert fired >= 20
