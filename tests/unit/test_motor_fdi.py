"""Motor FDI (SPEC §6) on synthetic samples: the ESC-current detector, the model-based detector,
the shared decision rule, the facade's handling of bad input, the config and the response
policy."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config import ConfigError
from companion.estimation.motor_fdi import MotorFdi
from companion.estimation.motor_fdi_config import (load_motor_fdi_config,
                                                   load_named_motor_fdi_config)
from companion.estimation.motor_model_fdi import opposite_motors
from companion.estimation.motor_response import ResponsePolicy
from companion.model.esc import expected_current_a
from companion.model.params import config_dir, load_named_vehicle
from companion.samples import EscSample, ImuSample, MotorPwmSample
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config

CONFIG = load_named_motor_fdi_config()
X8 = load_named_vehicle("modulo_x8")
ESC_TAU_S = 0.3          # the simulator's ESC current lag (configs/sensors/default.toml)
ESC_NOISE_A = 0.1


def hover_pwm(vehicle=X8, scale: float = 1.0) -> tuple[float, ...]:
    return tuple(vehicle.rotor.pwm_for_thrust(f * scale) for f in vehicle.hover_thrusts_n())


def esc_samples(effectiveness, duration_s: float = 20.0, pwm=None, seed: int = 0, current=None):
    """Per 50 Hz tick, the samples: PWM at 25 Hz and ESC telemetry at 10 Hz, each motor drawing
    ``effectiveness(t)[i]·I_exp`` through the simulator's first-order current lag, plus 0.1 A
    noise (or ``current(t)``)."""
    rng = np.random.default_rng(seed)
    pwm = hover_pwm() if pwm is None else pwm
    c = CONFIG.current
    healthy = np.array([expected_current_a(X8.rotor.thrust_n(p), X8.rotor.f_max_n,
                                           c.idle_current_a, c.max_current_a) for p in pwm])
    lagged = healthy.copy()
    for k in range(round(duration_s * 50)):
        t = k * 0.02
        samples = [MotorPwmSample(t, 0, pwm)] if k % 2 == 0 else []
        lagged += (1 - math.exp(-0.02 / ESC_TAU_S)) * (np.asarray(effectiveness(t)) * healthy
                                                      - lagged)
        if k % 5 == 0:
            reading = (current(t) if current is not None
                       else lagged + rng.normal(0.0, ESC_NOISE_A, X8.n_motors))
            samples += [EscSample(t, i, 5000.0, max(0.0, float(a)), 15.2, 35.0)
                        for i, a in enumerate(reading)]
        yield samples


def esc_flight(effectiveness, duration_s: float = 20.0, pwm=None, seed: int = 0,
               current=None) -> MotorFdi:
    """A :class:`MotorFdi` fed :func:`esc_samples`."""
    fdi = MotorFdi(X8, CONFIG)
    for samples in esc_samples(effectiveness, duration_s, pwm, seed, current):
        fdi.step(samples)
    return fdi


def motor_loss(motor: int, value: float, start_s: float = 10.0):
    def effectiveness(t: float) -> list[float]:
        return [value if (i == motor - 1 and t >= start_s) else 1.0 for i in range(8)]
    return effectiveness


# --- current-based detector -------------------------------------------------------------------
def test_complete_current_drop_is_a_failure_with_a_measured_delay() -> None:
    fdi = esc_flight(motor_loss(6, 0.0))
    assert [(e.motor, e.servo, e.kind, e.detector) for e in fdi.events] == [
        (6, 8, "failed", "current")]
    delay = fdi.events[0].t - 10.0
    # Measured 1.0 s: the current (τ = 0.3 s) falls below 20 % of the expected in 0.48 s,
    # then the 0.1 s ratio filter, the 10 Hz telemetry and 0.2 s of persistence.
    assert 0.5 < delay < 1.2, delay
    assert fdi.events[0].effectiveness < 0.2


def test_partial_loss_is_reported_partial_with_its_estimate() -> None:
    fdi = esc_flight(motor_loss(2, 0.5))
    assert [(e.motor, e.kind) for e in fdi.events] == [(2, "partial")]
    assert fdi.events[0].effectiveness == pytest.approx(0.5, abs=0.05)
    assert fdi.events[0].t - 10.0 < 1.6          # measured 1.3 s (1 s persistence)
    assert fdi.effectiveness[1] == pytest.approx(0.5, abs=0.05)


def test_noise_alone_raises_nothing_and_every_esc_becomes_trusted() -> None:
    fdi = esc_flight(lambda t: [1.0] * 8, duration_s=120.0, seed=3)
    assert fdi.events == [] and all(fdi.current.live)


def test_low_throttle_is_not_judged_even_with_no_current() -> None:
    idle = hover_pwm(scale=0.1)                  # ≈ 0.7 A expected: below 1.5 A
    fdi = esc_flight(motor_loss(3, 0.0, start_s=5.0), pwm=idle)
    assert fdi.events == [] and fdi.current.estimate == [None] * 8


def test_telemetry_that_never_tracks_the_command_raises_nothing() -> None:
    """ArduPilot SITL: every ESC reports 0.8 A whatever the command (fixtures README)."""
    fdi = esc_flight(lambda t: [1.0] * 8, current=lambda t: [0.8] * 8)
    assert fdi.events == [] and not any(fdi.current.live)


def test_nan_samples_are_ignored_and_counted() -> None:
    fdi = MotorFdi(X8, CONFIG)
    pwm = hover_pwm()
    events = fdi.step([MotorPwmSample(0.0, 0, (math.nan,) + pwm[1:]),
                       EscSample(0.1, 0, 0.0, math.nan, 15.0, 30.0),
                       ImuSample(0.1, 0, (0.0, math.nan, -9.8), (0.0, 0.0, 0.0)),
                       ImuSample(math.nan, 0, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0))])
    assert events == [] and fdi.ignored == {"pwm": 1, "esc": 1, "imu": 2}
    assert fdi.current.estimate == [None] * 8


def test_wrong_motor_count_is_an_error() -> None:
    with pytest.raises(ValueError, match="4 motor commands for 8 motors"):
        MotorFdi(X8, CONFIG).step([MotorPwmSample(0.0, 0, (1500.0,) * 4)])


# --- model-based detector ---------------------------------------------------------------------
def dead_motor_hover(motor: int, model_scale: float = 1.0) -> tuple[tuple[float, ...], float]:
    """Commands of a hover with ``motor`` (1-based) dead, as the autopilot's integrators leave
    them: the others balance the weight with zero torque, the dead one's command is high. Also
    the total thrust the vehicle really gets (N). The companion's rotor map gives
    ``model_scale`` times the true thrust of each command."""
    b = X8.effectiveness_matrix()
    alive = [i for i in range(8) if i != motor - 1]
    thrust = np.zeros(8)
    thrust[alive] = np.linalg.pinv(b[:, alive]) @ np.array([X8.weight_n, 0.0, 0.0, 0.0])
    commands = thrust.copy()
    commands[motor - 1] = 0.8 * X8.rotor.f_max_n
    return (tuple(X8.rotor.pwm_for_thrust(f * model_scale) for f in commands),
            float(b[0] @ thrust))


def imu_flight(phases, seed: int = 0, noise: float = 0.02) -> MotorFdi:
    """IMU1 at 50 Hz (gyro noise ``noise`` rad/s, accel 0.05 m/s²), PWM at 25 Hz; ``phases`` is
    a list of (duration s, pwm, true total thrust N)."""
    fdi = MotorFdi(X8, CONFIG)
    rng = np.random.default_rng(seed)
    t = 0.0
    for duration, pwm, thrust in phases:
        for k in range(round(duration * 50)):
            accel = (0.0, 0.0, -thrust / X8.mass_kg) + rng.normal(0.0, 0.05, 3)
            gyro = rng.normal(0.0, noise, 3)
            samples = [MotorPwmSample(t, 0, pwm)] if k % 2 == 0 else []
            fdi.step(samples + [ImuSample(t, 0, tuple(accel), tuple(gyro))])
            t += 0.02
    return fdi


@pytest.mark.parametrize("motor", range(1, 9))
def test_the_motor_whose_torque_is_missing_is_isolated(motor: int) -> None:
    pwm, thrust = dead_motor_hover(motor)
    fdi = imu_flight([(10.0, hover_pwm(), X8.weight_n), (3.0, pwm, thrust)])
    assert [(e.motor, e.kind, e.detector) for e in fdi.events] == [(motor, "failed", "model")]
    assert fdi.events[0].t - 10.0 < 0.9          # measured 0.68 s (filters + 0.2 s)


def test_opposite_motor_is_the_diagonal_one_of_the_other_spin() -> None:
    weights = 1.0 / np.square(CONFIG.model.sigma)
    assert [m + 1 for m in opposite_motors(X8.effectiveness_matrix(), weights)] == [
        6, 5, 8, 7, 2, 1, 4, 3]


def test_a_residual_without_the_command_divergence_raises_nothing() -> None:
    """Motor 8's torque missing while every command is the hover one (a disturbance or a model
    error, not a dead motor: its command did not climb): the residual fits motor 8, nothing
    is raised. The vehicle's rates follow I·ω̇ = −τ₈ − ω×(I·ω) (Euler at 50 Hz)."""
    pwm = hover_pwm()
    tau8 = X8.effectiveness_matrix()[1:, 7] * X8.rotor.thrust_n(pwm[7])
    inertia = np.asarray(X8.inertia_kg_m2)
    fdi = MotorFdi(X8, CONFIG)
    omega = np.zeros(3)
    for k in range(600):                       # 10 s of hover, then 2 s of disturbance
        t = k * 0.02
        fdi.step([MotorPwmSample(t, 0, pwm),
                  ImuSample(t, 0, (0.0, 0.0, -9.80665), tuple(omega.tolist()))])
        if t >= 10.0:
            omega = omega + 0.02 * (-tau8 - np.cross(omega, inertia * omega)) / inertia
    assert fdi.model.candidate is not None and fdi.model.candidate[0] == 7
    assert fdi.events == []


def test_hover_noise_and_ground_idle_raise_nothing() -> None:
    idle = hover_pwm(scale=0.05)
    fdi = imu_flight([(5.0, idle, 0.0), (60.0, hover_pwm(), X8.weight_n)], seed=2, noise=0.05)
    assert fdi.events == [] and fdi.model.thrust_scale == pytest.approx(1.0, abs=0.02)


def test_thrust_scale_absorbs_a_wrong_rotor_map() -> None:
    """The vehicle makes 25 % more thrust than the companion's model (ArduPilot SITL's
    octa-quad against the Modulo-X8 model): k learns 1.25, a dead motor is still found."""
    pwm, thrust = dead_motor_hover(4, model_scale=0.8)
    fdi = imu_flight([(15.0, hover_pwm(scale=0.8), X8.weight_n), (3.0, pwm, thrust)])
    assert [(e.motor, e.kind) for e in fdi.events] == [(4, "failed")]
    assert fdi.model.thrust_scale == pytest.approx(1.25, abs=0.03)


# --- events, config, response ------------------------------------------------------------------
def test_event_has_the_summary_shape() -> None:
    fdi = esc_flight(motor_loss(6, 0.0))
    event = fdi.events[0].event().to_dict()
    assert {k: event[k] for k in ("kind", "branch", "fault", "sensor", "motor", "servo", "state",
                                  "detector")} == {
        "kind": "motor_failure", "branch": None, "fault": "motor", "sensor": "motor6",
        "motor": 6, "servo": 8, "state": "failed", "detector": "current"}
    assert isinstance(event["t"], float) and isinstance(event["detail"], str)


def test_current_model_matches_the_simulated_escs() -> None:
    esc = load_sensor_config(default_sensor_config_path()).esc
    assert (CONFIG.current.idle_current_a, CONFIG.current.max_current_a) == (
        esc.idle_current_a, esc.max_current_a)
    assert CONFIG.current.expected_time_constant_s == esc.current_time_constant_s


@pytest.mark.parametrize(("old", "new", "key"), [
    ("partial_max_effectiveness = 0.75", "partial_max_effectiveness = 0.1",
     "decision.partial_max_effectiveness"),
    ("min_fit = 0.8", "min_fit = 1.5", "model.min_fit"),
    ("fast_persist_s = 0.06", "fast_persist_s = -0.1", "model.fast_persist_s"),
    ('action = "land"', 'action = "land"\nmode = "RTL"', "response.mode"),
    ('action = "land"', 'action = "mode"', "response.mode"),
    ('action = "land"', 'action = "hover"', "response.action"),
    ("live_s = 1.0", "live_s = 1.0\nlive_secs = 2.0", "current.live_secs"),
])
def test_config_errors_name_the_file_and_key(tmp_path, old: str, new: str, key: str) -> None:
    text = (config_dir() / "fdi" / "motor.toml").read_text()
    assert old in text
    path = tmp_path / "motor.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_motor_fdi_config(path)
    assert err.value.key == key and err.value.source == str(path)


def policy(vehicle=X8, **changes) -> ResponsePolicy:
    return ResponsePolicy(vehicle, replace(CONFIG.response, **changes), CONFIG.decision)


def without(*motors: int, n: int = 8) -> list[float]:
    return [0.0 if i + 1 in motors else 1.0 for i in range(n)]


def test_policy_reports_while_the_x8_is_within_its_tolerance() -> None:
    for failed in [(), (6,), (6, 2), (6, 2, 4)]:
        response = policy().evaluate(without(*failed))
        assert (response.action, response.mode, response.failed_motors) == (
            "report", None, tuple(sorted(failed)))


def test_policy_lands_at_the_fourth_top_motor_and_beyond_the_thrust_margin() -> None:
    fourth = policy().evaluate(without(6, 2, 4, 8))
    assert (fourth.action, fourth.mode) == ("land", "LAND") and "4 motors" in fourth.reason
    assert fourth.thrust_margin == pytest.approx(1.147, abs=0.01)
    infeasible = policy().evaluate(without(1, 2, 3))      # thesis: "no solution"
    assert infeasible.action == "land" and infeasible.thrust_margin < 1.0
    assert "thrust margin" in infeasible.reason
    partial = policy().evaluate([0.3, 0.3, 1, 1, 1, 1, 1, 1])     # no motor failed
    assert partial.failed_motors == () and partial.action == "report"


def test_policy_returns_the_configured_mode_or_only_reports() -> None:
    rtl = policy(action="mode", mode="RTL").evaluate(without(6, 2, 4, 8))
    assert (rtl.action, rtl.mode) == ("mode", "RTL")
    assert policy(action="report", mode=None).evaluate(without(6, 2, 4, 8)).action == "report"


def test_policy_on_a_quad_lands_at_the_first_failure() -> None:
    quad = load_named_vehicle("tarot650")
    assert policy(quad).evaluate(without(n=4)).action == "report"
    response = policy(quad).evaluate(without(3, n=4))
    assert response.action == "land" and response.thrust_margin == 0.0


def test_policy_refuses_bad_effectiveness() -> None:
    with pytest.raises(ValueError, match="finite"):
        policy().evaluate([math.nan] + [1.0] * 7)
    with pytest.raises(ValueError, match="8 finite"):
        policy().evaluate([1.0] * 4)


def test_chattering_commands_on_the_simulator_raise_no_partial_loss() -> None:
    """Regression (measured in ftc_hover with the raised K_scale, STSMC after three failures):
    commands that jump between the motor limits read l ≈ 0.56 on a healthy motor when the
    expected current came from the raw PWM (convex thrust and current in PWM, the rotor lags
    the command). With the motor lag in the expected current the healthy motors read l ≈ 1 and
    a real partial loss (l = 0.5 on motor 2) is still reported with its estimate."""
    from companion.estimation.motor_current_fdi import CurrentDetector
    from companion.faults import Fault
    from sitl.world import World

    world = World(X8, load_sensor_config(default_sensor_config_path()), wind=None, seed=1,
                  faults=(Fault("motor2", "effectiveness", start=6.0, value=(0.5,)),),
                  position_ned=(0.0, 0.0, -50.0), pwm_us=hover_pwm())
    detector = CurrentDetector(X8, CONFIG.current, CONFIG.decision)
    rng = np.random.default_rng(2)
    events = []
    for _ in range(round(10.0 / world.dt)):
        # steady hover for 3 s (the ESCs become trusted), then bang-bang about hover, as the
        # saturated FTC laws command: ±300 µs (0.6 … 4.6 N) per step
        chatter = np.where(rng.random(8) < 0.5, -300.0, 300.0) if world.t >= 3.0 else 0.0
        pwm = tuple(np.asarray(hover_pwm()) + chatter)
        samples = world.step(pwm)
        detector.on_pwm(MotorPwmSample(world.t, 0, pwm))
        events += [e for s in samples if isinstance(s, EscSample)
                   if (e := detector.on_esc(s)) is not None]
    assert [(e.motor, e.kind) for e in events] == [(2, "partial")]
    assert events[0].effectiveness == pytest.approx(0.5, abs=0.1)
    healthy = [l for i, l in enumerate(detector.estimate) if i != 1]
    assert min(healthy) > 0.85, detector.estimate
