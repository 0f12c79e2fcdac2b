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


def _hover_in_a_gust(observer_input: str, lag_s: float = 0.25, dt: float = 0.04,
                     force_n: float = 3.0) -> tuple[float, float]:
    """obs_sta for ardupilot_sitl_quad (its airframe rule's fast observer) holding 3 m up
    on a point mass whose lean follows the commanded one behind a first-order lag of
    ``lag_s`` (an autopilot's attitude loop); ``force_n`` east from t = 1 s. (RMS of the
    east estimate's error after t = 4 s, N; max |east| position, m)."""
    import math

    import numpy as np

    from companion.control.controller_config import build_wind_observer

    quad = load_named_vehicle("ardupilot_sitl_quad")
    config = dataclasses.replace(CONFIG, obs_sta=dataclasses.replace(
        CONFIG.obs_sta, observer_input=observer_input))
    law = build_position_controller("obs_sta", quad, config)
    law.observer = build_wind_observer(quad, config, airframe_rule=True)    # same gains
    law.observer_input = observer_input
    m, g = quad.mass_kg, 9.80665
    y = v = lean_acc = 0.0
    errors, worst = [], 0.0
    reference = Reference.hold([0.0, 0.0, -3.0])
    for k in range(int(12.0 / dt)):
        t = k * dt
        force = force_n if t >= 1.0 else 0.0
        roll = math.atan2(lean_acc, g)                  # east acceleration a_y = g·tan(roll)
        state = VehicleState(np.array([0.0, y, -3.0]), np.array([0.0, v, 0.0]),
                             np.array([roll, 0.0, 0.0]), np.zeros(3))
        command = law.update(state, reference, dt)
        wanted = g * math.tan(command.roll_rad)
        lean_acc += dt / (lag_s + dt) * (wanted - lean_acc)
        v += (lean_acc + force / m) * dt
        y += v * dt
        worst = max(worst, abs(y))
        if t >= 4.0:
            errors.append(law.wind_estimate_n[1] - force)
    return math.sqrt(sum(e * e for e in errors) / len(errors)), worst


def test_measured_input_keeps_the_attitude_lag_out_of_a_fast_estimate() -> None:
    """The same fast observer (ardupilot_sitl_quad's rule), a 3 N east gust, the lean 0.25 s
    behind the command: with U from the measured lean the estimate's error after 4 s is
    ≤ 0.3 N RMS; with the commanded U (the thesis's) it is at least 3× larger and the largest
    deviation from the hold at least 1/0.6 × larger."""
    measured_error, measured_worst = _hover_in_a_gust("measured")
    commanded_error, commanded_worst = _hover_in_a_gust("commanded")
    assert measured_error <= 0.3, measured_error
    assert commanded_error >= 3.0 * measured_error, (commanded_error, measured_error)
    assert measured_worst <= 0.6 * commanded_worst, (measured_worst, commanded_worst)
