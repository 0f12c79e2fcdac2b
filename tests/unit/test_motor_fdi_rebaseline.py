"""The model-based motor detector after identified failures (synthetic Modulo-X8 hover, IMU1 at
50 Hz, PWM at 25 Hz, seeded noise): it judges the commands' change since its baseline, taken
anew after each identification, so the healthy motors the autopilot's mixer then drives harder
stay unnamed while the next failure is still found."""

from __future__ import annotations

import numpy as np

from companion.estimation.motor_fdi import MotorFdi
from companion.estimation.motor_fdi_config import load_named_motor_fdi_config
from companion.model.params import load_named_vehicle
from companion.samples import ImuSample, MotorPwmSample

X8 = load_named_vehicle("modulo_x8")
B = X8.effectiveness_matrix()
CONFIG = load_named_motor_fdi_config()
INERTIA = np.asarray(X8.inertia_kg_m2)


def mixer_hover(*dead: int, remaining: float = 0.0) -> tuple[tuple[float, ...], np.ndarray]:
    """Commands (µs) of a hover with motors ``dead`` (1-based) failed — left with ``remaining``
    of their thrust (effectiveness l, 0: dead) — under a mixer that knows
    nothing of the failure (ArduPilot's OCTAQUAD: f = B⁺·u, the minimum-norm mix of a wrench u,
    B the effectiveness matrix), u raised by the autopilot's integrators until the working
    motors hold the weight with zero torque; and the thrust (N) each motor really gives."""
    working = np.ones(8)
    working[[m - 1 for m in dead]] = remaining
    mix = np.linalg.pinv(B)
    u = np.linalg.solve(B @ np.diag(working) @ mix, [X8.weight_n, 0.0, 0.0, 0.0])
    commands = mix @ u
    assert commands.max() <= X8.rotor.f_max_n, commands     # within the motors' range
    return tuple(X8.rotor.pwm_for_thrust(f) for f in commands), working * commands


def fly(phases, seed: int = 0, config=CONFIG) -> MotorFdi:
    """``phases``: (duration s, commands µs, true thrust per motor N). The vehicle's rates follow
    I·ω̇ = τ − ω×(I·ω) with τ the true thrusts' torque (Euler at 50 Hz); IMU noise 0.05 m/s²
    and 0.02 rad/s; ``config``: the motor FDI's."""
    fdi = MotorFdi(X8, config)
    rng = np.random.default_rng(seed)
    omega = np.zeros(3)
    t = 0.0
    for duration, pwm, thrust in phases:
        wrench = B @ thrust
        for k in range(round(duration * 50)):
            accel = np.array([0.0, 0.0, -wrench[0] / X8.mass_kg]) + rng.normal(0.0, 0.05, 3)
            gyro = omega + rng.normal(0.0, 0.02, 3)
            samples = [MotorPwmSample(t, 0, pwm)] if k % 2 == 0 else []
            fdi.step(samples + [ImuSample(t, 0, tuple(accel), tuple(gyro))])
            omega = omega + 0.02 * (wrench[1:] - np.cross(omega, INERTIA * omega)) / INERTIA
            t += 0.02
    return fdi


def test_a_healthy_motor_the_mixer_drives_harder_is_not_named() -> None:
    """Motors 8 then 2 fail (8 s apart) and are identified; the mixer then holds healthy motor 1
    at 1933 µs, 136 µs above the median, and its opposite motor 6 137 µs below — the level
    signature of a failure. Motor 1 then gives only half its thrust for 3 s while no command
    changes (a model error or a disturbance: a motor losing thrust makes the autopilot raise
    its command). Pass: exactly the events motor 8 failed, motor 2 failed, each within 1 s of
    its failure; nothing about motor 1 (the level test named it partial, l ≈ 0.5)."""
    hover, thrust = mixer_hover()
    no8, thrust8 = mixer_hover(8)
    no82, thrust82 = mixer_hover(8, 2)
    median = float(np.median(no82))
    assert no82[0] - median > 100.0 and median - no82[5] > 100.0     # the set-up holds
    weak1 = thrust82.copy()
    weak1[0] *= 0.5
    fdi = fly([(10.0, hover, thrust), (8.0, no8, thrust8), (8.0, no82, thrust82),
               (3.0, no82, weak1)])
    assert [(e.motor, e.kind) for e in fdi.events] == [(8, "failed"), (2, "failed")], fdi.events
    assert 10.0 < fdi.events[0].t < 11.0 and 18.0 < fdi.events[1].t < 19.0
    assert fdi.effectiveness[0] == 1.0

