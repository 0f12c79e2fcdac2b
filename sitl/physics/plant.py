"""The simulated vehicle's plant: motors and the 6-DOF rigid body, integrated with RK4.

One :meth:`Plant.step` advances the plant by ``dt`` (≥ 400 Hz in the world):

1. motors — each PWM command is saturated to the rotor's range and passed through the motor's
   first-order lag (exact discretisation ``x += (1 − e^(−dt/τ))·(u − x)``, held over the step);
   a stuck motor keeps its lagged command. A motor of effectiveness l_i (SPEC §6, 0 = complete
   failure) drives its rotor with l_i times the healthy torque τ_h (its current, which the ESC
   reports, is l_i times the healthy one at once, :mod:`sitl.sensors.esc`); the frame feels
   that motor torque, ``l_i·τ_h``. The rotor's speed ω = r·ω_h (ω_h the healthy speed of the
   lagged command) settles at ``r = √l_i``, where the drive equals the propeller's drag
   ``k·ω²`` (``k = τ_h/ω_h²``). It gets there at once when r rises (the ESC drives it) but
   *coasts* when r falls — a failed motor is not braked: ``J_R·ω̇ = l_i·τ_h − k·ω²``, i.e.
   ``ṙ = (τ_h/(J_R·ω_h))·(l_i − r²)`` (J_R the rotor inertia), solved exactly over the step
   (``r ← s·(r + s·T)/(s + r·T)``, ``s = √l_i``, ``T = tanh(a·s·dt)``; ``r/(1 + a·r·dt)`` for
   l_i = 0). The thrust is ``r²·f_h``: after a complete failure at hover the Modulo-X8's
   rotor (J_R = 6e-5 kg·m², ω_h ≈ 311 rad/s) is at half speed, a quarter of its thrust, after
   J_R/(k·ω_h) ≈ 0.55 s, and the thrust and the reported rpm fall together;
2. rigid body — :meth:`companion.model.rigid_body.RigidBody.derivative` (eq 2.24 / 4.1, full
   kinematics, no small angles) integrated by classical RK4, the quaternion renormalised after;
3. ground — flat ground at NED z = 0 (the vehicle's reference point rests there). A vehicle at
   or below the ground moving down stops: it is put back on the ground, level with its yaw
   kept, with zero velocity and rates (like ArduPilot SITL's on-ground handling). It lifts off
   as soon as the thrust exceeds the weight. The specific force is the mean acceleration over
   the step minus gravity, so a vehicle resting on the ground reads ≈ [0, 0, −g].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.model.frames import euler_from_quat, quat_from_euler, rotate_ned_to_body
from companion.model.params import VehicleParams
from sitl.physics.state import MotorTruth, TruthState

_ZERO3 = (0.0, 0.0, 0.0)


class Plant:
    """Motors + rigid body of one vehicle, stepped at a fixed rate."""

    def __init__(
        self,
        vehicle: VehicleParams,
        rate_hz: float,
        position_ned: Sequence[float] = _ZERO3,
        yaw_rad: float = 0.0,
        pwm_us: Sequence[float] | None = None,
    ) -> None:
        if not rate_hz >= 400.0:
            raise ValueError(f"plant rate {rate_hz} Hz is below the 400 Hz minimum (SPEC §1)")
        self.vehicle = vehicle
        self.dt = 1.0 / rate_hz
        self.t = 0.0
        n = vehicle.n_motors
        rotor = vehicle.rotor
        tau = vehicle.motor_time_constant_s
        self._lag_gain = 1.0 if tau == 0.0 else 1.0 - math.exp(-self.dt / tau)
        self._pwm_lo, self._pwm_hi = rotor.pwm_min_us, rotor.pwm_max_us
        initial = [self._pwm_lo] * n if pwm_us is None else [float(p) for p in pwm_us]
        if len(initial) != n:
            raise ValueError(f"{vehicle.name} has {n} motors, got {len(initial)} PWM values")
        self._pwm_cmd = list(initial)
        self._pwm_state = list(initial)
        self._effectiveness = [1.0] * n
        self._spin = [1.0] * n            # r_i = ω_i / ω_h,i (module docstring)
        self._rotor_inertia = vehicle.rotor_inertia_kg_m2
        self._speed = [0.0] * n
        self._healthy_thrust = [0.0] * n
        self._thrust = [0.0] * n
        self._torque = [0.0] * n          # l_i·τ_h: the reaction torque the frame feels, N·m
        qw, qx, qy, qz = quat_from_euler(0.0, 0.0, yaw_rad)
        self.state: list[float] = [*map(float, position_ned), 0.0, 0.0, 0.0, qw, qx, qy, qz,
                                   0.0, 0.0, 0.0]
        self._specific_force = (0.0, 0.0, -vehicle.body.gravity_m_s2)
        self.on_ground = self.state[2] >= 0.0
        if self.on_ground:
            self.state[2] = 0.0
        self._truth: TruthState | None = None     # truth() of the state list it was built from
        self._truth_of: list[float] | None = None

    def step(
        self,
        pwm_us: Sequence[float],
        effectiveness: Sequence[float],
        stuck: Sequence[bool],
        wind_ned: Sequence[float] = _ZERO3,
        force_ned: Sequence[float] = _ZERO3,
    ) -> None:
        """Advance by one step with motor commands ``pwm_us`` (µs, vehicle motor order),
        per-motor effectiveness l_i ∈ [0, 1], stuck flags, the air's NED velocity (m/s) and an
        external NED force (N)."""
        outputs = self.vehicle.rotor.outputs
        isfinite, sqrt = math.isfinite, math.sqrt
        lo, hi, gain = self._pwm_lo, self._pwm_hi, self._lag_gain
        pwm_cmd, pwm_state, spin = self._pwm_cmd, self._pwm_state, self._spin
        thrusts, torques, speeds = self._thrust, self._torque, self._speed
        healthy, effs = self._healthy_thrust, self._effectiveness
        for i, cmd in enumerate(pwm_us):
            if not stuck[i]:
                # saturation to [lo, hi] (min(hi, max(lo, cmd)) as comparisons: the same value)
                if not isfinite(cmd) or cmd < lo:
                    cmd = lo
                elif cmd > hi:
                    cmd = hi
                pwm_cmd[i] = cmd
                pwm_state[i] += gain * (cmd - pwm_state[i])
            l_i = effectiveness[i]
            f, tau, omega = outputs(pwm_state[i])
            r = spin[i]
            s = sqrt(l_i)
            r = s if r <= s else self._coast(r, s, tau, omega)
            spin[i] = r
            healthy[i] = f
            thrusts[i] = r * r * f
            effs[i] = l_i
            speeds[i] = r * omega
            torques[i] = l_i * tau
        airframe = self.vehicle.airframe
        wrench = airframe.wrench(thrusts, torques)
        omega_r = airframe.residual_rotor_speed(speeds)
        self._integrate(wrench, force_ned, wind_ned, omega_r)

    def _coast(self, r: float, s: float, tau_h: float, omega_h: float) -> float:
        """Speed ratio r = ω/ω_h after one step towards s = √l_i from r > s (module docstring)."""
        if omega_h <= 0.0 or self._rotor_inertia <= 0.0:
            return s
        a = tau_h / (self._rotor_inertia * omega_h)      # (k·ω_h/J_R), 1/s
        if s == 0.0:
            return r / (1.0 + a * r * self.dt)
        t = math.tanh(a * s * self.dt)
        return s * (r + s * t) / (s + r * t)

    def _integrate(self, wrench: Sequence[float], force_ned: Sequence[float],
                   wind_ned: Sequence[float], omega_r: float) -> None:
        body = self.vehicle.body
        dt = self.dt
        s0 = self.state
        new = body.rk4_step(s0, dt, wrench, force_ned, wind_ned, omega_r)
        self.on_ground = new[2] >= 0.0 and new[5] >= 0.0
        if self.on_ground:
            self._rest_on_ground(new)
        accel = ((new[3] - s0[3]) / dt, (new[4] - s0[4]) / dt,
                 (new[5] - s0[5]) / dt - body.gravity_m_s2)
        self._specific_force = rotate_ned_to_body(new[6:10], accel)
        self.state = new
        self.t += dt

    @staticmethod
    def _rest_on_ground(s: list[float]) -> None:
        yaw = euler_from_quat(s[6:10])[2]
        s[2] = 0.0
        s[3] = s[4] = s[5] = 0.0
        s[6:10] = quat_from_euler(0.0, 0.0, yaw)
        s[10] = s[11] = s[12] = 0.0

    def truth(self) -> TruthState:
        """Ground truth after the last step (built once per step: every step replaces
        :attr:`state` with a new list)."""
        s = self.state
        if s is self._truth_of:
            return self._truth
        self._truth_of = s
        self._truth = TruthState(       # t, position, velocity, quaternion, rates, force, ground
            self.t, (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]),
            (s[10], s[11], s[12]), self._specific_force, self.on_ground)
        return self._truth

    def motors(self) -> MotorTruth:
        """Per-motor truth after the last step."""
        return MotorTruth(
            pwm_us=tuple(self._pwm_cmd),
            healthy_thrust_n=tuple(self._healthy_thrust),
            thrust_n=tuple(self._thrust),
            effectiveness=tuple(self._effectiveness),
            speed_rad_s=tuple(self._speed),
        )

