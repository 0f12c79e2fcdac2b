"""Observer-based smooth second-order sliding-mode position control of thesis ch4 (§4.3, eq
4.16–4.27), NED, and the ``obs_sta`` position controller.

Per horizontal axis (x shown, y identical; SPEC §5)::

    V_d = ẋ_r + K_p·(x_d − x)          (eq 4.19, sign slip fixed; ẋ_r the reference velocity)
    s   = V − V_d                      (eq 4.18)
    ṡ   = a_T − V̇_d + F/m,   V̇_d = ẍ_r + K_p·(ẋ_r − V)           (eq 4.20)
        = U + b,             U = a_T − V̇_d,  b = F/m              (eq 4.21)

with ``a_T`` the horizontal acceleration the thrust is asked to produce. The smooth law
(eq 4.16 with m = 2, eq 4.24–4.25) cancels the known drift and the observer's estimate::

    a_T = V̇_d − F̂/m − K1·|s|^⅔·sat(s/ε) + ς,   ς̇ = −K2·|s|^⅓·sat(s/ε)

so that once F̂ = F, ``ṡ = −K1|s|^⅔ sign(s) + ς`` (eq 4.27), finite-time stable. The thesis
sets the set-point problem (``ẋ_r = ẍ_r = 0``); feeding the reference velocity and acceleration
forward is our addition for trajectory tracking and vanishes for a set-point. ``a_T`` then
goes through eq 4.26, the NED form of which is :func:`~companion.control.sta.tilt_for_acceleration`.
The altitude keeps the STA law of §3.4.3.

Observer input (beyond the thesis, option ``obs_sta.observer_input``): the thesis (and SPEC
§5) drive the observer with the *commanded* ``U = a_T − V̇_d``. When the set-point limits clip
the tilt the vehicle accelerates less than ``a_T`` and the observer books the difference as
wind. With ``"achieved"`` the observer step waits for :meth:`ObserverStaController.limited`,
which the caller gives the set-point actually sent; ``U`` is then the acceleration that
set-point's tilt and thrust produce (:func:`~companion.control.sta.acceleration_for_tilt`)
minus ``V̇_d``. Measured in lockstep (seed 1): with 5 N already acting when our law takes over
from ArduCopter's climb (``wind_circle_5N`` with a 10 s ramp), "commanded" over-estimates to
6.5 / 9.9 N for 3.5 / 3.5 N true and the circle is lost (control MSE y 95 m², estimate error
2.2 N RMS); "achieved": 5.7 m², 0.32 N. It does not help when the commanded tilt is inside the
limits but arrives late (ArduCopter's attitude loop): the 1–1.8 N estimate spikes at the
corners of ``wind_rectangle`` stay (estimate error 0.51 → 0.50 N RMS). With ``"measured"``
(issue 18) ``U`` is the acceleration the *measured* lean gives at the thrust that holds the
altitude (:func:`~companion.control.sta.hold_acceleration`, as ``ardupilot_ff``'s observer)
minus ``V̇_d``: the autopilot's attitude lag then stays out of the estimate, so the observer
sees only the wind and may be fast (the airframe rule of ``[observer.airframes]``).
"""

from __future__ import annotations

from companion.control.reference import Reference
from companion.control.sta import (
    SlidingAxis, acceleration_for_tilt, collective_thrust, hold_acceleration,
    tilt_for_acceleration,
)
from companion.control.state import NAN_COMMAND, AttitudeThrust, VehicleState, finite_inputs
from companion.control.super_twisting import SuperTwisting
from companion.control.wind_observer import WindObserver


class SmoothAxis:
    """One horizontal axis of eq 4.18–4.25: gain ``kp`` (1/s) of the velocity demand and the
    smooth law ``law`` (a :class:`SuperTwisting` with exponents ⅔ and ⅓)."""

    def __init__(self, kp: float, law: SuperTwisting) -> None:
        self.kp = kp
        self.law = law

    def reset(self) -> None:
        self.law.reset()

    def sliding(self, x: float, v: float, x_d: float, v_r: float) -> float:
        """``s = V − V_d``, ``V_d = ẋ_r + K_p·(x_d − x)`` (m/s)."""
        return v - (v_r + self.kp * (x_d - x))             # eq 4.18–4.19 (sign fixed, SPEC §5)

    def update(self, x: float, v: float, x_d: float, v_r: float, a_r: float,
               wind_accel: float, dt: float) -> tuple[float, float, float]:
        """``(a_T, s, U)``: thrust acceleration (m/s²), sliding variable (m/s) and the known
        input of ``ṡ`` (m/s²) for the observer, given the estimated wind ``F̂/m`` (m/s²)."""
        s = self.sliding(x, v, x_d, v_r)
        dv_d = a_r + self.kp * (v_r - v)                   # V̇_d, the drift of eq 4.20
        u = self.law.update(s, dt) - wind_accel            # eq 4.24–4.25: −z1 − K1… − K2∫…
        return dv_d + u, s, u                              # a_T, s, U = a_T − V̇_d (eq 4.21)


class ObserverStaController:
    """Position controller ``obs_sta``: smooth XY law (:class:`SmoothAxis`) with the wind
    force of :class:`WindObserver` cancelled, STA altitude (eq 3.52–3.53), yaw from the
    reference. :attr:`wind_estimate_n` is the force (N, NED x/y) used at the last update.
    ``observer_input``: where the observer's ``U`` comes from, ``"commanded"`` (thesis),
    ``"achieved"`` (the limited set-point) or ``"measured"`` (the lean; module docstring)."""

    name = "obs_sta"

    def __init__(self, mass_kg: float, x: SmoothAxis, y: SmoothAxis, z: SlidingAxis,
                 observer: WindObserver, observer_input: str = "commanded") -> None:
        self.mass_kg = mass_kg
        self.x = x
        self.y = y
        self.z = z
        self.observer = observer
        self.observer_input = observer_input
        self._wind_n = (0.0, 0.0)
        self._pending: tuple[float, float, float, float, float] | None = None

    @property
    def wind_estimate_n(self) -> tuple[float, float]:
        return self._wind_n

    def reset(self) -> None:
        for part in (self.x, self.y, self.z, self.observer):
            part.reset()
        self._wind_n = (0.0, 0.0)
        self._pending = None

    def prime(self, state: VehicleState, reference: Reference) -> None:
        """Reset, with the observer started at the force the current lean holds,
        ``F̂ = −m·a_hold`` (:func:`~companion.control.sta.hold_acceleration`), at its equilibrium
        for the current sliding variables; ς and the altitude integral stay 0 (the estimate
        carries the trim, eq 4.24 cancels it)."""
        self.reset()
        a_x, a_y = hold_acceleration(state)
        p, v = state.position_ned.tolist(), state.velocity_ned.tolist()
        pd, vd = reference.position_ned.tolist(), reference.velocity_ned.tolist()
        m = self.mass_kg
        self.observer.reset((-m * a_x, -m * a_y), (self.x.sliding(p[0], v[0], pd[0], vd[0]),
                                                   self.y.sliding(p[1], v[1], pd[1], vd[1])))
        self._wind_n = self.observer.force_n

    def update(self, state: VehicleState, reference: Reference, dt: float) -> AttitudeThrust:
        inputs = finite_inputs(state, reference, dt)
        if inputs is None:
            return NAN_COMMAND
        p, v, att, pd, vd, ad = inputs
        m = self.mass_kg
        # The estimate of the previous step is the one available now; the observer is then
        # advanced with this step's s and U (eq 4.15 uses s(k), U(k) to give the state k+1).
        self._wind_n = fx, fy = self.observer.force_n
        a_x, s_x, u_x = self.x.update(p[0], v[0], pd[0], vd[0], ad[0], fx / m, dt)
        a_y, s_y, u_y = self.y.update(p[1], v[1], pd[1], vd[1], ad[1], fy / m, dt)
        if self.observer_input == "achieved":   # V̇_d = a_T − U, kept for the limited set-point
            self._pending = (s_x, s_y, a_x - u_x, a_y - u_y, dt)
        elif self.observer_input == "measured":  # U = a_lean − V̇_d
            lean_x, lean_y = hold_acceleration(state)
            self.observer.update(s_x, s_y, lean_x - (a_x - u_x), lean_y - (a_y - u_y), dt)
        else:
            self.observer.update(s_x, s_y, u_x, u_y, dt)
        a_z = self.z.update(p[2], v[2], pd[2], vd[2], ad[2], dt)
        thrust = collective_thrust(a_z, m, att[0], att[1])
        yaw = reference.yaw_rad
        roll, pitch = tilt_for_acceleration(a_x, a_y, thrust, m, yaw)      # eq 4.26
        return AttitudeThrust(roll, pitch, yaw, thrust)

    def limited(self, command: AttitudeThrust) -> None:
        """The set-point actually sent after the last :meth:`update` (rad, N); with
        ``observer_input = "achieved"`` it advances the observer with the acceleration it
        produces."""
        if self._pending is None:
            return
        s_x, s_y, dv_x, dv_y, dt = self._pending
        self._pending = None
        a_x, a_y = acceleration_for_tilt(command.roll_rad, command.pitch_rad, command.yaw_rad,
                                         command.thrust_n, self.mass_kg)
        self.observer.update(s_x, s_y, a_x - dv_x, a_y - dv_y, dt)
