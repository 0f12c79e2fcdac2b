"""The fault vocabulary and schedule: each kind acts on exactly its target/field and window."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import ConfigError, load_toml
from companion.faults import (
    KINDS,
    TARGETS,
    Fault,
    FaultError,
    FaultSchedule,
    fault_from_table,
    faults_from_tables,
)

VALUE = (0.5, -2.0, 3.0)
SAMPLE = np.array([1.0, 2.0, 4.0])
#: the value each sensor kind takes in the property test (noise: a standard deviation)
VALUES = {"offset": VALUE, "gain": VALUE, "drift": VALUE, "noise": (0.5, 2.0, 3.0),
          "stuck": (), "dropout": ()}


def schedule(*faults: Fault, seed: int = 0) -> FaultSchedule:
    return FaultSchedule(faults, np.random.default_rng(seed))


def expected(kind: str, t: float, start: float, seed: int) -> np.ndarray | None:
    """What one active sensor fault of ``kind`` with VALUES[kind] makes of SAMPLE."""
    v = np.array(VALUES[kind])
    return {
        "offset": lambda: SAMPLE + v,
        "gain": lambda: SAMPLE * v,
        "drift": lambda: SAMPLE + v * (t - start),
        "noise": lambda: SAMPLE + np.random.default_rng(seed).standard_normal(3) * v,
        "stuck": lambda: SAMPLE,
        "dropout": lambda: None,
    }[kind]()


@st.composite
def windows(draw: st.DrawFn) -> tuple[float, float, float]:
    """(start, end, t) with t anywhere, often exactly on or just beside an edge."""
    start = draw(st.floats(0.0, 50.0))
    end = start + draw(st.one_of(st.floats(1e-3, 50.0), st.just(math.inf)))
    edges = [start, math.nextafter(start, -1.0), end, math.nextafter(end, 0.0)]
    t = draw(st.one_of(st.floats(0.0, 120.0),
                       st.sampled_from([e for e in edges if 0.0 <= e < math.inf])))
    return start, end, t


@given(kind=st.sampled_from(list(VALUES)), window=windows())
def test_sensor_fault_acts_on_its_target_field_and_window_only(
        kind: str, window: tuple[float, float, float]) -> None:
    start, end, t = window
    sched = schedule(Fault("gps1", kind, VALUES[kind], field="velocity", start=start, end=end),
                     seed=3)
    sample = SAMPLE.copy()
    out = sched.apply("gps1", "velocity", t, sample)
    if start <= t < end:
        want = expected(kind, t, start, seed=3)
        if want is None:
            assert out is None
        else:
            assert out is not sample and np.array_equal(out, want)
    else:
        assert out is sample
    assert np.array_equal(sample, SAMPLE)                    # never mutated
    for target, field in (("gps1", "position"), ("gps2", "velocity"), ("imu1", "accel")):
        assert sched.apply(target, field, t, sample) is sample


def test_default_fields() -> None:
    defaults = {"gps1": "position", "imu2": "accel", "mag1": "field", "lidar2": "distance",
                "baro": "pressure", "esc": "current", "motor3": "output"}
    for target, field in defaults.items():
        kind = "fail" if target.startswith("motor") else "dropout"
        assert Fault(target, kind).field == field
    assert Fault("imu3", "offset", VALUE, field="gyro").field == "gyro"


def test_stuck_holds_the_first_value_seen_in_its_window() -> None:
    sched = schedule(Fault("imu1", "stuck", start=2.2, end=5.0))
    seen = {}
    for k in range(13):
        t = 0.5 * k
        out = sched.apply("imu1", "accel", t, np.full(3, float(k)))
        assert out is not None
        seen[t] = out[0]
        out[:] = -99.0                        # the caller's copy: must not alter the hold
    assert [seen[t] for t in (0.0, 1.5, 2.0)] == [0.0, 3.0, 4.0]
    assert all(seen[t] == 5.0 for t in (2.5, 3.0, 4.0, 4.5))   # first at/after 2.2 is t = 2.5
    assert [seen[t] for t in (5.0, 6.0)] == [10.0, 12.0]


def test_stuck_state_is_per_fault_and_reset_when_cleared_or_re_added() -> None:
    stuck_imu, stuck_mag = Fault("imu1", "stuck"), Fault("mag1", "stuck")
    sched = schedule(stuck_imu, stuck_mag)
    assert sched.apply("imu1", "accel", 0.0, np.ones(3))[0] == 1.0
    assert sched.apply("mag1", "field", 0.0, np.full(3, 7.0))[0] == 7.0
    sched.clear("imu1")
    sched.add(stuck_imu)
    assert sched.apply("imu1", "accel", 1.0, np.full(3, 2.0))[0] == 2.0
    assert sched.apply("mag1", "field", 1.0, np.zeros(3))[0] == 7.0     # untouched
    twice = schedule(Fault("baro", "stuck", start=1.0), Fault("baro", "stuck", start=2.0))
    assert twice.apply("baro", "pressure", 1.0, np.float64(100.0)) == 100.0
    assert twice.apply("baro", "pressure", 2.0, np.float64(50.0)) == 100.0  # first holds


def test_drift_ramps_from_its_start() -> None:
    sched = schedule(Fault("gps2", "drift", (0.1, 0.0, -0.2), start=10.0))
    for t in (10.0, 12.0, 20.0):
        out = sched.apply("gps2", "position", t, np.zeros(3))
        np.testing.assert_allclose(out, [0.1 * (t - 10), 0.0, -0.2 * (t - 10)])


def test_noise_is_seeded_and_has_the_requested_std() -> None:
    def draws(seed: int) -> np.ndarray:
        sched = schedule(Fault("lidar1", "noise", 0.3), seed=seed)
        return np.array([sched.apply("lidar1", "distance", 0.01 * k, np.float64(3.0))
                         for k in range(20000)])

    a, b, c = draws(1), draws(1), draws(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # relative standard error of a sample std of N Gaussian draws is 1/sqrt(2N) = 0.5 %
    assert abs(a.std() / 0.3 - 1.0) < 4 / math.sqrt(2 * len(a))
    assert a.shape == (20000,)                               # scalar samples stay scalar


def test_dropout_returns_none() -> None:
    sched = schedule(Fault("gps1", "offset", VALUE), Fault("gps1", "dropout", start=1.0, end=2.0))
    assert sched.apply("gps1", "position", 1.5, SAMPLE) is None
    np.testing.assert_array_equal(sched.apply("gps1", "position", 2.0, SAMPLE), SAMPLE + VALUE)


def test_faults_on_one_field_compose_in_the_order_given() -> None:
    offset, gain = Fault("mag2", "offset", VALUE), Fault("mag2", "gain", (2.0, 2.0, 2.0))
    np.testing.assert_array_equal(schedule(offset, gain).apply("mag2", "field", 0.0, SAMPLE),
                                  (SAMPLE + VALUE) * 2.0)
    np.testing.assert_array_equal(schedule(gain, offset).apply("mag2", "field", 0.0, SAMPLE),
                                  SAMPLE * 2.0 + VALUE)


def test_scalar_fields_keep_the_sample_shape() -> None:
    sched = schedule(Fault("lidar2", "offset", -1.0), Fault("esc", "gain", 0.5))
    assert sched.apply("lidar2", "distance", 0.0, np.float64(3.0)) == 2.0
    np.testing.assert_array_equal(sched.apply("esc", "current", 0.0, np.array([4.0, 6.0])),
                                  [2.0, 3.0])                 # every ESC alike


def test_motor_effectiveness_fail_and_stuck() -> None:
    sched = schedule(Fault("motor6", "fail", start=18.28),
                     Fault("motor2", "effectiveness", 0.5, start=10.0, end=20.0),
                     Fault("motor2", "effectiveness", 0.5, start=15.0),
                     Fault("motor4", "stuck", start=5.0, end=6.0))
    assert sched.motor_effectiveness(8, 0.0) == (1.0,) * 8
    assert sched.motor_effectiveness(8, 12.0) == (1.0, 0.5) + (1.0,) * 6
    assert sched.motor_effectiveness(8, 19.0) == (1.0, 0.25, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0)
    assert sched.motor_effectiveness(8, 25.0) == (1.0, 0.5, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0)
    assert [sched.motor_stuck(3, t) for t in (4.9, 5.0, 5.9, 6.0)] == [False, True, True, False]
    assert not sched.motor_stuck(5, 30.0)                     # failed, not stuck
    with pytest.raises(ValueError, match="motor6 but the vehicle has 4 motors"):
        sched.motor_effectiveness(4, 0.0)
    assert schedule().motor_effectiveness(4, 0.0) == (1.0,) * 4


def test_software_faults_are_exposed_per_estimator() -> None:
    zz = Fault("kf1", "covariance", -0.1, field="zz")
    xx = Fault("kf2", "covariance", -0.01, field="xx", start=3.0)
    sched = schedule(zz, xx)
    assert sched.software_faults("kf1", 0.0) == (zz,)
    assert sched.software_faults("kf2", 0.0) == ()
    assert sched.software_faults("kf2", 3.0) == (xx,)
    assert sched.apply("kf1", "zz", 0.0, SAMPLE) is SAMPLE    # not a sensor


def test_clear_and_add() -> None:
    gps, lidar = Fault("gps1", "offset", VALUE), Fault("lidar1", "dropout")
    sched = schedule(gps, lidar, Fault("motor1", "fail"), Fault("kf1", "covariance", -0.1,
                                                               field="zz"))
    sched.clear("gps1")
    assert sched.apply("gps1", "position", 0.0, SAMPLE) is SAMPLE
    assert sched.apply("lidar1", "distance", 0.0, 3.0) is None
    sched.clear("motor1")
    assert sched.motor_effectiveness(4, 0.0) == (1.0,) * 4
    sched.add(gps)
    assert sched.faults == (lidar, Fault("kf1", "covariance", -0.1, field="zz"), gps)
    sched.clear()
    assert sched.faults == () and sched.software_faults("kf1", 0.0) == ()
    with pytest.raises(ValueError, match="gps1"):
        sched.clear("gps3")


@pytest.mark.parametrize(("kwargs", "key", "fragment"), [
    ({"target": "gps3", "kind": "offset"}, "target", "allowed: gps1, gps2, imu1"),
    ({"target": "gps1", "kind": "bias"}, "kind", "allowed: " + ", ".join(KINDS)),
    ({"target": "gps1", "kind": "fail"}, "kind", "not valid for target 'gps1'"),
    ({"target": "motor1", "kind": "offset", "value": 1.0}, "kind", "effectiveness, fail"),
    ({"target": "gps1", "kind": "offset", "value": (1.0, 2.0)}, "value", "expected 3"),
    ({"target": "lidar1", "kind": "offset", "value": (1.0, 2.0, 3.0)}, "value", "expected 1"),
    ({"target": "motor2", "kind": "effectiveness", "value": 1.2}, "value", "allowed [0.0, 1.0]"),
    ({"target": "motor2", "kind": "effectiveness", "value": -0.1}, "value", "allowed [0.0, 1.0]"),
    ({"target": "imu1", "kind": "noise", "value": (0.1, -0.1, 0.1)}, "value[1]", "allowed [0.0"),
    ({"target": "gps1", "kind": "offset", "value": (1.0, math.nan, 0.0)}, "value[1]", "finite"),
    ({"target": "gps1", "kind": "stuck", "value": (1.0, 1.0, 1.0)}, "value", "takes no value"),
    ({"target": "gps1", "kind": "offset", "value": VALUE, "field": "accel"}, "field",
     "allowed: position, velocity"),
    ({"target": "kf1", "kind": "covariance", "value": -0.1}, "field", "required"),
    ({"target": "gps1", "kind": "dropout", "start": -1.0}, "start", "allowed [0, inf)"),
    ({"target": "gps1", "kind": "dropout", "start": math.nan}, "start", "allowed"),
    ({"target": "gps1", "kind": "dropout", "start": 5.0, "end": 5.0}, "end", "allowed (5.0, inf]"),
    ({"target": "gps1", "kind": "dropout", "start": 5.0, "end": math.nan}, "end", "allowed"),
])
def test_invalid_faults_are_rejected_with_clear_errors(kwargs: dict, key: str,
                                                       fragment: str) -> None:
    with pytest.raises(FaultError) as err:
        Fault(**kwargs)
    assert err.value.key == key and fragment in err.value.message


def test_every_target_has_a_default_or_required_field() -> None:
    assert len(TARGETS) == 21 and {f"motor{i}" for i in range(1, 9)} <= TARGETS.keys()
    for name, spec in TARGETS.items():
        assert spec.fields and spec.kinds and set(spec.kinds) <= set(KINDS), name


def test_faults_from_toml(write_toml) -> None:
    path = write_toml("""
[[faults]]
target = "gps1"
kind = "offset"
value = [5, 5, 0]
start = 7.0
end = 15.8

[[faults]]
target = "lidar1"
kind = "offset"
value = -1.0
start = 17.8

[[faults]]
target = "kf1"
kind = "covariance"
field = "zz"
value = -0.1

[[faults]]
target = "motor6"
kind = "fail"
start = 18.28
""", "scenario.toml")
    faults = faults_from_tables(load_toml(path).tables("faults"))
    assert faults == (
        Fault("gps1", "offset", (5.0, 5.0, 0.0), start=7.0, end=15.8),
        Fault("lidar1", "offset", (-1.0,), field="distance", start=17.8),
        Fault("kf1", "covariance", (-0.1,), field="zz"),
        Fault("motor6", "fail", start=18.28),
    )
    assert faults[1].end == math.inf and faults[2].start == 0.0


@pytest.mark.parametrize(("body", "key", "fragment"), [
    ('target = "gps9"\nkind = "offset"\nvalue = [1, 2, 3]', "faults[0].target", "allowed: gps1"),
    ('target = "gps1"\nkind = "offset"\nvalue = [1, 2]', "faults[0].value", "expected 3"),
    ('target = "lidar1"\nkind = "offset"\nvalue = [1, 2]', "faults[0].value", "not a number"),
    ('target = "motor1"\nkind = "effectiveness"\nvalue = 2', "faults[0].value", "[0.0, 1.0]"),
    ('target = "gps1"\nkind = "dropout"\nvalue = 1', "faults[0].value", "takes no value"),
    ('target = "gps1"\nkind = "dropout"\nstart = 3\nend = 2', "faults[0].end", "allowed"),
    ('target = "gps1"\nkind = "dropout"\nstrat = 3', "faults[0].strat", "unknown key"),
    ('target = "gps1"\nkind = "offset"\nvalue = [1, nan, 0]', "faults[0].value[1]", "finite"),
])
def test_bad_fault_tables_name_file_and_key(write_toml, body: str, key: str,
                                            fragment: str) -> None:
    path = write_toml(f"[[faults]]\n{body}\n", "scenario.toml")
    with pytest.raises(ConfigError) as err:
        fault_from_table(load_toml(path).tables("faults")[0])
    assert err.value.source == str(path) and err.value.key == key
    assert fragment in str(err.value)
