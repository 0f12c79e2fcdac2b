"""Trajectories (companion/control/trajectory.py): Hold, Waypoints, Setpoints, Circle, Offset.

Expected values are worked out by hand from the minimum-jerk profile
s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (peak ṡ = 1.875 at τ = ½) and plane geometry; derivatives are
checked against central finite differences of the trajectory's own position / velocity.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.trajectory import Circle, Hold, Offset, Setpoints, Waypoints

# Two legs and a dwell: 4 m north (T = 1.875·4/1 = 7.5 s), dwell 2 s, 3 m east
# (T = 1.875·3/1 = 5.625 s, from 9.5 s to 15.125 s), dwell 2 s → 17.125 s.
P0, P1, P2 = (0.0, 0.0, -3.0), (4.0, 0.0, -3.0), (4.0, 3.0, -3.0)
LEG1_T, LEG2_START, LEG2_T = 7.5, 9.5, 5.625


def two_legs(dwell_s: float = 2.0) -> Waypoints:
    return Waypoints([P0, P1, P2], speed_m_s=1.0, dwell_s=dwell_s, yaw_rad=0.3)


def finite_difference(f, t: float, h: float = 1e-5) -> np.ndarray:
    return (np.asarray(f(t + h)) - np.asarray(f(t - h))) / (2.0 * h)


# ----------------------------------------------------------------------------- Hold
def test_hold_is_a_set_point_at_any_time() -> None:
    hold = Hold((1.0, -2.0, -3.0), yaw_rad=0.5)
    for t in (-5.0, 0.0, 12.3, 1e6):
        ref = hold.reference(t)
        np.testing.assert_array_equal(ref.position_ned, [1.0, -2.0, -3.0])
        np.testing.assert_array_equal(ref.velocity_ned, [0.0, 0.0, 0.0])
        np.testing.assert_array_equal(ref.acceleration_ned, [0.0, 0.0, 0.0])
        assert ref.yaw_rad == 0.5
    assert hold.duration_s == 0.0


# ----------------------------------------------------------------------------- Waypoints
def test_waypoints_duration_is_legs_plus_dwells() -> None:
    assert two_legs().duration_s == pytest.approx(LEG1_T + 2.0 + LEG2_T + 2.0)   # 17.125
    assert two_legs(dwell_s=0.0).duration_s == pytest.approx(LEG1_T + LEG2_T)      # 13.125


def test_waypoints_pass_through_each_point_at_rest_at_leg_ends() -> None:
    wp = two_legs()
    eps = 1e-9
    for t, point in ((0.0, P0), (LEG1_T - eps, P1), (LEG1_T, P1),
                     (LEG2_START, P1), (LEG2_START + LEG2_T - eps, P2),
                     (LEG2_START + LEG2_T, P2)):
        ref = wp.reference(t)
        np.testing.assert_allclose(ref.position_ned, point, atol=1e-6)
        np.testing.assert_allclose(ref.velocity_ned, [0.0, 0.0, 0.0], atol=1e-6)
        assert ref.yaw_rad == 0.3


def test_waypoints_quarter_leg_values_by_hand() -> None:
    # τ = 0.25 of leg 1 (t = 1.875 s): s = 0.25³(10 − 3.75 + 0.375) = 0.103515625,
    # ṡ = 30·0.25²·0.75² = 1.0546875, s̈ = 60·0.25·0.75·0.5 = 5.625.
    ref = two_legs().reference(1.875)
    np.testing.assert_allclose(ref.position_ned, [4.0 * 0.103515625, 0.0, -3.0], atol=1e-12)
    np.testing.assert_allclose(ref.velocity_ned, [4.0 * 1.0546875 / 7.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.acceleration_ned, [4.0 * 5.625 / 7.5 ** 2, 0.0, 0.0],
                               atol=1e-12)   # = 0.4 m/s²


def test_waypoints_peak_speed_is_the_cruise_speed_at_mid_leg() -> None:
    wp = Waypoints([(0, 0, -2), (3, 4, -2), (3, 4, -14)], speed_m_s=2.5)
    # leg 1: 5 m (3-4-5), T = 1.875·5/2.5 = 3.75 s; leg 2: 12 m down, T = 9 s
    legs = ((0.0, 3.75, np.array([3.0, 4.0, 0.0]) / 5.0),
            (3.75, 9.0, np.array([0.0, 0.0, -1.0])))
    for start, duration, direction in legs:
        times = np.linspace(start, start + duration, 2001)[:-1]
        speeds = [np.linalg.norm(wp.reference(t).velocity_ned) for t in times]
        assert max(speeds) == pytest.approx(2.5, rel=1e-6)
        mid = wp.reference(start + duration / 2.0)
        np.testing.assert_allclose(mid.velocity_ned, 2.5 * direction, atol=1e-12)
        np.testing.assert_allclose(mid.acceleration_ned, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(wp.reference(3.75 / 2.0).position_ned, [1.5, 2.0, -2.0],
                               atol=1e-12)


def test_waypoints_velocity_and_acceleration_are_derivatives() -> None:
    wp = Waypoints([(0, 0, -3), (4, 0, -3), (4, 3, -5), (0, 0, -3)], speed_m_s=1.3, dwell_s=0.7)
    for t in np.linspace(0.05, wp.duration_s - 0.05, 157):
        ref = wp.reference(t)
        velocity = finite_difference(lambda s: wp.reference(s).position_ned, t)
        acceleration = finite_difference(lambda s: wp.reference(s).velocity_ned, t)
        np.testing.assert_allclose(ref.velocity_ned, velocity, atol=1e-6)
        np.testing.assert_allclose(ref.acceleration_ned, acceleration, atol=1e-5)


def test_waypoints_position_and_velocity_are_continuous() -> None:
    wp = two_legs()
    times = np.linspace(-1.0, wp.duration_s + 1.0, 20001)
    positions = np.array([wp.reference(t).position_ned for t in times])
    velocities = np.array([wp.reference(t).velocity_ned for t in times])
    dt = times[1] - times[0]
    # |Δp| ≤ v_max·dt and |Δv| ≤ a_max·dt; a leg's peak |s̈| is 10/√3 at τ = ½ ∓ √3/6, so
    # a_max = 10/√3 · L/T², largest on the shorter leg 2: 10/√3 · 3/5.625² = 0.5474 m/s²
    assert np.max(np.linalg.norm(np.diff(positions, axis=0), axis=1)) <= 1.0 * dt + 1e-9
    a_max = 10.0 / math.sqrt(3.0) * 3.0 / 5.625 ** 2
    assert np.max(np.linalg.norm(np.diff(velocities, axis=0), axis=1)) <= a_max * dt + 1e-9


def test_waypoints_dwell_holds_the_point() -> None:
    wp = two_legs()
    for t in np.linspace(LEG1_T, LEG2_START - 1e-9, 11):
        ref = wp.reference(t)
        np.testing.assert_array_equal(ref.position_ned, P1)
        np.testing.assert_array_equal(ref.velocity_ned, [0.0, 0.0, 0.0])
        np.testing.assert_array_equal(ref.acceleration_ned, [0.0, 0.0, 0.0])


def test_waypoints_hold_last_point_after_end_and_first_before_start() -> None:
    wp = two_legs()
    for t in (wp.duration_s, wp.duration_s + 0.1, 1e5):
        ref = wp.reference(t)
        np.testing.assert_array_equal(ref.position_ned, P2)
        np.testing.assert_array_equal(ref.velocity_ned, [0.0, 0.0, 0.0])
        np.testing.assert_array_equal(ref.acceleration_ned, [0.0, 0.0, 0.0])
    for t in (-0.001, -100.0):
        ref = wp.reference(t)
        np.testing.assert_array_equal(ref.position_ned, P0)
        np.testing.assert_array_equal(ref.velocity_ned, [0.0, 0.0, 0.0])


def test_single_waypoint_is_a_hold() -> None:
    wp = Waypoints([(1.0, 2.0, -3.0)], speed_m_s=1.0)
    assert wp.duration_s == 0.0
    np.testing.assert_array_equal(wp.reference(5.0).position_ned, [1.0, 2.0, -3.0])


def test_repeated_waypoint_is_a_zero_length_leg() -> None:
    # the lidar-stuck scenario's shape: hold, then climb 2 m at 0.5 m/s (T = 7.5 s)
    wp = Waypoints([(0, 0, -3), (0, 0, -3), (0, 0, -5)], speed_m_s=0.5, dwell_s=10.0)
    assert wp.duration_s == pytest.approx(10.0 + 7.5 + 10.0)
    np.testing.assert_array_equal(wp.reference(9.9).position_ned, [0, 0, -3])
    np.testing.assert_allclose(wp.reference(10.0 + 3.75).position_ned, [0, 0, -4], atol=1e-12)
    np.testing.assert_allclose(wp.reference(10.0 + 3.75).velocity_ned, [0, 0, -0.5], atol=1e-12)
    np.testing.assert_array_equal(wp.reference(30.0).position_ned, [0, 0, -5])


@pytest.mark.parametrize("kwargs", [
    dict(points_ned=[(0, 0, 0), (1, 0, 0)], speed_m_s=0.0),
    dict(points_ned=[(0, 0, 0), (1, 0, 0)], speed_m_s=-1.0),
    dict(points_ned=[(0, 0, 0), (1, 0, 0)], speed_m_s=math.nan),
    dict(points_ned=[(0, 0, 0), (1, 0, 0)], speed_m_s=1.0, dwell_s=-0.1),
    dict(points_ned=[(0, 0, 0), (1, 0, 0)], speed_m_s=1.0, dwell_s=math.nan),
    dict(points_ned=[(0, 0), (1, 0)], speed_m_s=1.0),
    dict(points_ned=[(0, 0, 0, 0)], speed_m_s=1.0),
    dict(points_ned=[], speed_m_s=1.0),
    dict(points_ned=[(0, 0, 0), (1, math.nan, 0)], speed_m_s=1.0),
    dict(points_ned=[(0, 0, 0), (1, math.inf, 0)], speed_m_s=1.0),
])
def test_waypoints_bad_inputs_raise(kwargs) -> None:
    with pytest.raises(ValueError):
        Waypoints(**kwargs)


# ----------------------------------------------------------------------------- Setpoints
def test_setpoints_step_through_the_points() -> None:
    points = [(0, 0, -3), (2, 0, -3), (2, 2, -4)]
    sp = Setpoints(points, hold_s=2.0, yaw_rad=-0.2)
    assert sp.duration_s == 6.0
    for t, index in ((-1.0, 0), (0.0, 0), (1.999, 0), (2.0, 1), (3.5, 1), (4.0, 2), (5.99, 2),
                     (6.0, 2), (100.0, 2)):
        ref = sp.reference(t)
        np.testing.assert_array_equal(ref.position_ned, points[index])
        np.testing.assert_array_equal(ref.velocity_ned, [0.0, 0.0, 0.0])
        np.testing.assert_array_equal(ref.acceleration_ned, [0.0, 0.0, 0.0])
        assert ref.yaw_rad == -0.2


@pytest.mark.parametrize("hold_s", [0.0, -1.0, math.nan])
def test_setpoints_bad_hold_raises(hold_s: float) -> None:
    with pytest.raises(ValueError):
        Setpoints([(0, 0, 0)], hold_s=hold_s)


def test_setpoints_bad_points_raise() -> None:
    with pytest.raises(ValueError):
        Setpoints([(0, 0)], hold_s=1.0)


# ----------------------------------------------------------------------------- Circle
# The scenario circle: centre 3 m east of the start, r = 3 m, 1.5 m/s → ω = 0.5 rad/s;
# 3 turns = 6π rad; cruise = 6π/0.5 − 3 = 12π − 3 s; duration = 12π + 3 s.
CENTER, START = (0.0, 3.0, -3.0), (0.0, 0.0, -3.0)


def circle(**kwargs) -> Circle:
    args = dict(speed_m_s=1.5, turns=3.0, ramp_s=3.0)
    args.update(kwargs)
    return Circle(CENTER, START, **args)


def swept_angle(c: Circle, t0: float, t1: float, samples: int = 20001) -> float:
    """The angle swept about the centre from t0 to t1 (rad, positive north → east)."""
    times = np.linspace(t0, t1, samples)
    phases = [math.atan2(r.position_ned[1] - CENTER[1], r.position_ned[0] - CENTER[0])
              for r in (c.reference(t) for t in times)]
    return float(np.unwrap(phases)[-1] - np.unwrap(phases)[0])


def test_circle_timing_by_hand() -> None:
    c = circle()
    assert c.radius_m == pytest.approx(3.0)
    assert c.duration_s == pytest.approx(12.0 * math.pi + 3.0)


def test_circle_radius_is_constant_and_altitude_is_the_start_s() -> None:
    c = Circle((0.0, 3.0, -10.0), START, speed_m_s=1.5, turns=3.0, ramp_s=3.0)
    for t in np.linspace(-1.0, c.duration_s + 1.0, 997):
        p = c.reference(t).position_ned
        assert math.hypot(p[0] - 0.0, p[1] - 3.0) == pytest.approx(3.0, abs=1e-12)
        assert p[2] == -3.0


def test_circle_starts_at_rest_at_the_start_point() -> None:
    c = circle()
    for t in (-5.0, 0.0):
        ref = c.reference(t)
        np.testing.assert_allclose(ref.position_ned, START, atol=1e-12)
        np.testing.assert_allclose(ref.velocity_ned, [0.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(ref.acceleration_ned, [0.0, 0.0, 0.0], atol=1e-12)


def test_circle_speed_ramps_up_to_cruise_and_back_to_zero() -> None:
    c = circle()
    end_of_cruise = 3.0 + c.cruise_s
    speed = lambda t: float(np.linalg.norm(c.reference(t).velocity_ned))   # noqa: E731
    assert speed(0.0) == pytest.approx(0.0, abs=1e-12)
    assert speed(1.5) == pytest.approx(0.75, abs=1e-12)     # s(½) = ½ of 1.5 m/s
    assert speed(0.75) == pytest.approx(1.5 * 0.103515625, abs=1e-12)   # s(¼)
    for t in np.linspace(3.0, end_of_cruise, 101):
        assert speed(t) == pytest.approx(1.5, abs=1e-12)
    assert speed(end_of_cruise + 1.5) == pytest.approx(0.75, abs=1e-12)
    for t in (c.duration_s, c.duration_s + 10.0):
        assert speed(t) == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(c.reference(t).acceleration_ned, [0, 0, 0], atol=1e-12)
    # monotone ramps
    up = [speed(t) for t in np.linspace(0.0, 3.0, 301)]
    down = [speed(t) for t in np.linspace(end_of_cruise, c.duration_s, 301)]
    assert all(b >= a - 1e-12 for a, b in zip(up, up[1:]))
    assert all(b <= a + 1e-12 for a, b in zip(down, down[1:]))


def test_circle_angle_at_end_of_ramp_by_hand() -> None:
    # the ramp sweeps ω·ramp/2 = 0.5·3/2 = 0.75 rad from phase −π/2 (the start is west)
    c = circle()
    phase = -math.pi / 2.0 + 0.75
    np.testing.assert_allclose(c.reference(3.0).position_ned,
                               [3.0 * math.cos(phase), 3.0 + 3.0 * math.sin(phase), -3.0],
                               atol=1e-12)


def test_circle_sweeps_two_pi_turns_and_ends_where_it_started() -> None:
    c = circle()
    assert swept_angle(c, 0.0, c.duration_s) == pytest.approx(6.0 * math.pi, abs=1e-6)
    np.testing.assert_allclose(c.reference(c.duration_s).position_ned, START, atol=1e-9)
    half = circle(turns=0.5)   # π/0.5 = 6.28 s > ramp: cruise 3.28 s
    assert swept_angle(half, 0.0, half.duration_s) == pytest.approx(math.pi, abs=1e-6)
    np.testing.assert_allclose(half.reference(half.duration_s).position_ned, [0.0, 6.0, -3.0],
                               atol=1e-9)


def test_circle_without_ramp_is_constant_speed_from_the_start() -> None:
    c = circle(ramp_s=0.0, turns=1.0)
    assert c.duration_s == pytest.approx(4.0 * math.pi)
    np.testing.assert_allclose(c.reference(0.0).velocity_ned, [1.5, 0.0, 0.0], atol=1e-12)
    assert swept_angle(c, 0.0, c.duration_s) == pytest.approx(2.0 * math.pi, abs=1e-6)


def test_circle_short_of_its_ramps_still_sweeps_its_turns() -> None:
    # 0.05 turn = 0.1π rad; at 0.5 rad/s that is 0.63 s of full rate, less than the 3 s ramp.
    c = circle(turns=0.05)
    assert swept_angle(c, 0.0, c.duration_s) == pytest.approx(0.1 * math.pi, abs=1e-6)


def test_circle_clockwise_in_ned_goes_north_then_east() -> None:
    c = circle()
    # start west of the centre: clockwise seen from above heads north first
    v = c.reference(0.5).velocity_ned
    assert v[0] > 0.0 and abs(v[1]) < 1e-2 * v[0]
    for t in np.linspace(0.1, c.duration_s - 0.1, 200):
        ref = c.reference(t)
        dn, de = ref.position_ned[0] - CENTER[0], ref.position_ned[1] - CENTER[1]
        # (offset × velocity)·down > 0 ⇔ north → east rotation
        assert dn * ref.velocity_ned[1] - de * ref.velocity_ned[0] > 0.0
    assert c.rate == pytest.approx(0.5)   # positive rate (rad/s): north → east
    ccw = circle(clockwise=False)
    assert ccw.rate == pytest.approx(-0.5)
    assert ccw.reference(0.5).velocity_ned[0] < 0.0
    assert swept_angle(ccw, 0.0, ccw.duration_s) == pytest.approx(-6.0 * math.pi, abs=1e-6)


def test_circle_cruise_acceleration_is_centripetal() -> None:
    c = circle()
    ref = c.reference(10.0)
    to_centre = np.array(CENTER) - ref.position_ned
    expected = (1.5 ** 2 / 3.0) * to_centre / np.linalg.norm(to_centre)   # v²/r = 0.75
    np.testing.assert_allclose(ref.acceleration_ned, expected, atol=1e-12)


def test_circle_velocity_and_acceleration_are_derivatives() -> None:
    c = circle(turns=1.0, ramp_s=2.0)
    for t in np.linspace(0.01, c.duration_s - 0.01, 301):
        ref = c.reference(t)
        velocity = finite_difference(lambda s: c.reference(s).position_ned, t)
        acceleration = finite_difference(lambda s: c.reference(s).velocity_ned, t)
        np.testing.assert_allclose(ref.velocity_ned, velocity, atol=1e-6)
        np.testing.assert_allclose(ref.acceleration_ned, acceleration, atol=1e-5)


@pytest.mark.parametrize("which", ["start", "end"])
def test_circle_is_continuous_at_the_ramp_boundaries(which: str) -> None:
    c = circle()
    boundary = 3.0 if which == "start" else 3.0 + c.cruise_s
    eps = 1e-9
    before, after = c.reference(boundary - eps), c.reference(boundary + eps)
    np.testing.assert_allclose(before.position_ned, after.position_ned, atol=1e-7)
    np.testing.assert_allclose(before.velocity_ned, after.velocity_ned, atol=1e-7)
    np.testing.assert_allclose(before.acceleration_ned, after.acceleration_ned, atol=1e-7)
    # the angular acceleration is zero at both ends of each ramp: only the centripetal term
    assert np.linalg.norm(after.acceleration_ned) == pytest.approx(0.75, abs=1e-6)


@pytest.mark.parametrize("kwargs", [
    dict(center_ned=(0, 0, -3), start_ned=(0, 0, -3), speed_m_s=1.0),          # start = centre
    dict(center_ned=(0, 0, -3), start_ned=(0, 0, -8), speed_m_s=1.0),          # only vertical
    dict(center_ned=(0, 3, -3), start_ned=(0, 0, -3), speed_m_s=0.0),
    dict(center_ned=(0, 3, -3), start_ned=(0, 0, -3), speed_m_s=math.nan),
    dict(center_ned=(0, 3, -3), start_ned=(0, 0, -3), speed_m_s=1.0, turns=0.0),
    dict(center_ned=(0, 3, -3), start_ned=(0, 0, -3), speed_m_s=1.0, turns=-1.0),
    dict(center_ned=(0, 3, -3), start_ned=(0, 0, -3), speed_m_s=1.0, ramp_s=-0.1),
    dict(center_ned=(0, 3), start_ned=(0, 0), speed_m_s=1.0),
    dict(center_ned=(0, math.nan, -3), start_ned=(0, 0, -3), speed_m_s=1.0),
])
def test_circle_bad_inputs_raise(kwargs) -> None:
    with pytest.raises(ValueError):
        Circle(**kwargs)


# ----------------------------------------------------------------------------- Offset
def test_offset_delays_the_trajectory_and_holds_its_first_point() -> None:
    off = Offset(two_legs(), start_s=2.0)
    assert off.duration_s == pytest.approx(2.0 + 17.125)
    for t in (0.0, 1.0, 1.999):
        ref = off.reference(t)
        np.testing.assert_array_equal(ref.position_ned, P0)
        np.testing.assert_array_equal(ref.velocity_ned, [0.0, 0.0, 0.0])
    ref = off.reference(2.0 + 1.875)   # τ = ¼ of leg 1
    np.testing.assert_allclose(ref.position_ned, [4.0 * 0.103515625, 0.0, -3.0], atol=1e-12)
    np.testing.assert_array_equal(off.reference(100.0).position_ned, P2)


def test_offset_circle_holds_its_start_before_it_begins() -> None:
    off = Offset(circle(), start_s=5.0)
    np.testing.assert_allclose(off.reference(0.0).position_ned, START, atol=1e-12)
    np.testing.assert_allclose(off.reference(4.9).velocity_ned, [0.0, 0.0, 0.0], atol=1e-12)
    assert np.linalg.norm(off.reference(5.0 + 1.5).velocity_ned) == pytest.approx(0.75)
