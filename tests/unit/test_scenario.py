"""Scenario files (companion/app/scenario.py, configs/scenarios/*.toml)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from companion.app.scenario import load_scenario, scenarios_dir
from companion.config import ConfigError
from companion.control.trajectory import Circle, Hold, Offset, Waypoints

SCENARIO_FILES = sorted(scenarios_dir().glob("*.toml"))
#: scenario names other parts of the project (DESIGN, reproduce scripts) rely on
CONTRACTED = ("perception_gps_offset", "perception_lidar_offset", "perception_sw_altitude",
              "perception_sw_position")

MINIMAL = """\
name = "t"
vehicle = "tarot650"
duration_s = 10.0

[takeoff]
altitude_m = 3.0

[trajectory]
kind = "hold"
"""


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def config_error(path: Path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)
    return info.value


# ----------------------------------------------------------------------------- shipped files
def test_there_are_scenario_files() -> None:
    assert len(SCENARIO_FILES) >= len(CONTRACTED)


def _is_ftc_file(path: Path) -> bool:
    """Thesis ch5 FTC flights (``[ftc]`` table) are read by lab/ftc_flight.py's own loader."""
    with path.open("rb") as fh:
        return "ftc" in tomllib.load(fh)


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.stem)
def test_every_scenario_file_loads(path: Path) -> None:
    if _is_ftc_file(path):
        from lab.ftc_flight import load_ftc_scenario
        name, spec = load_ftc_scenario(path)
        assert name == path.stem and spec.duration_s > 0
        return
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert scenario.source == path
    assert scenario.duration_s > 0
    assert isinstance(scenario.trajectory, Offset)
    # the trajectory is flown at the take-off altitude or where its points say
    assert math.isfinite(scenario.trajectory.reference(0.0).position_ned[2])


@pytest.mark.parametrize("name", CONTRACTED)
def test_contracted_scenarios_exist_and_load_by_name(name: str) -> None:
    assert (scenarios_dir() / f"{name}.toml").is_file()
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.controller == "ardupilot"


def test_gps_offset_scenario_contents() -> None:
    s = load_scenario("perception_gps_offset")
    assert s.vehicle == "tarot650" and s.duration_s == 30.0 and s.perception == "default"
    assert s.takeoff_altitude_m == 3.0 and s.settle_s == 5.0
    assert len(s.companion_faults) == 1 and s.vehicle_faults == ()
    fault = s.companion_faults[0]
    assert (fault.target, fault.kind, fault.field) == ("gps1", "offset", "position")
    assert fault.value == (5.0, -5.0, 0.0)
    assert (fault.start, fault.end) == (7.0, 15.8)
    assert s.first_fault_s == 7.0
    kinds = [(e.kind, e.branch, e.fault, e.sensor, e.within_s) for e in s.checks.events]
    assert kinds == [("detected", None, None, None, 1.0),
                     ("identified", "B1", "hardware", "gps1", 1.0),
                     ("recovered", "B1", None, None, 1.5)]
    assert s.checks.max_false_alarms == 0 and s.checks.max_voter_error_rms_m == 1.5


def test_two_element_waypoints_fly_at_take_off_altitude() -> None:
    s = load_scenario("perception_gps_offset")
    offset = s.trajectory
    assert offset.start_s == 2.0
    inner = offset.trajectory
    assert isinstance(inner, Waypoints)
    np.testing.assert_array_equal(inner.points, [[0, 0, -3], [6, 0, -3], [6, 3, -3], [4, 3, -3]])
    # 6 + 3 + 2 m at 1 m/s peak: 1.875 · 11 s of legs, after the 2 s start
    assert offset.duration_s == pytest.approx(2.0 + 1.875 * 11.0)
    np.testing.assert_array_equal(offset.reference(0.0).position_ned, [0, 0, -3])


def test_two_and_three_element_waypoints_mix(tmp_path: Path) -> None:
    path = write(tmp_path, MINIMAL.replace("altitude_m = 3.0", "altitude_m = 7.5").replace(
        'kind = "hold"', 'kind = "waypoints"\npoints = [[0, 0], [1, 2, -4], [3, 4]]\n'
                         'speed_m_s = 1.0'))
    inner = load_scenario(path).trajectory.trajectory
    np.testing.assert_array_equal(inner.points, [[0, 0, -7.5], [1, 2, -4], [3, 4, -7.5]])


def test_hold_and_circle_fly_at_take_off_altitude(tmp_path: Path) -> None:
    hold = load_scenario(write(tmp_path, MINIMAL.replace("altitude_m = 3.0", "altitude_m = 4.0")
                               + "position_ne = [1.0, -2.0]\n"))
    assert isinstance(hold.trajectory.trajectory, Hold)
    np.testing.assert_array_equal(hold.trajectory.reference(5.0).position_ned, [1.0, -2.0, -4.0])
    circle = load_scenario("nofault_circle")
    inner = circle.trajectory.trajectory
    assert isinstance(inner, Circle)
    assert inner.radius_m == pytest.approx(3.0)
    np.testing.assert_allclose(circle.trajectory.reference(0.0).position_ned, [0, 0, -3],
                               atol=1e-12)


def test_first_fault_s(tmp_path: Path) -> None:
    assert load_scenario("nofault_hover").first_fault_s is None
    assert load_scenario("perception_lidar_offset").first_fault_s == 17.8
    assert load_scenario("perception_sw_position").first_fault_s == 0.0   # start defaults to 0
    both = MINIMAL + """
[[faults]]
target = "gps1"
kind = "offset"
value = [1.0, 0.0, 0.0]
start = 5.0

[[vehicle_faults]]
target = "motor2"
kind = "fail"
start = 3.5

[[vehicle_faults]]
target = "lidar1"
kind = "stuck"
start = 9.0
"""
    s = load_scenario(write(tmp_path, both))
    assert s.first_fault_s == 3.5
    assert [f.target for f in s.vehicle_faults] == ["motor2", "lidar1"]


def test_sw_altitude_fault_is_at_the_companion() -> None:
    s = load_scenario("perception_sw_altitude")
    assert [(f.target, f.kind, f.field, f.value) for f in s.companion_faults] == [
        ("kf1", "covariance", "zz", (-0.1,))]
    assert s.vehicle_faults == ()


def test_defaults_of_a_minimal_file(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, MINIMAL))
    assert s.controller == "ardupilot" and s.perception == "default" and s.seed == 1
    assert s.settle_s == 5.0 and s.wind is None and s.description == ""
    assert s.checks.events == () and s.checks.max_false_alarms == 0
    assert s.checks.max_voter_error_rms_m == math.inf


# ----------------------------------------------------------------------------- bad files
def test_unknown_top_level_key(tmp_path: Path) -> None:
    error = config_error(write(tmp_path, MINIMAL.replace("duration_s", "colour = 1\nduration_s")))
    assert error.key == "colour"
    assert "unknown key" in error.message


def test_unknown_trajectory_key(tmp_path: Path) -> None:
    error = config_error(write(tmp_path, MINIMAL + "spede_m_s = 1.0\n"))
    assert error.key == "trajectory.spede_m_s"
    assert "'trajectory.spede_m_s'" in str(error)


def test_bad_trajectory_kind(tmp_path: Path) -> None:
    error = config_error(write(tmp_path, MINIMAL.replace('"hold"', '"spiral"')))
    assert error.key == "trajectory.kind"
    assert "'spiral'" in error.message and "waypoints" in error.message


@pytest.mark.parametrize("altitude", ["0.1", "150.0", "-3.0"])
def test_out_of_range_altitude(tmp_path: Path, altitude: str) -> None:
    error = config_error(write(tmp_path, MINIMAL.replace("altitude_m = 3.0",
                                                         f"altitude_m = {altitude}")))
    assert error.key == "takeoff.altitude_m"
    assert "out of range" in error.message


def test_motor_fault_among_companion_faults(tmp_path: Path) -> None:
    text = MINIMAL + '\n[[faults]]\ntarget = "motor1"\nkind = "fail"\nstart = 2.0\n'
    error = config_error(write(tmp_path, text))
    assert error.key == "faults[0].target"
    assert "motor1" in error.message and "[[vehicle_faults]]" in error.message


def test_covariance_fault_among_vehicle_faults(tmp_path: Path) -> None:
    text = (MINIMAL + '\n[[vehicle_faults]]\ntarget = "gps1"\nkind = "stuck"\n'
            '\n[[vehicle_faults]]\ntarget = "kf1"\nkind = "covariance"\nfield = "zz"\n'
            'value = -0.1\n')
    error = config_error(write(tmp_path, text))
    assert error.key == "vehicle_faults[1].target"
    assert "kf1" in error.message and "[[faults]]" in error.message


def test_waypoint_with_four_coordinates(tmp_path: Path) -> None:
    text = MINIMAL.replace('kind = "hold"', 'kind = "waypoints"\n'
                           'points = [[0, 0], [1, 2, -3, 4]]\nspeed_m_s = 1.0')
    error = config_error(write(tmp_path, text))
    assert error.key == "trajectory.points[1]"
    assert "2 or 3" in error.message


def test_missing_takeoff(tmp_path: Path) -> None:
    error = config_error(write(tmp_path, MINIMAL.replace("[takeoff]\naltitude_m = 3.0\n", "")))
    assert error.key == "takeoff"
    assert "missing" in error.message


def test_bad_fault_value_names_the_fault_key(tmp_path: Path) -> None:
    text = MINIMAL + '\n[[faults]]\ntarget = "gps1"\nkind = "offset"\nvalue = [1.0, 2.0]\n'
    error = config_error(write(tmp_path, text))
    assert error.key == "faults[0].value"


def test_circle_centre_on_its_start(tmp_path: Path) -> None:
    text = MINIMAL.replace('kind = "hold"', 'kind = "circle"\ncenter_ne = [0.0, 0.05]\n'
                           'speed_m_s = 1.0')
    error = config_error(write(tmp_path, text))
    assert error.key == "trajectory.center_ne"


def test_unknown_vehicle_and_controller(tmp_path: Path) -> None:
    error = config_error(write(tmp_path, MINIMAL.replace('"tarot650"', '"tarot"')))
    assert error.key == "vehicle"
    error = config_error(write(tmp_path, MINIMAL.replace('duration_s', 'controller = "lqr"\n'
                                                         'duration_s')))
    assert error.key == "controller"


def test_bad_expectation_kind(tmp_path: Path) -> None:
    text = MINIMAL + '\n[expect]\n[[expect.events]]\nkind = "found"\nwithin_s = 1.0\n'
    error = config_error(write(tmp_path, text))
    assert error.key == "expect.events[0].kind"


def test_missing_scenario_name_lists_the_available_ones() -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario("no_such_scenario_xyz")
    assert "perception_gps_offset" in info.value.message


@pytest.mark.parametrize("outcome", ["landed", "fallback", "link_lost", "vehicle_disarmed",
                                     "pilot_takeover"])
def test_expected_outcome(tmp_path: Path, outcome: str) -> None:
    path = write(tmp_path, MINIMAL + f'[expect]\noutcome = "{outcome}"\n')
    assert load_scenario(path).checks.outcome == outcome
    assert load_scenario(write(tmp_path, MINIMAL, "plain.toml")).checks.outcome == "landed"


def test_unknown_outcome(tmp_path: Path) -> None:
    error = config_error(write(tmp_path, MINIMAL + '[expect]\noutcome = "crashed"\n'))
    assert error.key == "expect.outcome" and "landed" in error.message


def test_every_shipped_vehicle_config_can_be_named(tmp_path: Path) -> None:
    """Pass: the names ``--vehicle`` and a scenario's ``vehicle`` accept are exactly the files
    of configs/vehicles/ (a new file cannot be forgotten, a name cannot dangle), and a scenario
    naming each of them loads with that vehicle (ArduPilot SITL's quad included)."""
    from companion.model.params import VEHICLES, config_dir
    assert set(VEHICLES) == {p.stem for p in (config_dir() / "vehicles").glob("*.toml")}
    assert "ardupilot_sitl_quad" in VEHICLES
    for name in VEHICLES:
        text = MINIMAL.replace('vehicle = "tarot650"', f'vehicle = "{name}"')
        assert load_scenario(write(tmp_path, text, f"{name}.toml")).vehicle == name
