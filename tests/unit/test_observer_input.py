"""The observer-input option of obs_sta (companion/control/smooth_position.py): the acceleration
the limited set-point produces, instead of the commanded one."""

from __future__ import annotations

import dataclasses

import pytest

from companion.control.controller_config import build_position_controller, load_named_control_config
from companion.control.reference import Reference
from companion.control.sta import acceleration_for_tilt, tilt_for_acceleration
from companion.control.state import AttitudeThrust, VehicleState
from companion.model.params import load_named_vehicle

S500 = load_named_vehicle("dji_s500")
CONFIG = load_named_control_config()


@pytest.mark.parametrize("yaw", [0.0, 1.1, -2.8])
def test_acceleration_for_tilt_inverts_tilt_for_acceleration(yaw: float) -> None:
    roll, pitch = tilt_for_acceleration(1.5, -2.0, 12.0, 1.05, yaw)
    assert acceleration_for_tilt(roll, pitch, yaw, 12.0, 1.05) == pytest.approx((1.5, -2.0))


def _obs_sta(observer_input: str):
    config = dataclasses.replace(CONFIG, obs_sta=dataclasses.replace(
        CONFIG.obs_sta, observer_input=observer_input))
    return build_position_controller("obs_sta", S500, config)


def test_achieved_input_waits_for_the_limited_setpoint_and_uses_its_tilt() -> None:
    state = VehicleState.at_rest([0.0, 0.0, -2.0])
    reference = Reference.hold([5.0, 0.0, -2.0])          # far north: a large command
    commanded, achieved = _obs_sta("commanded"), _obs_sta("achieved")
    raw = commanded.update(state, reference, 0.04)
    assert achieved.update(state, reference, 0.04) == raw
    first = achieved.observer._x.z0
    assert first == 0.0                                  # not advanced yet
    level = AttitudeThrust(0.0, 0.0, 0.0, S500.weight_n)   # the limits sent a level hover
    achieved.limited(level)
    # U = a_achieved − V̇_d with a_achieved = 0 here, vs the commanded a_T: different z0 steps
    assert achieved.observer._x.z0 != commanded.observer._x.z0
    z0 = achieved.observer._x.z0
    achieved.limited(level)                              # once per update only
    assert achieved.observer._x.z0 == z0
    before = commanded.observer._x.z0
    commanded.limited(raw)                               # a no-op without the option
    assert commanded.observer._x.z0 == before
