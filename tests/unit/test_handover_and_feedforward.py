"""Bumpless hand-over (``prime``) of the position laws, the observer's equilibrium start, the
``ardupilot_ff`` feed-forward, and the simulated ArduCopter's kinematic acceleration targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.controller_config import (
    CONTROLLERS, build_position_controller, build_wind_feedforward, build_wind_observer,
    load_named_control_config)
from companion.control.reference import Reference
from companion.control.sta import hold_acceleration
from companion.control.state import VehicleState
from companion.model.frames import quat_from_euler
from companion.model.params import GRAVITY_M_S2, load_named_vehicle
from sitl.vehicle.position_control import PositionController, PositionGains
from sitl.vehicle.position_control import VehicleState as SimState

CONFIG = load_named_control_config()
S500 = load_named_vehicle("dji_s500")
#: leaning 3° left (into a wind from the west) and 2° nose up, heading 20° (as the reference:
#: the laws hold the lean's NED acceleration, which maps onto roll/pitch at the desired yaw)
HOLD = Reference.hold([0.0, 0.0, -2.0], yaw_rad=math.radians(20.0))
LEANING = VehicleState(np.array([0.0, 0.0, -2.0]), np.zeros(3),
                       np.radians([-3.0, 2.0, 20.0]), np.zeros(3))


def test_hold_acceleration_is_what_the_lean_gives_at_hover_thrust() -> None:
    level = VehicleState.at_rest([0.0, 0.0, -2.0])
    assert hold_acceleration(level) == pytest.approx((0.0, 0.0))
    a_n, a_e = hold_acceleration(VehicleState(np.zeros(3), np.zeros(3),
                                              np.array([math.radians(-3.0), 0.0, 0.0]), np.zeros(3)))
    assert a_n == pytest.approx(0.0) and a_e == pytest.approx(-GRAVITY_M_S2 * math.tan(
        math.radians(3.0)))      # left roll pushes west; T = mg/cos φ


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_primed_law_continues_the_lean_it_takes_over(name: str) -> None:
    # At the reference and at rest, the first update after prime asks for the attitude the
    # vehicle already has (reset() would ask for level). Within 0.01°: PID's atan lean mapping
    # differs from the exact one at second order. (Both trim components, −0.15 and −0.63 N,
    # are above obs_sta's 0.05 N deadband, which would read a smaller one as 0.)
    law = build_position_controller(name, S500, CONFIG)
    law.prime(LEANING, HOLD)
    out = law.update(LEANING, HOLD, 0.04)
    assert math.degrees(out.roll_rad) == pytest.approx(-3.0, abs=0.01)
    assert math.degrees(out.pitch_rad) == pytest.approx(2.0, abs=0.01)
    law.reset()
    out = law.update(LEANING, HOLD, 0.04)
    assert abs(math.degrees(out.roll_rad)) < 0.5


def test_observer_started_at_a_force_keeps_it() -> None:
    # Started at the equilibrium of 0.6 N east with s at rest and the matching input U = −b,
    # the estimate stays (the Euler steps of eq 4.15 are all zero there).
    observer = build_wind_observer(S500, CONFIG)
    m = S500.mass_kg
    observer.reset((0.0, 0.6), (0.0, 0.1))
    assert observer.force_n == pytest.approx((0.0, 0.6))
    for _ in range(100):
        force = observer.update(0.0, 0.1, 0.0, -0.6 / m, 0.04)
    assert force == pytest.approx((0.0, 0.6), abs=1e-9)


def test_ardupilot_ff_feeds_forward_only_the_change_of_the_force() -> None:
    # Primed from the lean: nothing fed forward. Then the force rises by 0.5 N east (the lean
    # stays, the vehicle starts drifting east): the feed-forward points west, and decays once
    # the integrator model (τ = tau_s) has taken it over.
    ff = build_wind_feedforward(S500, CONFIG)
    ff.prime(LEANING, HOLD)
    assert ff.update(LEANING, HOLD, 0.04).acceleration_ned == pytest.approx(np.zeros(3))
    m, v, history = S500.mass_kg, np.zeros(3), []
    for _ in range(int(40 / 0.04)):
        v = v + np.array([0.0, 0.5 / m, 0.0]) * 0.04 if len(history) < 25 else v
        state = VehicleState(LEANING.position_ned, v, LEANING.euler_rad, np.zeros(3))
        history.append(ff.update(state, HOLD, 0.04).acceleration_ned[1])
    assert min(history) < -0.05
    assert abs(history[-1]) < 0.02


def _sim_hold(accel_ned, seconds: float = 30.0) -> PositionController:
    """The simulated ArduCopter's position controller holding the origin at 5 m with a
    constant target acceleration, the vehicle pinned at the origin (only the path moves)."""
    pos = PositionController(PositionGains.load("dji_s500"))
    level = quat_from_euler(0.0, 0.0, 0.0)
    state = SimState((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0))
    pos.reset(state)
    for _ in range(int(seconds * 400)):
        pos.set_position_target((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), None, accel_ned)
        pos.update(1.0 / 400, state)
    return pos


def test_a_constant_target_acceleration_only_moves_arducopters_path() -> None:
    # AC_PosControl: the path settles A/(KPv·KPa) from the target, at zero acceleration
    # (KPv = ½·jerk/accel = 1 /s, KPa = jerk/accel = 2 /s for PSC_JERK_XY 5, WPNAV_ACCEL 2.5).
    g = PositionGains.load("dji_s500")
    kpv, kpa = 0.5 * g.jerk_xy / g.accel_xy, g.jerk_xy / g.accel_xy
    pos = _sim_hold((0.0, -0.5, 0.0))
    assert pos._xy.pos[1] == pytest.approx(-0.5 / (kpv * kpa), abs=1e-3)
    assert pos._xy.accel == pytest.approx([0.0, 0.0], abs=1e-4)


def test_between_messages_the_target_follows_its_own_kinematics() -> None:
    pos = PositionController(PositionGains.load("dji_s500"))
    level = quat_from_euler(0.0, 0.0, 0.0)
    state = SimState((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0))
    pos.reset(state)
    pos.set_position_target((0.0, 0.0, -5.0), (1.0, 0.0, 0.0), None, (0.5, 0.0, 0.0))
    for _ in range(400):
        pos.update(1.0 / 400, state)
    assert pos._pos_cmd[0] == pytest.approx(1.0 + 0.25, abs=1e-9)     # v·t + ½·a·t²
    assert pos._vel_cmd[0] == pytest.approx(1.5, abs=1e-9)
    pos.stop_target_motion()
    assert pos._vel_cmd == [0.0, 0.0, 0.0] and pos._accel_cmd == [0.0, 0.0, 0.0]


def test_feedforward_rotates_the_lean_by_the_targets_yaw_not_a_wrong_voted_yaw() -> None:
    """A lean of 10° roll holding a west force, the voted yaw 13° off (a heading error of
    ours; ArduCopter holds the target's yaw 0): the lean's acceleration has no north part
    (|a_north| ≤ 1e-9 m/s², a_east = g·tan 10° ± 1e-9), whereas rotating by the voted yaw
    would give a north part of g·tan 10°·sin 13° (0.39 m/s²)."""
    from companion.control.wind_feedforward import lean_acceleration

    roll = math.radians(10.0)
    state = VehicleState(np.zeros(3), np.zeros(3), np.array([roll, 0.0, math.radians(-13.0)]),
                         np.zeros(3))
    a_n, a_e = lean_acceleration(state, Reference.hold([0.0, 0.0, -3.0], 0.0))
    assert abs(a_n) <= 1e-9 and a_e == pytest.approx(9.80665 * math.tan(roll), abs=1e-9)
    b_n, _ = hold_acceleration(state)
    assert abs(b_n) == pytest.approx(9.80665 * math.tan(roll) * math.sin(math.radians(13.0)),
                                     rel=1e-6)
