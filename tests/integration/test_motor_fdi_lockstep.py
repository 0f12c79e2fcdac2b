"""Motor FDI in lockstep over MAVLink: the simulated Modulo-X8 hovers at 3 m in GUIDED, a motor
is failed (ArduPilot's SIM_ENGINE_FAIL/SIM_ENGINE_MUL over PARAM_SET, or a partial loss from
the world's fault schedule), and the companion's link decodes SERVO_OUTPUT_RAW, RAW_IMU and
ESC_TELEMETRY_1_TO_4/5_TO_8 into samples for both detectors. The X8 stays airborne after a
top-motor failure with the ArduPilot-style mixer (lowest altitude 2.54 m)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.estimation.motor_fdi import MotorFdi
from companion.estimation.motor_fdi_config import load_named_motor_fdi_config
from companion.faults import Fault
from companion.link import ArduPilotLink
from companion.model.params import load_named_vehicle
from sitl.lockstep import LockstepLink
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.flight import MODES
from sitl.vehicle.vehicle import SimVehicle
from sitl.world import World

STREAMS = {"RAW_IMU": 50, "SERVO_OUTPUT_RAW": 25, "ESC_TELEMETRY_1_TO_4": 10}
SENSORS = load_sensor_config(default_sensor_config_path())


class Flight:
    """Simulated X8 + lockstep link + companion link + motor FDI (``fdi``, default a fresh
    :class:`MotorFdi`), 1 s on the ground, then taking off to 3 m and hovering: ``hover_s`` s
    from the take-off command."""

    def __init__(self, seed: int, hover_s: float = 20.0, fdi: MotorFdi | None = None) -> None:
        vehicle = load_named_vehicle("modulo_x8")
        self.vehicle = vehicle
        self.sim = SimVehicle(World(vehicle, SENSORS, seed=seed))
        self.lockstep = LockstepLink(self.sim)
        self.link = ArduPilotLink(self.lockstep, servo_map=vehicle.servo_map)
        self.link.request_streams(STREAMS)
        self.fdi = MotorFdi(vehicle, load_named_motor_fdi_config()) if fdi is None else fdi
        self.lowest_m = float("inf")   # lowest altitude (m) since the last reset
        self.run(1.0)
        copter = self.sim.copter
        assert copter.set_mode(MODES["GUIDED"]) and copter.arm() and copter.takeoff(3.0)
        self.run(hover_s)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.sim.world.dt)):
            self.lockstep.step()
            self.fdi.step(self.link.poll(self.lockstep.t))
            self.lowest_m = min(self.lowest_m, -self.sim.world.truth().position_ned[2])

    def param_set(self, name: str, value: float, kind: int) -> None:
        """PARAM_SET through the companion's own link, as a console would send it."""
        self.link.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, kind))

    def events_by_detector(self):
        return {e.detector: e for e in self.fdi.events}


@pytest.mark.parametrize(("motor", "seed"), [(8, 1), (2, 2)])
def test_sim_engine_fail_is_found_by_both_detectors(motor: int, seed: int) -> None:
    flight = Flight(seed)
    assert flight.fdi.events == [] and all(flight.fdi.current.live)   # 20 s of hover
    servo = flight.vehicle.servo_map.channels[motor - 1]
    start = flight.lockstep.t                   # the vehicle applies them at its next step
    flight.lowest_m = float("inf")
    flight.param_set("SIM_ENGINE_MUL", 0.0, mavlink.MAV_PARAM_TYPE_REAL32)
    flight.param_set("SIM_ENGINE_FAIL", 1 << (servo - 1), mavlink.MAV_PARAM_TYPE_INT32)
    flight.run(5.0)
    assert flight.sim.params.get("SIM_ENGINE_FAIL") == 1 << (servo - 1)
    found = flight.events_by_detector()
    assert [(e.motor, e.servo, e.kind) for e in flight.fdi.events] == [(motor, servo, "failed")] * 2
    # Measured (motors 8, 2, 4, 6; seeds 1, 2, 5, 6): model-based 0.785 s, current-based
    # 0.905 s after the PARAM_SET took effect (the ESC current decays with τ = 0.3 s to 20 %
    # in 0.48 s, reported at 10 Hz); lowest altitude 2.54 m.
    assert found["model"].t - start < 1.0 and found["current"].t - start < 1.2
    assert flight.lowest_m > 2.0               # the X8 keeps flying on seven motors


def test_partial_loss_is_estimated_by_both_detectors() -> None:
    flight = Flight(seed=3)
    start = flight.lockstep.t
    flight.sim.world.faults.add(Fault("motor6", "effectiveness", (0.5,), start=start))
    flight.run(4.0)
    found = flight.events_by_detector()
    assert sorted(found) == ["current", "model"]
    for event in found.values():
        assert (event.motor, event.servo, event.kind) == (6, 8, "partial")
        assert event.effectiveness == pytest.approx(0.5, abs=0.08)
        # measured 1.305 s (model, l = 0.50) and 1.41 s (current, l = 0.52): the 1 s
        # partial persistence dominates
        assert event.t - start < 1.8
    assert flight.fdi.effectiveness[5] == pytest.approx(0.5, abs=0.08)
