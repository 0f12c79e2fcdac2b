"""The model-based motor detector's complete-loss path (issue 15, ``configs/fdi/motor.toml``
``fast_*``): a dead motor is named within a few tenths of a second, a partial loss is left to
the slow path, and fault-free flight — synthetic manoeuvres and real ArduPilot SITL logs —
names nothing. Synthetic flights: the Modulo-X8 of :mod:`test_motor_fdi_rebaseline` (IMU1 at
50 Hz, PWM at 25 Hz, seeded noise); real ones: the octa-quad and quad recordings of
tests/fixtures (failure instants = their SIM_ENGINE_FAIL echoes, log time)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.estimation.motor_fdi import MotorFdi
from companion.link import ArduPilotLink
from companion.link.tlog import TlogReplay
from companion.model.params import load_named_vehicle
from companion.samples import ImuSample, MotorPwmSample
from tests import FIXTURES
from tests.unit.test_motor_fdi_rebaseline import B, CONFIG, INERTIA, X8, fly, mixer_hover

#: the detector with its complete-loss path off (a significance no residual reaches): the
#: slow path alone, as before issue 15's fast path
SLOW_ONLY = replace(CONFIG, model=replace(CONFIG.model, fast_min_significance=math.inf))
#: commands of the autopilot's reaction to a failure: first-order towards the new mix (s)
REACTION_S = 0.1


def failure_flight(motor: int, config=CONFIG, remaining: float = 0.0) -> MotorFdi:
    """10 s of hover, then ``motor`` (1-based) keeps ``remaining`` of its thrust from t = 10 s;
    the commands move to the mixer's new hover (:func:`mixer_hover`) with time constant
    REACTION_S (the autopilot's loops reacting), in 0.04 s steps, then hold 3 s."""
    hover, _ = mixer_hover()
    lost, _ = mixer_hover(motor, remaining=remaining)
    hover_pwm, lost_pwm = np.asarray(hover), np.asarray(lost)
    working = np.ones(8)
    working[motor - 1] = remaining
    phases = [(10.0, hover, np.array([X8.rotor.thrust_n(p) for p in hover]))]
    for k in range(25):                                        # 1 s of reaction
        pwm = lost_pwm + (hover_pwm - lost_pwm) * math.exp(-(k + 0.5) * 0.04 / REACTION_S)
        phases.append((0.04, tuple(pwm), working * [X8.rotor.thrust_n(p) for p in pwm]))
    phases.append((3.0, lost, working * [X8.rotor.thrust_n(p) for p in lost]))
    return fly(phases, config=config)


@pytest.mark.parametrize("motor", range(1, 9))
def test_a_complete_loss_is_named_within_0_3_s(motor: int) -> None:
    """Pass: exactly one event, ``failed`` by the model detector, naming ``motor``, at most
    0.3 s after its loss (measured 0.18–0.20 s); the slow path alone (the detector before
    issue 15) takes more than 0.5 s in the same flight (measured 0.76 s)."""
    fdi = failure_flight(motor)
    assert [(e.motor, e.kind, e.detector) for e in fdi.events] == [(motor, "failed", "model")]
    assert 10.0 < fdi.events[0].t <= 10.3, fdi.events
    slow = failure_flight(motor, SLOW_ONLY)
    assert [(e.motor, e.kind) for e in slow.events] == [(motor, "failed")]
    assert slow.events[0].t - 10.0 > 0.5, slow.events


@pytest.mark.parametrize("motor", [2, 5])
def test_a_partial_loss_is_left_to_the_slow_path(motor: int) -> None:
    """A motor keeping half its thrust (l = 0.5): its residual is half a dead motor's, its
    estimate stays near 0.5, above the failed level the complete-loss path needs. Pass: one
    event, ``partial`` with 0.3 ≤ l ≤ 0.7, after the partial persistence (≥ 1 s); never
    ``failed`` (measured: partial, l = 0.50–0.51, 1.28 s; the fast path without its estimate
    bar names it failed after 0.22–0.26 s)."""
    fdi = failure_flight(motor, remaining=0.5)
    assert [(e.motor, e.kind) for e in fdi.events] == [(motor, "partial")], fdi.events
    assert 0.3 <= fdi.events[0].effectiveness <= 0.7
    assert fdi.events[0].t - 10.0 >= CONFIG.decision.partial_persist_s


def test_fault_free_manoeuvres_name_nothing() -> None:
    """60 s of manoeuvring on healthy motors: every 0.4 s a new random wrench demand (thrust
    0.7–1.3 × weight, roll and pitch torque ±0.5 N·m, yaw ±0.05 N·m; seeded), mixed by B⁺ and
    clipped to the motors' range; the motors follow their commands with the 0.02 s spin-up lag
    (SPEC §2) and the PWM telemetry reports them at 25 Hz. Pass: no motor event."""
    rng = np.random.default_rng(7)
    mix = np.linalg.pinv(B)
    fdi = MotorFdi(X8, CONFIG)
    omega = np.zeros(3)
    thrust = np.full(8, X8.weight_n / 8)
    commands = thrust.copy()
    for k in range(3000):
        t = k * 0.02
        if k % 20 == 0 and t >= 5.0:
            demand = [X8.weight_n * rng.uniform(0.7, 1.3), *rng.uniform(-0.5, 0.5, 2),
                      rng.uniform(-0.05, 0.05)]
            commands = np.clip(mix @ demand, 0.0, X8.rotor.f_max_n)
        elif t < 5.0:
            commands = mix @ [X8.weight_n, 0.0, 0.0, 0.0]
        pwm = tuple(X8.rotor.pwm_for_thrust(f) for f in commands)
        thrust = thrust + (1.0 - math.exp(-0.02 / 0.02)) * (commands - thrust)
        wrench = B @ thrust
        accel = np.array([0.0, 0.0, -wrench[0] / X8.mass_kg]) + rng.normal(0.0, 0.05, 3)
        gyro = omega + rng.normal(0.0, 0.02, 3)
        samples = [MotorPwmSample(t, 0, pwm)] if k % 2 == 0 else []
        fdi.step(samples + [ImuSample(t, 0, tuple(accel), tuple(gyro))])
        omega = omega + 0.02 * (wrench[1:] - np.cross(omega, INERTIA * omega)) / INERTIA
    assert fdi.events == [], fdi.events


# --- real ArduPilot SITL recordings ------------------------------------------------------------
def replay_fdi(log: Path, vehicle_name: str, config=CONFIG) -> tuple[MotorFdi, list, float]:
    """Motor FDI over ``log`` through the live link path; the (log time s, SERVO n) of each
    output newly failed in a SIM_ENGINE_FAIL echo, and the log − autopilot clock offset (s)."""
    vehicle = load_named_vehicle(vehicle_name)
    source = TlogReplay(log)
    link = ArduPilotLink(source, servo_map=vehicle.servo_map)
    fdi = MotorFdi(vehicle, config)
    offset = 0.0
    while (t := source.advance()) is not None:
        samples = link.poll(t)
        if samples:
            offset = t - max(s.t for s in samples)
        fdi.step(samples)
    source.close()
    failures, mask = [], 0
    for echo in sorted((p for p in source.params if p.name == "SIM_ENGINE_FAIL"),
                       key=lambda p: p.t):
        new = int(echo.value) & ~mask
        failures += [(echo.t, bit + 1) for bit in range(32) if new >> bit & 1]
        mask = int(echo.value)
    return fdi, failures, offset


@pytest.mark.parametrize(("log", "servos"), [("ardupilot_octaquad_motor_fail", [5]),
                                             ("ardupilot_octaquad_layer_fail", [5, 6, 7, 8])])
def test_octaquad_sitl_failures_are_named_within_0_35_s(log: str, servos: list[int]) -> None:
    """Real octa-quad SITL, SIM_ENGINE_MUL 0: each failed SERVO named ``failed`` (our motor by
    the Modulo-X8 servo map), in order, at most 0.35 s after its echo (measured 0.27 s; 0.19,
    0.21, 0.27, 0.18 s), nothing else named; the slow path alone: 0.75–0.81 s each."""
    x8 = load_named_vehicle("modulo_x8")
    for config, low, high in ((CONFIG, 0.0, 0.35), (SLOW_ONLY, 0.7, 1.2)):
        fdi, failures, offset = replay_fdi(FIXTURES / f"{log}.tlog", "modulo_x8", config)
        assert [s for _, s in failures] == servos
        assert [(e.motor, e.kind) for e in fdi.events] == [
            (x8.servo_map.channels.index(s) + 1, "failed") for s in servos], fdi.events
        latencies = [e.t + offset - t for e, (t, _) in zip(fdi.events, failures)]
        assert all(low < d <= high for d in latencies), (config.model, latencies)


@pytest.mark.parametrize("log", ["ardupilot_quad_dual_sensors_upath", "ardupilot_quad_wind",
                                 "ardupilot_quad_gps1_glitch"])
def test_fault_free_quad_sitl_logs_name_nothing(log: str) -> None:
    """Real ArduPilot SITL quad flights without a motor fault, with the companion's model of
    that quad (``ardupilot_sitl_quad``): its residual reaches 42 σ (the model and ArduPilot's
    quad differ) but never fits one motor with a loss. Pass: no motor event."""
    fdi, failures, _ = replay_fdi(FIXTURES / f"{log}.tlog", "ardupilot_sitl_quad")
    assert failures == [] and fdi.events == []
