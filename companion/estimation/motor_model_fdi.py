"""Model-based motor FDI: the wrench the commands should produce against the vehicle's motion.

This module owns :class:`ModelDetector`, the motor detector for when ESC telemetry is absent
or carries nothing (real ArduPilot SITL, many real ESCs). From SERVO_OUTPUT_RAW and one IMU:

* commanded wrench ``u_cmd = B·(l̂ ⊙ f(PWM))`` (N, N·m, FRD; eq 3.77–3.78, B linearised about
  hover, :meth:`VehicleParams.effectiveness_matrix`): ``f`` the rotor map's thrust of each
  command, ``l̂`` the effectiveness already declared (1 for healthy motors), low-passed over
  the derivative's time constant plus ``command_lag_s`` (motor and telemetry lag);
* measured wrench ``u_meas = [−m·a_z, I·ω̇ + ω×(I·ω)]`` (SPEC §2 rigid body; the rotors'
  gyroscopic term is neglected, as SPEC §2 allows): the accelerometer's specific force gives
  the thrust directly, ``ω̇`` is the dirty derivative ``s/(τs+1)`` of the gyro;
* thrust scale ``k`` = measured / commanded thrust, learnt (first-order, clamped) while airborne
  with no motor suspect — it absorbs a mismatch between the companion's rotor map and mass and
  the vehicle's (as ArduPilot's MOT_THST_HOVER learning does);
* residual ``r = LP(k·u_cmd − u_meas)``: a motor j that lost ``δ_j = 1 − l_j`` of its thrust
  leaves ``r ≈ a_j·δ_j`` with ``a_j = k·B_j·l̂_j·f_j`` (in steady state too: the autopilot's
  integrators raise the dead motor's command, and the torque that command should produce is
  missing). With weights ``W = diag(1/σ²)``, least squares per motor gives
  ``δ_j = a_jᵀWr / a_jᵀWa_j`` and the fit ``ρ_j = (a_jᵀWr)² / (a_jᵀWa_j · rᵀWr)`` (cos² of
  the angle between ``r`` and ``a_j``); the candidate is the motor of best fit with
  ``δ_j > 0``.

The candidate counts only when ``ρ_j ≥ min_fit``, ``√(rᵀWr) ≥ min_significance`` and the
command-divergence signature holds on the commands' change since the baseline,
``d = PWM − PWM_base``: ``d_j`` is above the median of ``d`` and ``d`` of the motor opposite it
(the most anti-parallel torque column: on the X8 the other level of the diagonal arm) below
it, each by ``divergence_us``. The baseline ``PWM_base`` is the commands low-passed (time
constant ``baseline_time_constant_s``) while the residual is not significant, i.e. the
commands under which the model explained the motion, frozen while it does not; it is taken
anew after each identified failure. A change, not a level: after a failure the autopilot's
mixer keeps driving some healthy motors far above the median, and the next motor to fail
may stay at the median (real ArduPilot SITL, ``configs/fdi/motor.toml``), so a level test
both names healthy motors and misses the next failure. Its estimate ``l̂_j·(1 − δ_j)`` then goes to the
:class:`~companion.estimation.motor_fault.MotorClassifier`; every other motor is cleared.

**Complete-loss path** (issue 15): a second residual of the same model with short filters
(``fast_derivative_time_constant_s``, ``fast_command_lag_s``, ``fast_residual_time_constant_s``;
its columns are the commands' through the same lag, the ones the filtered command contains)
names motor j failed at once (:meth:`MotorClassifier.declare_failed`) when, continuously for
``fast_persist_s``, it is significant (``fast_min_significance``), fits j (``fast_min_fit``)
with an estimate at or below the failed level and the divergence signature holds: a dead
motor is a large, fast residual, and the slow path's filters, not the evidence, take most of
its ≈ 0.8 s (``configs/fdi/motor.toml``). A partial loss stays above the failed level and is
left to the slow path.

Nothing is judged until the mean throttle has stayed ≥ ``min_throttle`` for
``airborne_settle_s`` (take-off, ground contact) and a baseline exists, and an IMU gap longer
than ``max_gap_s`` restarts the filters.
"""

from __future__ import annotations

import numpy as np

from companion.estimation.motor_fault import MotorClassifier, MotorFaultEvent
from companion.estimation.motor_fdi_config import DecisionConfig, ModelConfig
from companion.model.filters import LowPass
from companion.model.params import VehicleParams
from companion.samples import ImuSample, MotorPwmSample


def opposite_motors(b: np.ndarray, weights: np.ndarray) -> tuple[int, ...]:
    """For each motor, the motor whose torque column (rows 1–3 of ``b``, weighted) is the most
    anti-parallel to its own (on the X8: the diagonal arm's motor of the other spin)."""
    cols = b[1:] * np.sqrt(weights[1:])[:, None]
    unit = cols / np.linalg.norm(cols, axis=0)
    cosine = unit.T @ unit
    return tuple(int(np.argmin(row)) for row in cosine)


class _ResidualChain:
    """One residual of the detector with its own filters (module docstring): the gyro's dirty
    derivative (``derivative_s``), the commands' lag (``derivative_s + command_lag_s``, on each
    motor's thrust f_j, N) and the residual's low-pass (``residual_s``)."""

    def __init__(self, derivative_s: float, command_lag_s: float, residual_s: float,
                 mass_kg: float, inertia_kg_m2: np.ndarray) -> None:
        self._times = (derivative_s, derivative_s + command_lag_s, residual_s)
        self._mass, self._inertia = mass_kg, inertia_kg_m2
        self.reset()

    def reset(self) -> None:
        derivative_s, lag_s, residual_s = self._times
        self._gyro = LowPass(derivative_s)
        self._thrust = LowPass(lag_s)
        self._residual = LowPass(residual_s)

    def update(self, sample: ImuSample, b_declared: np.ndarray,
               thrust: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured wrench (N, N·m, FRD) at ``sample`` and the commanded columns through
        the lag, ``B_j·l̂_j·LP(f_j)`` (a_j / k) for ``b_declared`` = B·diag(l̂)."""
        return self._measured(sample), b_declared * self._thrust.update(sample.t, thrust)

    def filter(self, t: float, raw: np.ndarray) -> np.ndarray:
        """The residual's low-pass of ``raw`` = k·u_cmd − u_meas at ``t`` (s)."""
        return self._residual.update(t, raw)

    def _measured(self, sample: ImuSample) -> np.ndarray:
        """[−m·a_z, I·ω̇ + ω×(I·ω)] with ω̇ the gyro's dirty derivative s/(τs+1)."""
        gyro = np.asarray(sample.gyro, dtype=float)
        previous = self._gyro.value
        omega = self._gyro.update(sample.t, gyro)
        # backward-Euler s/(τs+1): (ω − ω_f,new)/τ; zero on the first sample
        omega_dot = np.zeros(3) if previous is None else (gyro - omega) / self._times[0]
        torque = self._inertia * omega_dot + np.cross(omega, self._inertia * omega)
        return np.concatenate(([-self._mass * sample.accel[2]], torque))


class ModelDetector:
    """Model-based motor FDI of one vehicle (see the module docstring)."""

    def __init__(self, vehicle: VehicleParams, config: ModelConfig,
                 decision: DecisionConfig) -> None:
        self._config = config
        self._rotor = vehicle.rotor
        inertia = np.asarray(vehicle.inertia_kg_m2)
        self._slow = _ResidualChain(config.derivative_time_constant_s, config.command_lag_s,
                                    config.residual_time_constant_s, vehicle.mass_kg, inertia)
        self._fast = _ResidualChain(config.fast_derivative_time_constant_s,
                                    config.fast_command_lag_s,
                                    config.fast_residual_time_constant_s, vehicle.mass_kg,
                                    inertia)
        self._b = vehicle.effectiveness_matrix()
        self._weights = 1.0 / np.square(config.sigma)
        self._opposite = opposite_motors(self._b, self._weights)
        self.classifier = MotorClassifier(decision, vehicle.servo_map, "model")
        self._failed_level = decision.failed_max_effectiveness
        self.thrust_scale = 1.0            # k, measured / commanded thrust
        self.residual = np.zeros(4)        # r, [N, N·m, N·m, N·m]
        self.fast_residual = np.zeros(4)   # r of the complete-loss path, same units
        # (motor, l_j, ρ_j) of a significant residual that a motor fits; k is not learnt then
        self.candidate: tuple[int, float, float] | None = None
        # (motor, since when, s) the complete-loss path's candidate has held
        self._fast_since: tuple[int, float] | None = None
        self._thrust = np.zeros(vehicle.n_motors)   # f(PWM) of the latest command, N
        self._pwm: np.ndarray | None = None
        self._airborne_since: float | None = None
        self._t: float | None = None
        # k's filter starts at each flight's first airborne ratio, then follows slowly
        self._scale = LowPass(config.thrust_scale_time_constant_s)
        # PWM_base (µs): the commands while the residual is not significant
        self._baseline = LowPass(config.baseline_time_constant_s)

    def _reset_filters(self) -> None:
        self._slow.reset()
        self._fast.reset()
        self._fast_since = None

    def on_pwm(self, sample: MotorPwmSample) -> None:
        """Hold the new command (µs) and its thrust (N) until the next one."""
        self._pwm = np.asarray(sample.pwm_us, dtype=float)
        self._thrust = np.array([self._rotor.thrust_n(p) for p in sample.pwm_us])
        span = self._rotor.pwm_max_us - self._rotor.pwm_min_us
        throttle = float(np.mean(np.clip((self._pwm - self._rotor.pwm_min_us) / span, 0.0, 1.0)))
        if throttle < self._config.min_throttle:
            self._airborne_since = None
            self._scale = LowPass(self._config.thrust_scale_time_constant_s)  # relearn k
            self._baseline = LowPass(self._config.baseline_time_constant_s)
        elif self._airborne_since is None:
            self._airborne_since = sample.t

    def on_imu(self, sample: ImuSample) -> MotorFaultEvent | None:
        """One residual update at the IMU's time; the event it completes, if any."""
        c = self._config
        if sample.instance != c.imu_instance or self._pwm is None:
            return None
        if self._t is not None and not 0.0 < sample.t - self._t <= c.max_gap_s:
            self._reset_filters()
        self._t = sample.t
        b_declared = self._b * np.asarray(self.classifier.effectiveness)
        measured, lagged = self._slow.update(sample, b_declared, self._thrust)
        fast_measured, fast_lagged = self._fast.update(sample, b_declared, self._thrust)
        command = lagged.sum(axis=1)
        airborne = (self._airborne_since is not None
                    and sample.t - self._airborne_since >= c.airborne_settle_s)
        if not airborne:
            self.candidate = None
            self._fast_since = None
            self._clear_all()
            return None
        k = self.thrust_scale
        self.residual = self._slow.filter(sample.t, k * command - measured)
        self.fast_residual = self._fast.filter(sample.t,
                                               k * fast_lagged.sum(axis=1) - fast_measured)
        # the slow path fits the latest commands' columns (a_j = k·B_j·l̂_j·f_j), the fast
        # path the lagged ones its residual is made of
        event = (self._judge_fast(sample.t, k * fast_lagged)
                 or self._judge(sample.t, k * b_declared * self._thrust))
        if event is not None:
            self._reset_filters()   # the filtered residual was made with the old l̂
            # re-baseline: the mixer's new command pattern for the remaining motors
            self._baseline = LowPass(c.baseline_time_constant_s)
            return event
        if self.candidate is None and command[0] > 0.0:
            self._learn_scale(sample.t, measured[0] / command[0])
        if not self._significant():
            self._baseline.update(sample.t, self._pwm)
        return None

    def _learn_scale(self, t: float, ratio: float) -> None:
        """Follow k towards measured/commanded thrust, clamped to ``thrust_scale_range``."""
        low, high = self._config.thrust_scale_range
        self.thrust_scale = float(np.clip(self._scale.update(t, ratio), low, high))
        self._scale.value = self.thrust_scale

    def _significant(self) -> bool:
        """Whether the residual is significant: √(rᵀWr) ≥ ``min_significance``."""
        r = self.residual
        return bool(np.sqrt(r @ (self._weights * r)) >= self._config.min_significance)

    def _fit(self, r: np.ndarray, columns: np.ndarray) -> tuple[float, int, float, float]:
        """Of residual ``r``: its significance √(rᵀWr) (σ units) and the motor ``j`` of best
        fit ρ_j with δ_j > 0, ρ_j and its estimate l̂_j·(1 − δ_j) (module docstring);
        j = −1 when no motor has δ_j > 0."""
        w = self._weights
        energy = float(r @ (w * r))
        projections = (w * r) @ columns                       # a_jᵀWr
        norms = np.einsum("ij,i,ij->j", columns, w, columns)   # a_jᵀWa_j
        usable = (norms > 0.0) & (projections > 0.0)
        if energy <= 0.0 or not usable.any():
            return float(np.sqrt(energy)), -1, 0.0, 1.0
        fit = np.where(usable, projections**2 / np.where(usable, norms, 1.0) / energy, 0.0)
        j = int(np.argmax(fit))
        estimate = self.classifier.effectiveness[j] * (1.0 - projections[j] / norms[j])
        return float(np.sqrt(energy)), j, float(fit[j]), float(estimate)

    def _judge(self, t: float, columns: np.ndarray) -> MotorFaultEvent | None:
        """The slow path: ``min_significance``, ``min_fit``, the divergence signature, then
        the classifier's persistence (module docstring)."""
        c = self._config
        significance, j, fit, estimate = self._fit(self.residual, columns)
        self.candidate = None
        if significance >= c.min_significance and j >= 0:
            if fit >= c.min_fit:
                self.candidate = (j, estimate, fit)
            if self.candidate is not None and self._diverges(j):
                self._clear_all(except_motor=j)
                return self.classifier.update(t, j, estimate)
        self._clear_all()
        return None

    def _judge_fast(self, t: float, lagged: np.ndarray) -> MotorFaultEvent | None:
        """The complete-loss path: the fast residual significant (``fast_min_significance``),
        fitting one motor (``fast_min_fit``) with an estimate at or below the failed level and
        the divergence signature, continuously for ``fast_persist_s``: that motor failed."""
        c = self._config
        significance, j, fit, estimate = self._fit(self.fast_residual, lagged)
        held = (significance >= c.fast_min_significance and j >= 0 and fit >= c.fast_min_fit
                and estimate <= self._failed_level and self._diverges(j))
        if not held:
            self._fast_since = None
            return None
        if self._fast_since is None or self._fast_since[0] != j:
            self._fast_since = (j, t)
        if t - self._fast_since[1] < c.fast_persist_s:
            return None
        self._fast_since = None
        self._clear_all(except_motor=j)
        return self.classifier.declare_failed(t, j, estimate)

    def _diverges(self, j: int) -> bool:
        """The command-divergence signature of motor ``j`` on the commands' change since the
        baseline (see the module docstring); False before a baseline exists."""
        assert self._pwm is not None
        if self._baseline.value is None:
            return False
        change = self._pwm - self._baseline.value
        median = float(np.median(change))
        margin = self._config.divergence_us
        return (change[j] - median >= margin
                and median - change[self._opposite[j]] >= margin)

    def _clear_all(self, except_motor: int | None = None) -> None:
        for i in range(len(self._thrust)):
            if i != except_motor:
                self.classifier.clear(i)
