"""A GNSS fix fused late is fused at its measurement time (companion/estimation/branch_filter.py).

A fix reaches the filter after its measurement: ArduPilot stamps GPS_RAW_INT when its driver
received the fix (the receiver's lag after the measurement, ``gps_receiver_lag_s``) and the
message arrives later still (its stream's phase: 0.06 s at ArduPilot SITL ``--speedup 1``,
0.17 s at ``--speedup 2``). The filter must take both the position and the velocity of the fix
at ``stamp − gps_receiver_lag_s`` and move them to its own time by the motion its IMU
propagated since (``BranchFilter.motion_since``).

The flights here are synthetic and noise-free, so every error is a timing error: level flight
(yaw 0, body axes = NED), a perfect 400 Hz IMU, a compass on the declination, 5 Hz fixes
delivered ``DELIVERY_S`` after their stamp, the vehicle going north from rest to 1 m/s, on,
braking, then east (the tier's U-path in miniature).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from companion.config import ConfigError
from companion.estimation.branch_filter import BranchFilter
from companion.estimation.filter_config import (LINK_FILTERS, load_link_filter_config,
                                                load_named_filter_config,
                                                load_named_link_filter_config)
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import GRAVITY_M_S2, config_dir
from companion.samples import GpsSample, ImuSample, MagSample

ORIGIN = GeodeticOrigin(-35.3632621, 149.1652374, 584.09)
IMU_DT_S, GPS_DT_S, MAG_DT_S = 0.0025, 0.2, 0.02
#: ArduPilot SITL: SIM_GPS1_LAG_MS = 100 ms, GPS_RAW_INT 0.17 s after its stamp at --speedup 2
RECEIVER_LAG_S, DELIVERY_S = 0.1, 0.17
#: (start s, end s, NED acceleration m/s²): north to 1 m/s, cruise, brake, east to 1 m/s
SEGMENTS = ((2.0, 4.0, (0.5, 0.0)), (10.0, 12.0, (-0.5, 0.0)), (12.0, 14.0, (0.0, 0.5)))
DURATION_S = 20.0


def _acceleration(t: float) -> tuple[float, float]:
    for start, end, a in SEGMENTS:
        if start <= t < end:
            return a
    return (0.0, 0.0)


def _truth(t: float) -> tuple[np.ndarray, np.ndarray]:
    """(NED north-east position m, velocity m/s) at ``t``: the SEGMENTS integrated exactly."""
    p, v = np.zeros(2), np.zeros(2)
    edges = sorted({0.0, t} | {e for start, end, _ in SEGMENTS for e in (start, end) if e < t})
    for t0, t1 in zip(edges, edges[1:]):
        a, dt = np.array(_acceleration(t0)), t1 - t0
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
    return p, v


def _fly(receiver_lag_s: float, true_lag_s: float = RECEIVER_LAG_S,
         delivery_s: float = DELIVERY_S) -> list[tuple[float, float]]:
    """(time s, horizontal |estimate − truth| m) after each IMU sample, for a filter told
    ``receiver_lag_s`` while the fixes are measured ``true_lag_s`` before their stamp and
    fused ``delivery_s`` after it."""
    base = load_named_filter_config()
    config = dataclasses.replace(base, measurement=dataclasses.replace(
        base.measurement, gps_receiver_lag_s=receiver_lag_s))
    bf = BranchFilter(config, ORIGIN, 0.0, position_ned=(0.0, 0.0, -3.0))
    pending: list[GpsSample] = []       # fixes on their way: stamp + delivery_s
    errors = []
    n_gps = 0
    for k in range(int(DURATION_S / IMU_DT_S) + 1):
        t = k * IMU_DT_S
        a_n, a_e = _acceleration(t)
        bf.predict_imu(ImuSample(t, 0, (a_n, a_e, -GRAVITY_M_S2), (0.0, 0.0, 0.0)))
        if k % round(MAG_DT_S / IMU_DT_S) == 0:
            bf.update_mag(MagSample(t, 0, (0.22, 0.0, -0.5)))
        stamp = (n_gps + 1) * GPS_DT_S            # the driver's stamp of the next fix
        if t + 1e-9 >= stamp:
            measured = stamp - true_lag_s
            p, v = _truth(measured)
            lat, lon, alt = ORIGIN.to_geodetic(p[0], p[1], -3.0)
            pending.append(GpsSample(stamp, 0, lat, lon, alt, (v[0], v[1], 0.0), 3, 14, 0.8))
            n_gps += 1
        while pending and t + 1e-9 >= pending[0].t + delivery_s:
            bf.update_gps(pending.pop(0))
        p, _ = _truth(t)
        errors.append((t, float(np.hypot(*(bf.pose()[:2] - p)))))
    return errors


def _worst_moving(errors: list[tuple[float, float]]) -> float:
    """The largest error from the first acceleration on (the hover before it is trivial)."""
    return max(e for t, e in errors if t >= SEGMENTS[0][0])


@pytest.fixture(scope="module")
def told() -> list[tuple[float, float]]:
    return _fly(RECEIVER_LAG_S)


def test_truth_helper_integrates_the_segments() -> None:
    """The synthetic truth: 1 m/s north at 4 s (7 m travelled by 10 s: 1 m accelerating, 6 m
    cruising), stopped north at 12 s, 1 m/s east at 14 s; within 1e-9."""
    p, v = _truth(10.0)
    assert p == pytest.approx([7.0, 0.0], abs=1e-9) and v == pytest.approx([1.0, 0.0], abs=1e-9)
    _, v = _truth(12.0)
    assert v == pytest.approx([0.0, 0.0], abs=1e-9)
    _, v = _truth(15.0)
    assert v == pytest.approx([0.0, 1.0], abs=1e-9)


def test_a_late_fix_told_its_lag_leaves_no_lag(told) -> None:
    """Fixes measured 0.1 s before their stamp and fused 0.17 s after it (0.27 s old), the
    filter told the 0.1 s: the horizontal estimate stays within 0.06 m of the truth from the
    first acceleration on, through two accelerations, a brake and a turn at 0.5 m/s² (0.041 m
    measured, just after the first acceleration: the motion carried over the age is the
    filter's own, whose attitude the accelerometer's tilt correction bent meanwhile). The
    filter that fused the fix's velocity as the velocity of now was 0.276 m off here (measured
    with that update_gps put back)."""
    assert _worst_moving(told) <= 0.06


def test_an_untold_receiver_lag_is_a_position_lag(told) -> None:
    """The same flight with gps_receiver_lag_s = 0 (the lag not told): the estimate trails by
    about the lag's distance, 0.1 s × 1 m/s — its largest error is above 0.10 m (0.147 m
    measured) and at least three times the told filter's."""
    untold = _worst_moving(_fly(0.0))
    assert untold > 0.10
    assert untold >= 3.0 * _worst_moving(told)


def test_a_fix_stamped_at_its_measurement_needs_no_lag() -> None:
    """Our simulator's case, a fix stamped when it was measured and fused 0.12 s later
    (configs/sensors/default.toml latency_s), the default gps_receiver_lag_s = 0: the
    estimate stays within 0.04 m of the truth (0.021 m measured; 0.130 m with the velocity
    fused as the velocity of now)."""
    errors = _fly(0.0, true_lag_s=0.0, delivery_s=0.12)
    assert load_named_filter_config().measurement.gps_receiver_lag_s == 0.0
    assert _worst_moving(errors) <= 0.04


def test_motion_since_is_the_propagated_motion() -> None:
    """At a constant 5 m/s² north from rest (beyond the accelerometer tilt gate, so the
    attitude stays level), after 1 s of 400 Hz predictions: motion_since(t) is
    (v·τ + ½aτ², aτ) with τ = 1 − t, within 1e-5 m and 1e-6 m/s, between two IMU samples too
    (linear interpolation of the position errs by at most a·dt²/8 = 4e-6 m); zero at or after
    the latest sample; clipped to the record kept (gps_max_age_s = 0.5 s back); restarted by
    reset_from."""
    config = load_named_filter_config()
    bf = BranchFilter(config, ORIGIN, 0.0)
    for k in range(401):
        bf.predict_imu(ImuSample(k * IMU_DT_S, 0, (5.0, 0.0, -GRAVITY_M_S2), (0.0, 0.0, 0.0)))
    for t in (0.9, 0.75, 0.60125):
        tau = 1.0 - t
        moved = bf.motion_since(t)
        assert moved[0] == pytest.approx(5.0 * t * tau + 2.5 * tau ** 2, abs=1e-5)
        assert moved[3] == pytest.approx(5.0 * tau, abs=1e-6)
        assert np.abs(moved[[1, 2, 4, 5]]).max() < 1e-6
    assert not bf.motion_since(1.0).any() and not bf.motion_since(2.0).any()
    oldest = 1.0 - config.measurement.gps_max_age_s
    assert bf.motion_since(0.1)[3] == pytest.approx(bf.motion_since(oldest)[3], abs=5.0 * IMU_DT_S)
    bf.reset_from(bf.copy_state())
    assert not bf.motion_since(0.9).any()
    bf.predict_imu(ImuSample(1.0 + IMU_DT_S, 0, (5.0, 0.0, -GRAVITY_M_S2), (0.0, 0.0, 0.0)))
    assert bf.motion_since(0.9)[3] == pytest.approx(5.0 * IMU_DT_S, abs=1e-9)


def test_the_ardupilot_link_file_sets_the_receiver_lag() -> None:
    """configs/filters/ardupilot.toml sets gps_receiver_lag_s = 0.1 s (ArduPilot SITL's
    SIM_GPSn_LAG_MS) over configs/perception/filters.toml and changes nothing else."""
    base = load_named_filter_config()
    link = load_named_link_filter_config("ardupilot")
    assert link.measurement.gps_receiver_lag_s == 0.1
    assert dataclasses.replace(link.measurement, gps_receiver_lag_s=0.0) == base.measurement
    assert (link.process, link.initial, link.dynamic_model) == (base.process, base.initial,
                                                                base.dynamic_model)


@pytest.mark.parametrize("text, names", [
    ("[measurement]\ngps_receiver_lag_s = 1.5\n", ("gps_receiver_lag_s", "1")),
    ("[measurement]\ngps_receiver_lag_s = -0.1\n", ("gps_receiver_lag_s", "0")),
    ("[measurement]\ngps_receiver_lag_s = 0.1\nlidar_m = 0.1\n", ("lidar_m",)),
    ("[measurement]\n", ("gps_receiver_lag_s",)),
], ids=["above", "negative", "other_key", "missing"])
def test_a_bad_link_file_names_file_key_and_range(tmp_path: Path, text: str,
                                                  names: tuple[str, ...]) -> None:
    """A link file with the lag out of 0–1 s, another key, or no lag: ConfigError whose
    message names the file and the key (and the range's bound where it is out of range)."""
    path = tmp_path / "bad_link.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_link_filter_config(load_named_filter_config(), path)
    message = str(error.value)
    assert "bad_link.toml" in message
    for name in names:
        assert name in message


def test_every_shipped_link_file_can_be_named() -> None:
    """Pass: the names ``ftc run --link-filters`` accepts (besides ``none``) are exactly the
    files of configs/filters/, and each loads."""
    assert set(LINK_FILTERS) == {p.stem for p in (config_dir() / "filters").glob("*.toml")}
    for name in LINK_FILTERS:
        load_named_link_filter_config(name)


def _climb_truth(t: float) -> tuple[float, float]:
    """(down m, vertical acceleration m/s², NED) of a 5 m climb: hover at 3 m to 2 s, 1 m/s²
    up for 1 s, 1 m/s for 4 s, 1 m/s² braking for 1 s, hover at 8 m."""
    if t < 2.0:
        return -3.0, 0.0
    if t < 3.0:
        return -3.0 - 0.5 * (t - 2.0) ** 2, -1.0
    if t < 7.0:
        return -3.5 - (t - 3.0), 0.0
    if t < 8.0:
        return -7.5 - (t - 7.0) + 0.5 * (t - 7.0) ** 2, 1.0
    return -8.0, 0.0


def test_a_climb_on_gnss_alone_is_not_held_back_by_the_links_zero_vertical_velocity() -> None:
    """A 5 m climb at 1 m/s with GNSS as the only height source (above a rangefinder's range):
    the fixes carry the link's down velocity 0.0 (GPS_RAW_INT has ground speed and course only,
    companion/link/decode.py). Pass: the filter's height stays within 0.05 m of the truth
    (measured 0.003 m); fusing that 0.0 as a measurement, as the filter once did, held the
    vertical velocity toward zero and left the height 2.66 m behind in the climb."""
    bf = BranchFilter(load_named_filter_config(), ORIGIN, 0.0, position_ned=(0.0, 0.0, -3.0))
    worst, n_gps = 0.0, 0
    for k in range(int(10.0 / IMU_DT_S) + 1):
        t = k * IMU_DT_S
        down, a_down = _climb_truth(t)
        bf.predict_imu(ImuSample(t, 0, (0.0, 0.0, a_down - GRAVITY_M_S2), (0.0, 0.0, 0.0)))
        if k % round(MAG_DT_S / IMU_DT_S) == 0:
            bf.update_mag(MagSample(t, 0, (0.22, 0.0, -0.5)))
        if t + 1e-9 >= (n_gps + 1) * GPS_DT_S:
            n_gps += 1
            lat, lon, alt = ORIGIN.to_geodetic(0.0, 0.0, down)
            bf.update_gps(GpsSample(t, 0, lat, lon, alt, (0.0, 0.0, 0.0), 3, 14, 0.8))
        worst = max(worst, abs(bf.pose()[2] - down))
    assert worst <= 0.05, worst
