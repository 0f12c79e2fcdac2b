"""The helpers the speed work of issue 11 added to hot paths give exactly what they replace.

Each test states its pass criterion. "Exactly" means bit for bit (``==`` on floats, no
tolerance) wherever the helper claims the same floating-point operations as the code it
replaced; the end-to-end guard is ``tests/integration/test_golden_outputs.py``.

* :func:`companion.model.frames.dcm_rows_from_quat` — the rows of ``dcm_from_quat``;
* ``companion.estimation.branch_filter._inverse`` — ``scipy.linalg.inv`` (1×1 as 1/s);
* ``companion.estimation.branch_filter._F_TERMS`` — the transition matrix ``predict_imu`` stores
  is the module docstring's F (F_pv = I·dt, F_vθ = −[a_f]×·dt, F_θb = −R̂·dt);
* :meth:`companion.model.pid.Pid._filter_alphas` — the cached α's follow a change of Δt and of
  the gains;
* :class:`sitl.vehicle.vehicle.SimVehicle` — the SERVO outputs built on demand and the battery
  current summed when ESC samples arrive equal what the step used to store;
* :meth:`sitl.sensors.noise.NoiseBlock.next_values` — the rows of :meth:`~sitl.sensors.noise.
  NoiseBlock.next`, as floats, across block refills.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from companion.estimation import branch_filter as bf_module
from companion.estimation.branch_filter import BranchFilter
from companion.estimation.filter_config import load_named_filter_config
from companion.model.filters import lowpass_alpha
from companion.model.frames import dcm_from_quat, dcm_rows_from_quat, quat_normalize
from companion.model.geodesy import GeodeticOrigin
from companion.model.params import load_named_vehicle
from companion.model.pid import Pid, PidGains
from companion.samples import EscSample, ImuSample
from sitl.sensors.noise import NoiseBlock, RandomWalk
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.vehicle.vehicle import SimVehicle
from sitl.world import World

RNG_SEED = 11


def _random_quaternions(n: int) -> list[tuple[float, float, float, float]]:
    rng = np.random.default_rng(RNG_SEED)
    return [quat_normalize(tuple(q)) for q in rng.normal(size=(n, 4)).tolist()]


def test_dcm_rows_are_the_rows_of_dcm_from_quat() -> None:
    """Pass: for 200 seeded unit quaternions the nested tuples equal ``dcm_from_quat``'s
    matrix element by element, exactly, and hold plain floats."""
    for q in _random_quaternions(200):
        rows = dcm_rows_from_quat(q)
        assert np.array_equal(np.array(rows), dcm_from_quat(q))
        assert all(type(v) is float for row in rows for v in row)


def test_inverse_of_a_1x1_is_scipys_bit_for_bit_and_larger_ones_are_scipys() -> None:
    """Pass: 1×1 inverses equal ``scipy.linalg.inv`` exactly for 20,000 seeded values of both
    signs over 600 decades; 3×3 and 6×6 SPD inverses equal scipy's exactly (they are scipy's)."""
    rng = np.random.default_rng(RNG_SEED)
    values = rng.choice([-1.0, 1.0], 20_000) * 10.0 ** rng.uniform(-300.0, 300.0, 20_000)
    for v in values:
        s = np.array([[v]])
        assert bf_module._inverse(s)[0, 0] == scipy.linalg.inv(s)[0, 0]
    for n in (3, 6):
        a = rng.normal(size=(n, n))
        s = a @ a.T + np.eye(n)
        assert np.array_equal(bf_module._inverse(s), scipy.linalg.inv(s))


@pytest.mark.parametrize("bad, error", [(0.0, np.linalg.LinAlgError), (math.nan, ValueError),
                                        (math.inf, ValueError)])
def test_inverse_of_a_1x1_fails_as_scipy_does(bad: float, error: type[Exception]) -> None:
    """Pass: a singular (0) or non-finite 1×1 raises the exception ``scipy.linalg.inv`` raises
    for it (LinAlgError, ValueError), so ``BranchFilter._update`` handles it as before."""
    s = np.array([[bad]])
    with pytest.raises(error):
        scipy.linalg.inv(s)
    with pytest.raises(error):
        bf_module._inverse(s)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def test_predict_imu_stores_the_documented_transition_matrix() -> None:
    """Pass: after an IMU sample at a tilted attitude, the filter's F equals the module
    docstring's F — identity plus F_pv = I·dt, F_vθ = −[R̂·f]×·dt, F_θb = −R̂·dt, with R̂ the
    attitude before the sample — within 1e-15 (the scalar products may differ from numpy's
    matrix-vector product in the last bit), and is the identity everywhere else."""
    origin = GeodeticOrigin(45.0, 5.0, 200.0)
    filt = BranchFilter(load_named_filter_config(), origin, 0.0, euler=(0.2, -0.1, 0.7))
    accel, gyro, dt = (0.4, -0.3, -9.7), (0.05, -0.02, 0.1), 0.0025
    filt.predict_imu(ImuSample(1.0, 0, accel, gyro))          # starts the clock
    rot = dcm_from_quat(filt.quaternion())
    filt.predict_imu(ImuSample(1.0 + dt, 0, accel, gyro))
    expected = np.eye(12)
    expected[0:3, 3:6] = np.eye(3) * dt
    expected[3:6, 6:9] = _skew(rot @ np.array(accel)) * -dt
    expected[6:9, 9:12] = rot * -dt
    np.testing.assert_allclose(filt._ekf.F, expected, rtol=0.0, atol=1e-15)


def _reference_pid(gains: PidGains, steps: list[tuple[float, float, float]]) -> list[float]:
    """AC_PID by the module docstring, α recomputed at every step (target, measurement, Δt)."""
    out, target_f = [], None
    error_f = derivative = integrator = 0.0
    for target, measurement, dt in steps:
        if target_f is None:
            target_f = target
            error_f, derivative = target - measurement, 0.0
        else:
            target_f += lowpass_alpha(dt, gains.filt_t_hz) * (target - target_f)
            previous = error_f
            error_f += lowpass_alpha(dt, gains.filt_e_hz) * ((target_f - measurement) - error_f)
            derivative += lowpass_alpha(dt, gains.filt_d_hz) * ((error_f - previous) / dt - derivative)
        integrator = min(gains.imax, max(-gains.imax, integrator + gains.i * error_f * dt))
        out.append(gains.p * error_f + integrator + gains.d * derivative + gains.ff * target_f)
    return out


def test_pid_filter_alphas_follow_changes_of_dt_and_gains() -> None:
    """Pass: a Pid stepped with Δt switching between 2.5 ms, 10 ms and 1 ms gives exactly the
    outputs of the docstring's equations with α recomputed every step; after its gains are
    replaced it gives exactly what a new Pid with those gains gives."""
    gains = PidGains(p=0.8, i=0.5, d=0.02, imax=2.0, filt_e_hz=20.0, filt_d_hz=10.0, ff=0.1,
                     filt_t_hz=5.0)
    rng = np.random.default_rng(RNG_SEED)
    dts = [0.0025] * 20 + [0.01] * 20 + [0.001] * 20 + [0.0025] * 20
    steps = [(float(t), float(m), dt) for (t, m), dt in zip(rng.normal(size=(len(dts), 2)), dts)]
    pid = Pid(gains)
    assert [pid.update(t, m, dt) for t, m, dt in steps] == _reference_pid(gains, steps)

    other = dataclasses.replace(gains, filt_e_hz=2.0, filt_d_hz=40.0, filt_t_hz=0.0)
    pid.gains = other
    pid.reset()
    fresh = Pid(other)
    assert [pid.update(t, m, dt) for t, m, dt in steps] == \
        [fresh.update(t, m, dt) for t, m, dt in steps]


def test_vehicle_servo_outputs_and_battery_current_are_those_of_the_last_step() -> None:
    """Pass: over 2 s of an armed ground idle on the Tarot (so the ESCs report), every
    snapshot's SERVO outputs equal the servo map of the PWM the step flew, and its battery
    current equals the sum of the latest ESC sample of each motor, exactly."""
    vehicle = load_named_vehicle("tarot650")
    world = World(vehicle, load_sensor_config(default_sensor_config_path()), seed=2)
    sim = SimVehicle(world)
    assert sim.snapshot().pwm_servo == (0.0,) * 16
    assert sim.copter.arm(force=True)
    latest: dict[int, EscSample] = {}
    for _ in range(800):
        sim.step()
        latest |= {s.instance: s for s in sim._latest.values() if type(s) is EscSample}
        snap = sim.snapshot()
        assert snap.pwm_servo == vehicle.servo_map.to_servo(sim._pwm, 16)
        assert snap.battery_current_a == sum(s.current_a for s in latest.values())
    assert latest and snap.battery_current_a > 0.0


@pytest.mark.parametrize("kind", ["white", "walk"])
def test_noise_rows_as_floats_are_the_rows_of_next(kind: str) -> None:
    """Pass: a noise process read through ``next_values`` (and through both methods in turn)
    gives exactly the rows a twin with the same seed gives through ``next``, over 23 rows of
    blocks of 5 (four refills), as plain floats."""
    def make(seed: int) -> NoiseBlock:
        rng = np.random.default_rng(seed)
        if kind == "white":
            return NoiseBlock(rng, [0.1, 0.2, 0.3], rows=5)
        return RandomWalk(rng, [1.0, -1.0, 0.5], [0.1, 0.2, 0.3], rows=5)

    for pattern in ("values", "alternate"):
        reference, tested = make(RNG_SEED), make(RNG_SEED)
        for k in range(23):
            expected = reference.next().tolist()
            got = (tested.next_values() if pattern == "values" or k % 2
                   else tested.next().tolist())
            assert got == expected, (pattern, k)
            assert all(type(v) is float for v in got)
