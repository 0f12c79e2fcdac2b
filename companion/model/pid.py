"""ArduPilot's AC_PID, the one implementation both sides use: the companion's ``pid`` position
controller (:mod:`companion.control.pid`) and the simulated ArduCopter's rate, velocity and
acceleration loops (:mod:`sitl.vehicle.attitude_control`, :mod:`sitl.vehicle.position_control`).

``libraries/AC_PID/AC_PID.cpp`` ``update_all`` (we wrote our own code)::

    T ← T + α_T·(target − T)                        (FLTT; target filter)
    e ← e + α_E·((T − measurement) − e)             (FLTE; error filter)
    ė ← ė + α_D·((e − e_prev)/Δt − ė)               (FLTD; derivative filter)
    I ← clamp(I + K_I·e·Δt, ±IMAX)                  (only shrinks while the output is limited;
                                                     0 when K_I = 0)
    out = K_P·e + I + K_D·ė + K_FF·T

with the α of :func:`companion.model.filters.lowpass_alpha` (cut-off 0: no filtering). The first
update after :meth:`Pid.reset` takes target and error unfiltered and has no derivative, as
AC_PID does after a reset. Units are the caller's: the output is in output units, the gains per
unit error (P), error·s (I), error/s (D), target (FF); Δt in s.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.model.filters import lowpass_alpha


@dataclass(frozen=True, slots=True)
class PidGains:
    """One AC_PID: gains P, I, D, FF, integrator bound IMAX (output units) and the target /
    error / derivative filter cut-offs FLTT, FLTE, FLTD (Hz, 0 = none)."""

    p: float
    i: float
    d: float
    imax: float
    filt_e_hz: float
    filt_d_hz: float
    ff: float = 0.0
    filt_t_hz: float = 0.0


class Pid:
    """A scalar AC_PID (explicit Euler), see the module docstring.

    :meth:`update` takes a target and a measurement (the simulated ArduCopter's loops);
    :meth:`update_error` takes the error itself (no target: no FLTT, no FF).
    """

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains
        # α of FLTT, FLTE, FLTD for the Δt (s) and gains they were computed for
        self._alphas_of: tuple[float, PidGains] | None = None
        self._alphas = (1.0, 1.0, 1.0)
        self.reset()

    def _filter_alphas(self, dt: float) -> tuple[float, float, float]:
        """α of FLTT, FLTE and FLTD over ``dt`` s (:func:`lowpass_alpha`), recomputed only when
        ``dt`` or the gains change: the loops run at a fixed rate, and this is their hot path."""
        g = self.gains
        of = self._alphas_of
        if of is None or of[0] != dt or of[1] is not g:
            self._alphas = (lowpass_alpha(dt, g.filt_t_hz), lowpass_alpha(dt, g.filt_e_hz),
                            lowpass_alpha(dt, g.filt_d_hz))
            self._alphas_of = (dt, g)
        return self._alphas

    def reset(self, integrator: float = 0.0) -> None:
        """Forget the filters; the integrator starts at ``integrator`` (clamped to ±IMAX), as
        ArduPilot's ``AC_PID::set_integrator`` when a controller is initialised in flight."""
        imax = self.gains.imax
        self.integrator = min(imax, max(-imax, integrator))
        self._target = 0.0
        self._error = 0.0
        self._derivative = 0.0
        self._fresh = True

    def update(self, target: float, measurement: float, dt: float, limit: bool = False) -> float:
        """One step: the output for ``target`` vs ``measurement`` (same units) over ``dt`` s;
        ``limit`` (the actuator saturated on this axis) lets the integrator shrink, not grow."""
        if self._fresh:
            self._target = target
        else:
            self._target += self._filter_alphas(dt)[0] * (target - self._target)
        return self._step(self._target - measurement, dt, limit) + self.gains.ff * self._target

    def update_error(self, error: float, dt: float) -> float:
        """One step on ``error`` (target − measurement) over ``dt`` s: P, I and D terms only."""
        return self._step(error, dt, False)

    def _step(self, error: float, dt: float, limit: bool) -> float:
        """FLTE, FLTD, the integrator and the P + I + D output for the unfiltered ``error``."""
        g = self.gains
        if self._fresh:
            self._fresh = False
            self._error, self._derivative = error, 0.0
        else:
            _, alpha_e, alpha_d = self._filter_alphas(dt)
            previous = self._error
            self._error += alpha_e * (error - self._error)
            if dt > 0.0:
                rate = (self._error - previous) / dt
                self._derivative += alpha_d * (rate - self._derivative)
        error = self._error
        if g.i > 0.0:
            if not limit or self.integrator * error < 0.0:
                integrator = self.integrator + g.i * error * dt
                # min(imax, max(−imax, ·)) inlined: the same result, without two builtin calls
                integrator = integrator if integrator > -g.imax else -g.imax
                self.integrator = integrator if integrator < g.imax else g.imax
        else:
            self.integrator = 0.0
        return g.p * error + self.integrator + g.d * self._derivative
