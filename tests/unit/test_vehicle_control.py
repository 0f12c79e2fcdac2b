"""The simulated ArduCopter's inner loops (sitl.vehicle) in closed loop with the plant, and the
mixer and output map against ArduPilot's own motor tables.

Closed loop: plant at 400 Hz, truth fed back (no sensors), every flight starting in hover at 5 m.
The bounds asserted are the figures measured with the gains of configs/ardupilot/gains.toml plus
a small margin; a change of gains or dynamics that degrades them fails here.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.config import ConfigError
from companion.model.frames import euler_from_quat, quat_from_euler
from companion.model.params import VehicleParams, load_named_vehicle
from sitl.physics.plant import Plant
from sitl.vehicle import gains_path
from sitl.vehicle.attitude_control import (
    NO_LIMITS,
    ActuatorCommand,
    AttitudeGains,
    sqrt_controller,
)
from sitl.vehicle.autopilot import Autopilot, vehicle_state
from sitl.vehicle.mixer import Mixer, MotorConfig
from sitl.vehicle.position_control import PositionController, PositionGains, VehicleState

RATE_HZ = 400.0
DT = 1.0 / RATE_HZ
ALTITUDE = 5.0
HOME = (0.0, 0.0, -ALTITUDE)


class Flight:
    """Plant + the vehicle's 400 Hz loop (sitl.vehicle.autopilot), the truth fed back as the
    vehicle state."""

    def __init__(self, vehicle: VehicleParams, *, attitude: AttitudeGains | None = None,
                 position: PositionGains | None = None, motors: MotorConfig | None = None) -> None:
        self.vehicle = vehicle
        self.plant = Plant(vehicle, RATE_HZ, HOME, 0.0, vehicle.hover_pwm_us())
        self.autopilot = Autopilot(vehicle, attitude=attitude, position=position, motors=motors)
        self.mixer = self.autopilot.mixer
        self.att = self.autopilot.att
        self.pos = self.autopilot.pos
        self.effectiveness = [1.0] * vehicle.n_motors
        self.stuck = [False] * vehicle.n_motors
        self.position_control = True
        self.pwm_min = self.pwm_max = 0.0
        self.boost_at: float | None = None
        self.autopilot.reset(self.plant.truth())

    @property
    def limits(self):
        return self.autopilot.limits

    def state(self) -> VehicleState:
        return vehicle_state(self.plant.truth())

    def run(self, seconds: float) -> np.ndarray:
        """Fly ``seconds``; rows of (t, x, y, z, vx, vy, vz, roll, pitch, yaw) after each step."""
        rows = []
        pwm_min, pwm_max = math.inf, -math.inf
        for _ in range(round(seconds * RATE_HZ)):
            truth = self.plant.truth()
            pwm = self.autopilot.step(DT, truth, self.position_control)
            if self.autopilot.boost_engaged:
                self.boost_at = truth.t
            pwm_min, pwm_max = min(pwm_min, *pwm), max(pwm_max, *pwm)
            self.plant.step(pwm, self.effectiveness, self.stuck)
            s = self.plant.state
            rows.append((self.plant.t, *s[0:6], *euler_from_quat(s[6:10])))
        self.pwm_min, self.pwm_max = pwm_min, pwm_max
        return np.array(rows)


def settling_time(t: np.ndarray, value: np.ndarray, target: float, band: float) -> float:
    """Time after which ``value`` stays within ``band`` of ``target`` (from t[0] − dt)."""
    outside = np.nonzero(np.abs(value - target) > band)[0]
    return 0.0 if outside.size == 0 else float(t[outside[-1]] - (t[0] - DT))


def distance_from(trace: np.ndarray, point: tuple[float, float, float]) -> np.ndarray:
    return np.linalg.norm(trace[:, 1:4] - np.asarray(point), axis=1)


# --------------------------------------------------------------------------------------------
# Closed loop, every vehicle

def test_hover_holds_position_10s_and_keeps_its_hover_estimate(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    trace = flight.run(10.0)
    assert distance_from(trace, HOME).max() < 0.05          # measured ≤ 0.5 mm
    # The configured MOT_THST_HOVER is the learnt value: learning leaves it where it is.
    assert flight.pos.hover_throttle == pytest.approx(flight.pos.gains.thst_hover, abs=0.002)


def test_hover_learning_converges_from_a_wrong_estimate(x8: VehicleParams) -> None:
    position = PositionGains.load(x8.name)
    learnt = position.thst_hover
    flight = Flight(x8, position=dataclasses.replace(position, thst_hover=0.35))
    trace = flight.run(10.0)
    # 10 s = one AP_MOTORS_THST_HOVER_TC: ~63 % of the way to the learnt value.
    moved = (flight.pos.hover_throttle - 0.35) / (learnt - 0.35)
    assert 0.55 < moved < 0.75
    assert distance_from(trace, HOME).max() < 0.25          # measured 0.16 m (the transient)


def test_two_metre_position_step_settles_without_large_overshoot(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.pos.set_position_target((2.0, 0.0, -ALTITUDE))
    trace = flight.run(6.0)
    t, x = trace[:, 0], trace[:, 1]
    # Measured: 3.75 s to stay within 5 cm, 8.2 cm overshoot — the overshoot of ArduPilot's own
    # jerk-limited path (shape_pos_vel_accel_xy), which the vehicle tracks closely.
    assert settling_time(t, x, 2.0, 0.05) < 4.0
    assert x.max() - 2.0 < 0.10
    assert np.abs(trace[:, 2]).max() < 0.01 and np.abs(trace[:, 3] + ALTITUDE).max() < 0.02
    assert np.degrees(np.abs(trace[:, 8])).max() < 20.0      # measured 15.6° of pitch


@pytest.mark.parametrize("feedforward", [True, False], ids=["rate_ff", "no_ff"])
def test_ten_degree_roll_step_tracked_within_half_a_second(vehicle: VehicleParams,
                                                          feedforward: bool) -> None:
    attitude = AttitudeGains.load(vehicle.name)
    flight = Flight(vehicle, attitude=dataclasses.replace(attitude, rate_ff_enable=feedforward))
    flight.position_control = False
    flight.att.set_throttle(flight.pos.hover_throttle, flight.pos.hover_throttle)
    flight.att.set_attitude_target(quat_from_euler(math.radians(10.0), 0.0, 0.0))
    trace = flight.run(1.0)
    roll = np.degrees(trace[:, 7])
    # Measured with input shaping (ATC_INPUT_TC 0.15 s, the default): within 0.5° after 0.355 s,
    # 0.2° over. Without it (ATC_RATE_FF_ENAB 0) the angle P alone: within 1° after 0.42 s.
    band = 0.5 if feedforward else 1.0
    assert settling_time(trace[:, 0], roll, 10.0, band) < (0.4 if feedforward else 0.45)
    assert roll.max() < 10.5
    assert np.degrees(np.abs(trace[:, 8:10])).max() < 0.5   # no cross-coupling


def test_body_rate_target_is_tracked_and_the_attitude_then_held(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.position_control = False
    flight.att.set_throttle(flight.pos.hover_throttle, flight.pos.hover_throttle)
    flight.att.set_rate_target((math.radians(30.0), 0.0, 0.0))
    flight.run(0.5)
    assert math.degrees(flight.plant.state[10]) == pytest.approx(30.0, abs=1.5)   # measured 31.0
    flight.att.set_rate_target((0.0, 0.0, 0.0))
    trace = flight.run(1.0)
    # The target attitude is the integral of the (acceleration-limited) rate target: 15°.
    target = math.degrees(euler_from_quat(flight.att.attitude_target)[0])
    assert target == pytest.approx(15.0, abs=0.05)
    roll = np.degrees(trace[:, 7])
    assert roll.max() < 16.5                                 # measured 16.15° (lag, then back)
    assert np.abs(roll[200:] - target).max() < 0.15          # measured 0.08°


def test_yaw_turns_90_degrees_holding_position(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.pos.set_position_target(HOME, yaw=math.pi / 2)
    trace = flight.run(3.0)
    yaw = np.degrees(trace[:, 9])
    # Measured: within 2° after 1.86 s (ATC_SLEW_YAW 60°/s), 1.1° overshoot.
    assert settling_time(trace[:, 0], yaw, 90.0, 2.0) < 2.2
    assert yaw.max() < 92.0
    assert distance_from(trace, HOME).max() < 0.02


def test_climb_to_ten_metres_within_the_climb_rate(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.pos.takeoff(10.0)
    trace = flight.run(6.0)
    climb, z = -trace[:, 6], trace[:, 3]
    speed_up = flight.pos.gains.speed_up
    # 5 m is too short to reach WPNAV_SPEED_UP at WPNAV_ACCEL_Z 1 m/s²: peak measured 1.93 m/s.
    assert 1.8 < climb.max() <= 1.02 * speed_up
    assert settling_time(trace[:, 0], z, -10.0, 0.05) < 5.0   # measured 4.79 s
    assert -10.0 - z.min() < 0.04                             # measured 2.2 cm
    assert np.abs(trace[:, 1:3]).max() < 0.01


def test_climb_rate_target_climbs_at_the_configured_climb_rate(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.pos.set_climb_rate_target(5.0, 0.0, 0.0, 0.0)     # above WPNAV_SPEED_UP: limited
    trace = flight.run(4.0)
    climb = -trace[:, 6]
    speed_up = flight.pos.gains.speed_up
    assert np.mean(climb[-400:]) == pytest.approx(speed_up, rel=0.03)   # measured +1 %
    assert climb.max() < 1.05 * speed_up


def test_land_descends_at_land_speed_and_stops_on_the_ground(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.pos.land()
    trace = flight.run(12.5)
    t, z, descent = trace[:, 0], trace[:, 3], trace[:, 6]
    touchdown = int(np.argmax(z >= 0.0))
    assert 9.8 < t[touchdown] < 11.0                         # 5 m at 0.5 m/s: measured 10.38 s
    steady = (t > 1.5) & (t < t[touchdown] - 0.5)
    assert np.mean(descent[steady]) == pytest.approx(flight.pos.gains.land_speed, rel=0.03)
    assert flight.plant.on_ground and z[-1] == 0.0
    assert flight.pos.throttle == 0.0                        # wound down within 2.1 s on the ground
    assert np.abs(trace[:, 1:3]).max() < 0.01


def test_velocity_target_is_reached_and_capped_at_the_speed_limit(vehicle: VehicleParams) -> None:
    flight = Flight(vehicle)
    flight.pos.set_velocity_target((1.0, -1.0, 0.0))
    trace = flight.run(3.0)
    assert trace[-1, 4] == pytest.approx(1.0, abs=0.03) and trace[-1, 5] == pytest.approx(-1.0, abs=0.03)
    assert np.abs(trace[:, 3] + ALTITUDE).max() < 0.02


def test_full_throttle_with_a_roll_step_keeps_roll_authority(vehicle: VehicleParams) -> None:
    """Saturation: more than full throttle and a roll step — roll is still tracked, every PWM
    within MOT_PWM_MIN/MAX, the mixer reports throttle_upper."""
    flight = Flight(vehicle)
    flight.position_control = False
    flight.att.set_throttle(1.5, flight.pos.hover_throttle)
    flight.att.set_euler_target(math.radians(20.0), 0.0, 0.0)
    trace = flight.run(0.6)
    c = flight.mixer.config
    assert c.pwm_min_us <= flight.pwm_min and flight.pwm_max <= c.pwm_max_us
    assert flight.limits.throttle_upper
    roll = np.degrees(trace[:, 7])
    assert np.all(np.diff(roll[:40]) >= 0.0)                 # rolls the right way at once
    assert settling_time(trace[:, 0], roll, 20.0, 1.0) < 0.6
    assert -trace[-1, 6] > 1.0                               # and climbs hard meanwhile


# --------------------------------------------------------------------------------------------
# X8 motor failure

def test_x8_holds_hover_with_top_motor_6_failed(x8: VehicleParams) -> None:
    flight = Flight(x8)
    flight.run(1.0)
    flight.effectiveness[5] = 0.0                            # motor 6: rear-left top
    trace = flight.run(8.0)
    t, error = trace[:, 0], distance_from(trace, HOME)
    # Measured, with the failed rotor coasting down (sitl/physics/plant.py: a quarter of its
    # thrust after ≈ 0.55 s): 0.49 m at worst, 0.17 m from 6 s after the failure, 5 cm at the
    # end, 3.8° of tilt. The thrust fades instead of stepping, so the mixer is never pinned at
    # full throttle and the thrust-loss check does not engage the boost (with the former
    # instantaneous loss: 0.73 m, boost 1.24 s after the failure, 6.9°); the mixer still
    # names motor 6 as the one it cannot balance.
    assert error.max() < 0.6
    assert error[t > 7.0].max() < 0.2
    assert error[-1] < 0.06
    assert flight.boost_at is None
    assert not flight.mixer.thrust_balanced and flight.mixer.lost_motor == 5
    assert np.degrees(np.abs(trace[:, 7:9])).max() < 5.0


# --------------------------------------------------------------------------------------------
# Mixer

@pytest.mark.parametrize("name", ["dji_s500", "tarot650"])
def test_mixer_factors_match_ardupilot_quad_x(name: str) -> None:
    vehicle = load_named_vehicle(name)
    # AP_MotorsMatrix.cpp setup_quad_matrix, MOTOR_FRAME_TYPE_X: (angle°, yaw factor) of motors
    # 1..4, roll factor cos(angle + 90°), pitch factor cos(angle), normalised to 0.5.
    ardupilot = [(45, +1), (-135, +1), (-45, -1), (135, -1)]
    mixer = Mixer(vehicle, MotorConfig.load(vehicle.name))
    for i, (angle, yaw) in enumerate(ardupilot):
        a = math.radians(angle)
        assert mixer.roll_factor[i] == pytest.approx(0.5 * math.cos(a + math.pi / 2) / math.sqrt(0.5))
        assert mixer.pitch_factor[i] == pytest.approx(0.5 * math.cos(a) / math.sqrt(0.5))
        assert mixer.yaw_factor[i] == 0.5 * yaw


def _wrench(vehicle: VehicleParams, pwm: tuple[float, ...]) -> tuple[float, float, float, float]:
    rotor = vehicle.rotor
    return vehicle.airframe.wrench([rotor.thrust_n(p) for p in pwm], [rotor.torque_nm(p) for p in pwm])


def test_mixer_above_full_throttle_keeps_roll_and_cuts_yaw_to_the_headroom(
        vehicle: VehicleParams) -> None:
    mixer = Mixer(vehicle, MotorConfig.load(vehicle.name))
    c = mixer.config
    full = mixer.output(DT, ActuatorCommand(1.0, 0.0, 0.0, 1.4, 1.4))
    both = mixer.output(DT, ActuatorCommand(1.0, 0.0, 1.0, 1.4, 1.4))
    for out in (full, both):
        assert all(c.pwm_min_us <= p <= c.pwm_max_us for p in out.pwm_us)
        assert min(out.thrust) == pytest.approx(0.0, abs=1e-12)
        assert max(out.thrust) == pytest.approx(1.0)
        assert out.limits.throttle_upper
    # Full roll uses the whole range: kept whole, the collective lowered to 0.5 to make room.
    assert full.throttle_out == pytest.approx(0.5) and not full.limits.roll
    roll_full = _wrench(vehicle, full.pwm_us)[1]
    assert roll_full > 0.0
    # Full yaw on top: yaw is cut to MOT_YAW_HEADROOM and roll scaled to fit with it, 1/(1 + h).
    _, tx, _, tz = _wrench(vehicle, both.pwm_us)
    assert both.limits.yaw and both.limits.roll
    assert tx == pytest.approx(roll_full / (1.0 + c.yaw_headroom), rel=1e-3) and tz > 0.0


def test_mixer_at_zero_throttle_gives_attitude_only_the_mix_allowance(
        vehicle: VehicleParams) -> None:
    """Attitude before throttle, but only up to throttle_avg_max (ATC_THR_MIX): with none the
    mixer keeps every motor at its floor; with 0.2 it raises the collective to 0.2 and scales
    roll to 0.2 / 0.5 of full."""
    mixer = Mixer(vehicle, MotorConfig.load(vehicle.name))
    c = mixer.config
    idle = mixer.output(DT, ActuatorCommand(1.0, 0.0, 0.0, 0.0, 0.0))
    assert idle.thrust == pytest.approx([0.0] * vehicle.n_motors)
    assert idle.limits.roll and idle.limits.throttle_lower
    mixed = mixer.output(DT, ActuatorCommand(1.0, 0.0, 0.0, 0.0, 0.2))
    assert mixed.throttle_out == pytest.approx(0.2)
    roll_full = _wrench(vehicle, mixer.output(DT, ActuatorCommand(1.0, 0.0, 0.0, 0.5, 0.5)).pwm_us)[1]
    assert _wrench(vehicle, mixed.pwm_us)[1] == pytest.approx(0.4 * roll_full, rel=1e-3)
    assert all(c.pwm_min_us <= p <= c.pwm_max_us for p in mixed.pwm_us)


def test_mixer_unsaturated_mix_is_exact(vehicle: VehicleParams) -> None:
    """Inside the range the mix is throttle + Σ factor·input, and the rotor-map linearisation
    makes the thrust linear in it."""
    mixer = Mixer(vehicle, MotorConfig.load(vehicle.name))
    out = mixer.output(DT, ActuatorCommand(0.1, -0.05, 0.02, 0.45, 0.45))
    expected = [0.45 + 0.1 * r - 0.05 * p + 0.02 * y
                for r, p, y in zip(mixer.roll_factor, mixer.pitch_factor, mixer.yaw_factor)]
    assert out.thrust == pytest.approx(expected)
    assert out.limits == NO_LIMITS
    c = mixer.config
    span = c.pwm_max_us - c.pwm_min_us
    f0 = vehicle.rotor.thrust_n(c.pwm_min_us + c.spin_min * span)
    f1 = vehicle.rotor.thrust_n(c.pwm_min_us + c.spin_max * span)
    for t, pwm in zip(expected, out.pwm_us):
        assert vehicle.rotor.thrust_n(pwm) == pytest.approx(f0 + t * (f1 - f0), rel=1e-4)


def test_expo_thrust_curve_is_ardupilots(tmp_path: Path) -> None:
    v = load_named_vehicle("dji_s500")
    path = tmp_path / "gains.toml"
    path.write_text(gains_path().read_text().replace('thrust_curve = "rotor_map"',
                                                      'thrust_curve = "expo"'))
    mixer = Mixer(v, MotorConfig.load(v.name, path))
    c = mixer.config
    assert mixer.thrust_to_pwm(0.0) == pytest.approx(c.pwm_min_us + c.spin_min * 1000.0)
    assert mixer.thrust_to_pwm(1.0) == pytest.approx(c.pwm_min_us + c.spin_max * 1000.0)
    # AP_MotorsMulticopter::apply_thrust_curve_and_volt_scaling with MOT_THST_EXPO 0.65, t = 0.5:
    # ((0.65 − 1) + √(0.35² + 4·0.65·0.5)) / (2·0.65) = (−0.35 + √1.4225) / 1.3 = 0.648220…
    assert mixer.thrust_to_pwm(0.5) == pytest.approx(1000.0 + 1000.0 * (0.15 + 0.8 * 0.648220),
                                                     abs=1e-3)


def test_thrust_boost_lets_the_other_motors_use_the_range(x8: VehicleParams) -> None:
    """With motor 6 lost, its high command no longer caps the others once boost is on."""
    mixer = Mixer(x8, MotorConfig.load(x8.name))
    command = ActuatorCommand(0.3, -0.3, -0.2, 0.7, 0.7)
    for _ in range(800):                                     # 2 s: the loss monitor settles
        out = mixer.output(DT, command)
    assert not mixer.thrust_balanced and mixer.lost_motor == 5
    assert out.limits.throttle_upper and max(out.thrust) == pytest.approx(1.0)
    mixer.set_thrust_boost(True)
    for _ in range(400):                                     # > MOT_SPOOL_TIME
        boosted = mixer.output(DT, command)
    assert boosted.thrust[5] > 1.0                           # the lost motor may exceed full
    assert max(t for i, t in enumerate(boosted.thrust) if i != 5) <= 1.0 + 1e-9
    assert boosted.throttle_out > out.throttle_out


# --------------------------------------------------------------------------------------------
# ArduPilot OctaQuad output mapping

# AP_MotorsMatrix.cpp setup_octaquad_matrix, MOTOR_FRAME_TYPE_X (ArduCopter 4.5–4.7):
# ArduPilot motor n → (angle° clockwise from the nose, yaw factor: +1 CCW / −1 CW, test order).
ARDUPILOT_OCTAQUAD_X = {
    1: (45, +1, 1), 2: (-45, -1, 7), 3: (-135, +1, 5), 4: (135, -1, 3),
    5: (-45, +1, 8), 6: (45, -1, 2), 7: (135, +1, 4), 8: (-135, -1, 6),
}


def test_octaquad_mapping_preserves_arm_and_spin(x8: VehicleParams) -> None:
    out_map = x8.servo_map
    assert (out_map.frame_class, out_map.frame_type) == (4, 1)   # OCTAQUAD, X
    frame = x8.airframe
    for i, channel in enumerate(out_map.channels):
        angle, yaw_factor, _ = ARDUPILOT_OCTAQUAD_X[channel]
        a = math.radians(angle)
        arm = np.array([frame.x_m[i], frame.y_m[i]]) / math.hypot(frame.x_m[i], frame.y_m[i])
        assert arm == pytest.approx([math.cos(a), math.sin(a)], abs=1e-12), f"motor {i + 1}"
        assert frame.yaw_sign[i] == yaw_factor, f"motor {i + 1}"


def test_octaquad_mapping_reorders_our_mixer_into_ardupilots(x8: VehicleParams) -> None:
    out_map = x8.servo_map
    mixer = Mixer(x8, MotorConfig.load(x8.name))
    roll = out_map.to_servo(mixer.roll_factor)
    pitch = out_map.to_servo(mixer.pitch_factor)
    yaw = out_map.to_servo(mixer.yaw_factor)
    for n, (angle, yaw_factor, _) in ARDUPILOT_OCTAQUAD_X.items():
        a = math.radians(angle)
        assert roll[n - 1] == pytest.approx(0.5 * math.cos(a + math.pi / 2) / math.sqrt(0.5))
        assert pitch[n - 1] == pytest.approx(0.5 * math.cos(a) / math.sqrt(0.5))
        assert yaw[n - 1] == 0.5 * yaw_factor
    # Thesis top motors 2, 4, 6, 8 → SERVO 6, 7, 8, 5; round trip is the identity.
    assert [out_map.channels[m - 1] for m in (2, 4, 6, 8)] == [6, 7, 8, 5]
    values = tuple(float(k) for k in range(1, 9))
    assert out_map.from_servo(out_map.to_servo(values)) == values


def test_quad_x_mapping_is_the_identity() -> None:
    out_map = load_named_vehicle("dji_s500").servo_map
    assert out_map.channels == (1, 2, 3, 4) and (out_map.frame_class, out_map.frame_type) == (1, 1)


# --------------------------------------------------------------------------------------------
# Units and config

def test_position_controller_lean_is_capped_at_angle_max(tarot: VehicleParams) -> None:
    pos = PositionController(PositionGains.load(tarot.name))
    level = quat_from_euler(0.0, 0.0, 0.0)
    pos.reset(VehicleState(HOME, (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0)))
    # Flying south at 20 m/s with a hold target: the velocity PID asks for far more than
    # g·tan(ANGLE_MAX); the lean is capped at ANGLE_MAX 30° (pitch forward = nose down < 0).
    sp = pos.update(DT, VehicleState(HOME, (-20.0, 0.0, 0.0), level, (0.0, 0.0, 0.0)))
    assert sp.pitch == pytest.approx(-math.radians(30.0), abs=1e-9) and sp.roll == pytest.approx(0.0)
    # Rotated by the measured yaw: heading east, the same northward demand becomes a roll left.
    east = quat_from_euler(0.0, 0.0, math.pi / 2)
    pos.reset(VehicleState(HOME, (0.0, 0.0, 0.0), east, (0.0, 0.0, 0.0)))
    sp = pos.update(DT, VehicleState(HOME, (-20.0, 0.0, 0.0), east, (0.0, 0.0, 0.0)))
    assert sp.roll == pytest.approx(-math.radians(30.0), abs=1e-6) and abs(sp.pitch) < 1e-6


def test_sqrt_controller_limits_the_second_derivative() -> None:
    assert sqrt_controller(0.1, 2.0, 8.0, 0.0) == pytest.approx(0.2)            # linear part
    assert sqrt_controller(10.0, 2.0, 8.0, 0.0) == pytest.approx(math.sqrt(2 * 8.0 * (10.0 - 1.0)))
    assert sqrt_controller(-10.0, 2.0, 8.0, 0.0) == pytest.approx(-math.sqrt(2 * 8.0 * 9.0))
    assert sqrt_controller(0.01, 2.0, 8.0, 0.1) == pytest.approx(0.02)
    assert sqrt_controller(0.01, 200.0, 0.0, 0.1) == pytest.approx(0.1)         # ≤ |e|/dt


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = gains_path().read_text()
    assert old in text
    path = tmp_path / "gains.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_config_error_names_file_key_and_range(tmp_path: Path) -> None:
    path = _edited(tmp_path, "[vehicles.tarot650.rate_roll]          # A_roll ≈ 57 rad/s² per unit\np = 0.44",
                   "[vehicles.tarot650.rate_roll]\np = -1.0")
    with pytest.raises(ConfigError, match=r"gains\.toml: key 'vehicles\.tarot650\.rate_roll\.p': "
                                          r"-1\.0 is out of range, allowed \[0\.0, 100\.0\]"):
        AttitudeGains.load("tarot650", path)
    path = _edited(tmp_path, "spin_min = 0.15", "spin_min = 0.9")
    with pytest.raises(ConfigError, match=r"key 'defaults\.motors\.spin_min'.*allowed \[0\.0, 0\.5\]"):
        MotorConfig.load("dji_s500", path)


def test_config_rejects_unknown_override_and_unknown_vehicle(tmp_path: Path) -> None:
    path = _edited(tmp_path, "[vehicles.modulo_x8.motors]\n", "[vehicles.modulo_x8.motors]\nspin_mni = 0.1\n")
    with pytest.raises(ConfigError, match=r"key 'vehicles\.modulo_x8\.motors\.spin_mni': unknown key"):
        MotorConfig.load("modulo_x8", path)
    with pytest.raises(ConfigError, match=r"key 'vehicles\.iris': no such vehicle"):
        PositionGains.load("iris")

