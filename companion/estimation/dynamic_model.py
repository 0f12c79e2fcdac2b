"""The dynamic-model branch B3 of the fault-tolerant perception (SPEC §7, thesis §6.4).

This module owns :class:`DynamicModel`: eq 2.24 (``companion.model``: the rotor map PWM →
per-motor thrust / reaction torque / speed, ``Airframe.wrench`` and
``RigidBody.derivative``, NED/FRD, 13 states) driven by the motor PWM commands (µs, the
vehicle's own motor order), predicting ONE step ahead from the voter's previous output.

Each :meth:`DynamicModel.predict` starts from the voted pose ``[x, y, z, φ, θ, ψ]`` (NED m,
ZYX rad) and the model's own velocity (NED m/s) and body rates (FRD rad/s), integrates one RK4
step of ``dt`` and returns the predicted pose. The velocity and rates are the model's own
integration, pulled toward the finite differences of successive voted poses by first-order
filters of time constants ``velocity_tau_s`` and ``rate_tau_s``
(``configs/perception/filters.toml``): pure integration would drift without bound under model
error, pure differences of noisy voted poses would be noise. A velocity given by the caller
(e.g. the mean of the KF velocities) replaces the model's own. The motors' first-order lag
(``VehicleParams.motor_time_constant_s``) is modelled as in the plant; the ground (NED z = 0)
stops a descending model. Each motor's effectiveness ``l_i`` ∈ [0, 1] (1 healthy, 0 failed:
the motor FDI's estimates, :meth:`DynamicModel.set_effectiveness`) scales its thrust and
reaction torque, ``F_i ← l_i·F_i`` (SPEC §6, eq 1.1 / 5.9), and its speed by ``√l_i`` (thrust ∝
ω², as the plant's steady state): an autopilot that drives a dead motor to saturation must not
make the model roll. :meth:`DynamicModel.reset` re-initialises it (DM-mismatch reset to
mean(KF1, KF2), SPEC §7 step 4).

What the model itself says about the IMUs (:meth:`DynamicModel.specific_force`,
:meth:`DynamicModel.angular_acceleration`): the specific force (body FRD, m/s²) and the body
angular acceleration (rad/s²) of the last RK4 step alone — eq 2.24's thrust, drag and torques
of the motor commands, without the pull toward the vote — the motion the accelerometers and
gyros should have seen (the IMU residuals' reference, :mod:`.held_reference`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from companion.estimation.filter_config import DynamicModelConfig
from companion.model.filters import lowpass_gain
from companion.model.frames import (euler_from_quat, quat_from_euler, quat_multiply,
                                    rotate_ned_to_body, wrap_pi)
from companion.model.params import VehicleParams

_ZERO3 = (0.0, 0.0, 0.0)


def _body_rates(q_prev: Sequence[float], q_next: Sequence[float], dt: float) -> tuple[float, float, float]:
    """Body rates (rad/s) that turn ``q_prev`` into ``q_next`` in ``dt``: 2·log(q_prev⁻¹ ⊗ q_next)/dt."""
    w, x, y, z = quat_multiply((q_prev[0], -q_prev[1], -q_prev[2], -q_prev[3]), q_next)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 / dt if s < 1e-12 else 2.0 * math.atan2(s, w) / (s * dt)
    return x * scale, y * scale, z * scale


class DynamicModel:
    """Eq 2.24 driven by motor PWM, one step ahead of the voter's previous output."""

    def __init__(self, vehicle: VehicleParams, config: DynamicModelConfig,
                 pose: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                 pwm_us: Sequence[float] | None = None) -> None:
        """A model at rest at ``pose``; its motors' lagged commands start at ``pwm_us``
        (default: stopped)."""
        self.vehicle = vehicle
        self.config = config
        self._lag_tau = vehicle.motor_time_constant_s
        n = vehicle.n_motors
        self._pwm = [vehicle.rotor.pwm_min_us] * n if pwm_us is None else [float(p) for p in pwm_us]
        if len(self._pwm) != n:
            raise ValueError(f"{vehicle.name} has {n} motors, got {len(self._pwm)} PWM values")
        self._effectiveness = (1.0,) * n
        self.rejected = 0
        self.reset(pose)

    @property
    def effectiveness(self) -> tuple[float, ...]:
        """Per motor (the vehicle's order), the effectiveness l_i the model applies."""
        return self._effectiveness

    def set_effectiveness(self, effectiveness: Sequence[float]) -> None:
        """Apply per-motor effectiveness ``l_i`` ∈ [0, 1] (1 healthy, 0 failed) from the next
        prediction on. ValueError for a wrong count or a value outside [0, 1] (NaN included)."""
        values = tuple(float(v) for v in effectiveness)
        if len(values) != len(self._pwm):
            raise ValueError(f"{self.vehicle.name} has {len(self._pwm)} motors, got "
                             f"{len(values)} effectiveness values")
        if not all(0.0 <= v <= 1.0 for v in values):
            raise ValueError(f"motor effectiveness must be in [0, 1], got {values}")
        self._effectiveness = values

    def reset(self, pose: Sequence[float], velocity_ned: Sequence[float] = _ZERO3,
              rates_body: Sequence[float] = _ZERO3) -> None:
        """Re-initialise at ``pose`` (e.g. mean(KF1, KF2) after a DM mismatch) with the given
        velocity (m/s NED) and body rates (rad/s), zero by default."""
        self._last_voted: np.ndarray | None = None   # no difference until the next voted pose
        self._velocity = [float(v) for v in velocity_ned]
        self._rates = [float(r) for r in rates_body]
        self._pose = np.array(pose, dtype=float)
        self._specific_force = np.array([0.0, 0.0, -self.vehicle.body.gravity_m_s2])
        self._angular_acceleration = np.zeros(3)

    def pose(self) -> np.ndarray:
        """The last predicted pose [x, y, z, φ, θ, ψ] (m, rad)."""
        return self._pose.copy()

    def velocity(self) -> np.ndarray:
        """The model's NED velocity after the last prediction, m/s."""
        return np.array(self._velocity)

    def rates(self) -> np.ndarray:
        """The model's body rates after the last prediction, rad/s."""
        return np.array(self._rates)

    def specific_force(self) -> np.ndarray:
        """Specific force of the last prediction's RK4 step, body FRD, m/s²: R_nbᵀ·(v̇ − g·e_z)
        with v̇ the step's own velocity change over dt (eq 2.24's thrust and drag, no wind:
        the model does not know it); [0, 0, −g] before the first step and on the ground."""
        return self._specific_force.copy()

    def angular_acceleration(self) -> np.ndarray:
        """Body angular acceleration of the last prediction's RK4 step, FRD, rad/s²: the step's
        own rate change over dt (eq 2.24's motor torques), without the pull toward the vote."""
        return self._angular_acceleration.copy()

    def predict(self, voted_pose: Sequence[float], pwm_us: Sequence[float], dt: float,
                voted_velocity: Sequence[float] | None = None) -> np.ndarray:
        """The pose one step of ``dt`` (s) after ``voted_pose`` under motor commands ``pwm_us``.

        Non-finite inputs or ``dt ≤ 0`` are rejected (counted in :attr:`rejected`): the
        previous prediction is returned unchanged.
        """
        pose = np.asarray(voted_pose, dtype=float)
        finite_velocity = voted_velocity is None or all(math.isfinite(v) for v in voted_velocity)
        if not (dt > 0.0 and math.isfinite(dt) and np.isfinite(pose).all() and finite_velocity
                and all(math.isfinite(p) for p in pwm_us) and len(pwm_us) == len(self._pwm)):
            self.rejected += 1
            return self._pose.copy()
        q0 = quat_from_euler(pose[3], pose[4], pose[5])
        self._track_voted(pose, q0, dt, voted_velocity)
        wrench, omega_r = self._wrench(pwm_us, dt)
        s0 = [*pose[:3], *self._velocity, *q0, *self._rates]
        s = self.vehicle.body.rk4_step(s0, dt, wrench, _ZERO3, _ZERO3, omega_r)
        g = self.vehicle.body.gravity_m_s2
        if s[2] >= 0.0 and s[5] >= 0.0:   # on the ground: stopped (as the plant), held by it
            s[2], s[3], s[4], s[5] = 0.0, 0.0, 0.0, 0.0
            self._specific_force = np.array([0.0, 0.0, -g])
        else:
            accel = [(b - a) / dt for a, b in zip(s0[3:6], s[3:6])]
            self._specific_force = np.asarray(rotate_ned_to_body(
                s[6:10], (accel[0], accel[1], accel[2] - g)), dtype=float)
        self._angular_acceleration = np.array([(b - a) / dt for a, b in zip(s0[10:13], s[10:13])])
        self._velocity = s[3:6]
        self._rates = s[10:13]
        self._pose = np.array([s[0], s[1], s[2], *euler_from_quat(s[6:10])])
        return self._pose.copy()

    def _track_voted(self, pose: np.ndarray, q: Sequence[float], dt: float,
                     voted_velocity: Sequence[float] | None) -> None:
        """Pull the own velocity and rates toward the differences of the voted poses (from the
        second voted pose after a reset on); a given velocity replaces the own."""
        last = self._last_voted
        self._last_voted = pose.copy()
        if voted_velocity is not None:
            self._velocity = [float(v) for v in voted_velocity]
        if last is None:
            return
        if voted_velocity is None:
            k = lowpass_gain(dt, self.config.velocity_tau_s)
            self._velocity = [v + k * ((p - pl) / dt - v)
                              for v, p, pl in zip(self._velocity, pose[:3], last[:3])]
        q_last = quat_from_euler(last[3], last[4], last[5])
        k = lowpass_gain(dt, self.config.rate_tau_s)
        self._rates = [w + k * (d - w) for w, d in zip(self._rates, _body_rates(q_last, q, dt))]

    def _wrench(self, pwm_us: Sequence[float], dt: float) -> tuple[tuple[float, float, float, float], float]:
        """Rotor wrench [T, τx, τy, τz] and Ω_r of the lagged commands (clamped to the rotor's
        range), each motor's outputs scaled by its effectiveness (eq 1.1)."""
        rotor = self.vehicle.rotor
        lo, hi = rotor.pwm_min_us, rotor.pwm_max_us
        gain = 1.0 if self._lag_tau == 0.0 else 1.0 - math.exp(-dt / self._lag_tau)
        thrusts, torques, speeds = [], [], []
        for i, (cmd, l_i) in enumerate(zip(pwm_us, self._effectiveness)):
            self._pwm[i] += gain * (min(hi, max(lo, cmd)) - self._pwm[i])
            f, tau, omega = rotor.outputs(self._pwm[i])
            thrusts.append(l_i * f)            # eq 1.1: F_i ← l_i·F_i
            torques.append(l_i * tau)
            speeds.append(math.sqrt(l_i) * omega)
        airframe = self.vehicle.airframe
        return airframe.wrench(thrusts, torques), airframe.residual_rotor_speed(speeds)


def pose_error(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """a − b for poses, angles wrapped to (−π, π]."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[3:] = [wrap_pi(float(v)) for v in d[3:]]
    return d
