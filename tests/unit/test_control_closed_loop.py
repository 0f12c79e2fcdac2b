"""The four position controllers in closed loop on the ideal point mass + first-order
attitude model of tests/unit/control_sim.py (DJI S500, 100 Hz control, τ_att = 0.1 s, every
command through SetpointLimits).

All numbers quoted below were measured with configs/control/default.toml; the assertions
keep a margin under them.
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.control.controller_config import (
    CONTROLLERS, build_position_controller, build_setpoint_limits, load_named_control_config)
from companion.model.params import load_named_vehicle
from tests.unit.control_sim import Run, circle, gust_onset, hold, simulate

CONFIG = load_named_control_config()
S500 = load_named_vehicle("dji_s500")
CIRCLE = circle(3.0, 20.0, 2.0)       # the ch4 circle: radius 3 m, here 20 s a lap (0.94 m/s)
HOLD = hold([0.0, 0.0, -2.0])
#: 1.5 N north + 1.0 N east rising as 1 − cos over 10 s: the smooth, differentiable wind the
#: observer design assumes (§4.3), constant from t = 10 s.
GUST = gust_onset([1.5, 1.0, 0.0], 10.0)


def fly(name: str, reference, duration_s: float = 40.0, **kwargs) -> Run:
    limits = build_setpoint_limits(S500, CONFIG)
    run = simulate(build_position_controller(name, S500, CONFIG), limits, reference,
                   S500.mass_kg, duration_s, **kwargs)
    assert limits.rejected == 0
    return run


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_reaches_and_holds_a_set_point(name: str) -> None:
    # From 2.5 m and 1 m off. Measured worst error over the last 10 s: obs_sta 0.0005 m,
    # sta 0.049, adaptive_sta 0.076 (its gain-adaptation limit cycle), pid < 0.0001.
    run = fly(name, HOLD, 30.0, start_ned=(2.0, -1.5, -1.0))
    error = np.linalg.norm(run.position - run.reference, axis=1)
    assert error[-1000:].max() < 0.1


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_tracks_the_circle_without_wind(name: str) -> None:
    # RMS over t ≥ 10 s, measured: obs_sta 0.0015 m, sta 0.019, adaptive_sta 0.049, pid 0.0029;
    # altitude RMS ≤ 0.02 m for all.
    run = fly(name, CIRCLE)
    assert run.rms_xy(10.0) < 0.1
    assert run.rms_z(10.0) < 0.03


def test_in_a_smooth_wind_obs_sta_tracks_the_circle_best() -> None:
    # Horizontal RMS over t ≥ 10 s, measured: obs_sta 0.0026 m, adaptive_sta 0.049,
    # pid 0.034, sta 0.275. Asserted: obs_sta at least 3× better than each other one.
    rms = {name: fly(name, CIRCLE, wind_n=GUST).rms_xy(10.0) for name in CONTROLLERS}
    for other in ("sta", "pid", "adaptive_sta"):
        assert 3.0 * rms["obs_sta"] < rms[other], rms


def test_in_a_smooth_wind_obs_sta_holds_position_better_than_pid() -> None:
    # Hover, RMS over t ≥ 10 s, measured: obs_sta 0.0025 m, pid 0.034 (its integrator lags the
    # rising wind), sta 0.0031 (too close to order).
    assert 3.0 * fly("obs_sta", HOLD, wind_n=GUST).rms_xy(10.0) < fly("pid", HOLD, wind_n=GUST).rms_xy(10.0)


@pytest.mark.parametrize("reference", [HOLD, CIRCLE], ids=["hold", "circle"])
def test_in_a_wind_step_the_observer_beats_the_plain_sta(reference) -> None:
    # 1.5 N + 1.0 N applied at once at t = 0 (not the smooth wind the design assumes). RMS over
    # the 40 s, measured: hold obs_sta 0.29 m vs sta 1.88; circle 0.35 vs 2.36. Here the
    # ArduPilot PID does better than obs_sta (0.13 and 0.14 m): its velocity loop reacts in
    # ≈ 1 s while the observer needs 6 s to converge (test_control_laws.py).
    def step(t: float) -> np.ndarray:
        return np.array([1.5, 1.0, 0.0])

    assert 3.0 * fly("obs_sta", reference, wind_n=step).rms_xy() < fly("sta", reference, wind_n=step).rms_xy()


def test_obs_sta_exposes_the_wind_it_cancels() -> None:
    limits = build_setpoint_limits(S500, CONFIG)
    controller = build_position_controller("obs_sta", S500, CONFIG)
    simulate(controller, limits, HOLD, S500.mass_kg, 30.0, wind_n=GUST)
    assert controller.wind_estimate_n == pytest.approx((1.5, 1.0), abs=0.05)
