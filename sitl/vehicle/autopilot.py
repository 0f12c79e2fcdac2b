"""The simulated ArduCopter's 400 Hz control loop: position → attitude → rate → mixer → PWM.

Owns the wiring of :mod:`.position_control`, :mod:`.attitude_control` and :mod:`.mixer` as
ArduCopter's fast loop runs them (``Copter::fast_loop``: attitude/rate controllers and motor
output every loop, the flight mode's position controller before them), including the
thrust-loss check that engages the mixer's thrust boost (``ArduCopter/crash_check.cpp``). Flight
modes choose the targets; this class only runs the loops.

The vehicle state it is fed is the simulator's truth: ArduPilot SITL's EKF is close to truth in
nominal flight, and our vehicle exists to exercise the companion, not ArduPilot's estimator.
"""

from __future__ import annotations

from companion.model.frames import euler_from_quat, rotate_body_to_ned
from companion.model.params import GRAVITY_M_S2, VehicleParams
from sitl.physics.state import TruthState
from sitl.vehicle.attitude_control import NO_LIMITS, AttitudeController, AttitudeGains, MotorLimits
from sitl.vehicle.mixer import Mixer, MotorConfig, ThrustLossCheck
from sitl.vehicle.position_control import PositionController, PositionGains, VehicleState


def vehicle_state(truth: TruthState) -> VehicleState:
    """The controllers' view of ``truth``: NED kinematic acceleration = R_nb·f_body + g·e_z."""
    a = rotate_body_to_ned(truth.quaternion, truth.specific_force_body)
    return VehicleState(truth.position_ned, truth.velocity_ned, truth.quaternion,
                        (a[0], a[1], a[2] + GRAVITY_M_S2))


class Autopilot:
    """Position, attitude and rate controllers and the mixer of one vehicle."""

    def __init__(self, vehicle: VehicleParams, *, attitude: AttitudeGains | None = None,
                 position: PositionGains | None = None, motors: MotorConfig | None = None) -> None:
        name = vehicle.name
        self.vehicle = vehicle
        self.mixer = Mixer(vehicle, motors or MotorConfig.load(name))
        self.thrust_loss = ThrustLossCheck(self.mixer.config)
        self.att = AttitudeController(attitude or AttitudeGains.load(name))
        self.pos = PositionController(position or PositionGains.load(name))
        self.limits: MotorLimits = NO_LIMITS
        self.boost_engaged = False   # the thrust-loss check engaged thrust boost this step

    def reset(self, truth: TruthState, throttle: float | None = None) -> None:
        """Hold the current position and attitude, continuing ``throttle`` (default: hover)."""
        state = vehicle_state(truth)
        self.pos.reset(state, throttle)
        self.att.reset(state.quaternion, self.pos.throttle)
        self.mixer.reset()
        self.limits = NO_LIMITS

    def step(self, dt: float, truth: TruthState, position_control: bool = True) -> tuple[float, ...]:
        """One loop of ``dt`` s; returns the motor PWM (µs, our motor order).

        With ``position_control`` the position controller sets the attitude and throttle
        targets; without it the caller has set them on :attr:`att` (attitude modes).
        """
        if position_control:
            sp = self.pos.update(dt, vehicle_state(truth), self.limits)
            self.att.set_euler_target(sp.roll, sp.pitch, sp.yaw)
            self.att.set_throttle(sp.throttle, self.pos.hover_throttle)
        command = self.att.update(dt, truth.quaternion, truth.rates_body, self.limits)
        out = self.mixer.output(dt, command)
        self.limits = out.limits
        target = euler_from_quat(self.att.attitude_target)
        self.boost_engaged = self.thrust_loss.update(
            dt, self.mixer, out.limits, self.att.throttle_in, target[0], target[1],
            -truth.velocity_ned[2], self.att.thrust_error_angle)
        return out.pwm_us

    def disarmed_pwm(self) -> tuple[float, ...]:
        """Disarmed output: every motor at MOT_PWM_MIN (stopped)."""
        return (self.mixer.config.pwm_min_us,) * self.mixer.n_motors
