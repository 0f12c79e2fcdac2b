"""companion/control/limits.py: the set-point limits always return finite commands inside
the tilt, thrust and rate limits, whatever the controllers or their inputs produce."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control.controller_config import (
    CONTROLLERS, build_position_controller, build_setpoint_limits, load_named_control_config)
from companion.control.limits import SetpointLimits
from companion.control.reference import Reference
from companion.control.state import AttitudeThrust, VehicleState
from companion.model.params import load_named_vehicle

CONFIG = load_named_control_config()
S500 = load_named_vehicle("dji_s500")
TILT = math.radians(30.0)

#: Any float, NaN, ±inf and huge magnitudes included.
anything = st.floats(allow_nan=True, allow_infinity=True)
angles = st.one_of(st.floats(-4.0, 4.0), anything)
commands = st.builds(AttitudeThrust, angles, angles, angles, st.one_of(st.floats(-50, 100), anything))
dts = st.one_of(st.floats(0.0, 0.1), anything)


def limits() -> SetpointLimits:
    return SetpointLimits(hover_thrust_n=10.0, thrust_min_n=1.0, thrust_max_n=25.0,
                          max_tilt_rad=TILT, max_tilt_rate_rad_s=math.pi, max_thrust_rate_n_s=50.0)


def assert_safe(cmd: AttitudeThrust, lim: SetpointLimits) -> None:
    values = (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
    assert all(math.isfinite(v) for v in values), cmd
    assert math.hypot(cmd.roll_rad, cmd.pitch_rad) <= lim.max_tilt_rad
    # The combined tilt of the thrust axis, acos(cosφ·cosθ), is what the limit is about.
    assert math.acos(math.cos(cmd.roll_rad) * math.cos(cmd.pitch_rad)) <= lim.max_tilt_rad + 1e-12
    assert lim.thrust_min_n <= cmd.thrust_n <= lim.thrust_max_n
    assert -math.pi < cmd.yaw_rad <= math.pi


def is_finite(cmd: AttitudeThrust) -> bool:
    return all(math.isfinite(v) for v in (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n))


@settings(max_examples=1500, deadline=None)
@given(cmd=commands, previous=st.one_of(st.none(), commands), dt=dts)
def test_output_is_always_finite_and_inside_the_limits(cmd, previous, dt) -> None:
    lim = limits()
    out = lim.limit(cmd, previous, dt)
    assert_safe(out, lim)
    bad = not is_finite(cmd) or not math.isfinite(dt) or dt < 0.0
    bad_previous = previous is not None and not is_finite(previous)
    assert lim.rejected == (1 if bad or bad_previous else 0)
    if bad and previous is None:
        assert (out.roll_rad, out.pitch_rad, out.thrust_n) == (0.0, 0.0, lim.hover_thrust_n)


@settings(max_examples=800, deadline=None)
@given(cmd=commands, previous=commands, dt=st.floats(1e-4, 0.1))
def test_rate_limits_hold_from_a_valid_previous_command(cmd, previous, dt) -> None:
    lim = limits()
    prev = lim.limit(previous, None, dt)          # a valid command, inside the limits
    out = lim.limit(cmd, prev, dt)
    assert_safe(out, lim)
    step = math.hypot(out.roll_rad - prev.roll_rad, out.pitch_rad - prev.pitch_rad)
    assert step <= lim.max_tilt_rate_rad_s * dt * (1 + 1e-9) + 1e-15
    assert abs(out.thrust_n - prev.thrust_n) <= lim.max_thrust_rate_n_s * dt * (1 + 1e-9) + 1e-12
    if not is_finite(cmd):
        assert out == prev


finite_vectors = st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3)
vectors = st.lists(st.one_of(st.floats(-1e6, 1e6), anything), min_size=3, max_size=3)


@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(CONTROLLERS), p=vectors, v=vectors, att=vectors, rates=vectors,
       pd=vectors, vd=vectors, ad=finite_vectors, yaw=angles, dt=dts)
def test_any_controller_on_any_input_gives_a_safe_setpoint(name, p, v, att, rates, pd, vd, ad,
                                                           yaw, dt) -> None:
    controller = build_position_controller(name, S500, CONFIG)
    lim = build_setpoint_limits(S500, CONFIG)
    state = VehicleState(*(np.array(x, dtype=float) for x in (p, v, att, rates)))
    ref = Reference(np.array(pd), np.array(vd), np.array(ad), yaw)
    previous = None
    for _ in range(3):
        previous = lim.limit(controller.update(state, ref, dt), previous, 0.01)
        assert_safe(previous, lim)


def test_tilt_is_limited_as_a_whole_not_per_axis() -> None:
    lim = limits()
    out = lim.limit(AttitudeThrust(0.4, -0.4, 0.0, 10.0), None, 0.01)   # 0.4 < 30° on each axis
    assert math.hypot(out.roll_rad, out.pitch_rad) == pytest.approx(TILT)
    assert out.roll_rad == pytest.approx(-out.pitch_rad)                   # direction kept
    inside = AttitudeThrust(0.2, 0.3, 0.0, 10.0)
    assert lim.limit(inside, None, 0.01) == inside


def test_rates_ramp_a_step_over_several_calls() -> None:
    lim = limits()
    prev = lim.limit(AttitudeThrust(0.0, 0.0, 0.0, 10.0), None, 0.01)
    target = AttitudeThrust(0.5, 0.0, 1.0, 20.0)
    seen = []
    for _ in range(30):
        prev = lim.limit(target, prev, 0.01)
        seen.append(prev)
    assert seen[0].roll_rad == pytest.approx(math.pi * 0.01)
    assert seen[0].thrust_n == pytest.approx(10.5)
    assert seen[0].yaw_rad == 1.0                                     # yaw is not rate-limited
    assert seen[-1] == AttitudeThrust(0.5, 0.0, 1.0, 20.0)


def test_bad_input_holds_the_previous_command_and_is_counted() -> None:
    lim = limits()
    good = AttitudeThrust(0.1, -0.1, 0.5, 12.0)
    assert lim.limit(AttitudeThrust(math.nan, 0.0, 0.0, 10.0), good, 0.01) == good
    assert lim.limit(AttitudeThrust(0.0, 0.0, 0.0, math.inf), good, 0.01) == good
    assert lim.limit(good, good, math.nan) == good
    assert lim.limit(good, good, -0.01) == good
    assert lim.rejected == 4
    hover = lim.limit(AttitudeThrust(0.0, math.nan, 0.3, 10.0), None, 0.01)
    assert hover == AttitudeThrust(0.0, 0.0, 0.3, 10.0)
    # A corrupted previous command is dropped: the new command passes (clipped), counted.
    assert lim.limit(good, AttitudeThrust(math.nan, 0, 0, 0), 0.01) == good
    assert lim.rejected == 6


def test_limits_of_the_config_follow_the_vehicle() -> None:
    lim = build_setpoint_limits(S500, CONFIG)
    assert lim.max_tilt_rad == pytest.approx(TILT)
    assert lim.hover_thrust_n == pytest.approx(S500.weight_n)
    assert lim.thrust_max_n == pytest.approx(0.9 * 4 * 8.0)      # 4 motors × f_max 8 N
    assert lim.thrust_min_n == pytest.approx(0.1 * S500.weight_n)


def test_inconsistent_limits_are_refused() -> None:
    with pytest.raises(ValueError):
        SetpointLimits(hover_thrust_n=30.0, thrust_min_n=1.0, thrust_max_n=25.0)
    with pytest.raises(ValueError):
        SetpointLimits(10.0, 1.0, 25.0, max_tilt_rad=2.0)
    with pytest.raises(ValueError):
        SetpointLimits(10.0, 1.0, 25.0, max_tilt_rate_rad_s=0.0)
