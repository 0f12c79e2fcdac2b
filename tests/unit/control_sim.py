"""A tiny closed-loop simulator for the position-control tests (not part of the package).

Ideal point mass in NED under thrust, gravity and an external force ``F_wind(t)``, with a
first-order attitude response to the commanded roll/pitch/yaw (time constant ``tau_att_s``,
standing in for ArduPilot's attitude loop) and instantaneous thrust::

    m·a = −T·R_nb·e_z + m·g·e_z + F_wind

Semi-implicit Euler at ``substeps`` × the control rate. Each control period the controller
sees the exact state, its command goes through :class:`SetpointLimits`, and the limited
command is held until the next period.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from companion.control.limits import SetpointLimits
from companion.control.reference import Reference
from companion.control.state import AttitudeThrust, VehicleState
from companion.model.params import GRAVITY_M_S2


@dataclass
class Run:
    t: np.ndarray             # s
    position: np.ndarray      # (n, 3) m, NED
    reference: np.ndarray     # (n, 3) m, NED
    commands: list[AttitudeThrust]

    def rms_xy(self, after_s: float = 0.0) -> float:
        """RMS horizontal position error (m) over t ≥ ``after_s``."""
        keep = self.t >= after_s
        e = self.position[keep, :2] - self.reference[keep, :2]
        return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))

    def rms_z(self, after_s: float = 0.0) -> float:
        keep = self.t >= after_s
        e = self.position[keep, 2] - self.reference[keep, 2]
        return float(np.sqrt(np.mean(e * e)))


def circle(radius_m: float, period_s: float, altitude_m: float) -> Callable[[float], Reference]:
    """Circle through the origin at height ``altitude_m`` (z = −altitude), starting north-bound."""
    w = 2.0 * math.pi / period_s

    def at(t: float) -> Reference:
        s, c = math.sin(w * t), math.cos(w * t)
        return Reference(np.array([radius_m * s, radius_m * (1.0 - c), -altitude_m]),
                         np.array([radius_m * w * c, radius_m * w * s, 0.0]),
                         np.array([-radius_m * w * w * s, radius_m * w * w * c, 0.0]))

    return at


def hold(position_ned) -> Callable[[float], Reference]:
    ref = Reference.hold(position_ned)
    return lambda t: ref


def gust_onset(force_n, rise_s: float) -> Callable[[float], np.ndarray]:
    """A force (N, NED) rising as a 1 − cos shape (SPEC §3) over ``rise_s``, then constant."""
    f = np.asarray(force_n, dtype=float)

    def at(t: float) -> np.ndarray:
        return f * (0.5 - 0.5 * math.cos(math.pi * t / rise_s)) if t < rise_s else f

    return at


def simulate(controller, limits: SetpointLimits, reference: Callable[[float], Reference],
             mass_kg: float, duration_s: float, start_ned=(0.0, 0.0, -2.0),
             wind_n: Callable[[float], np.ndarray] = lambda t: np.zeros(3),
             dt: float = 0.01, substeps: int = 4, tau_att_s: float = 0.1) -> Run:
    """Fly ``controller`` for ``duration_s`` in the external force ``wind_n(t)`` (N, NED) and
    return the trajectory (see module docstring)."""
    g = GRAVITY_M_S2
    p = np.array(start_ned, dtype=float)
    v = np.zeros(3)
    att = np.zeros(3)
    h = dt / substeps
    previous = None
    ts, ps, rs, cmds = [], [], [], []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        ref = reference(t)
        rates = np.zeros(3) if previous is None else (
            np.array([previous.roll_rad, previous.pitch_rad, previous.yaw_rad]) - att) / tau_att_s
        state = VehicleState(p.copy(), v.copy(), att.copy(), rates)
        cmd = limits.limit(controller.update(state, ref, dt), previous, dt)
        previous = cmd
        ts.append(t)
        ps.append(p.copy())
        rs.append(ref.position_ned.copy())
        cmds.append(cmd)
        target = np.array([cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad])
        for i in range(substeps):
            att += (target - att) * (h / tau_att_s)
            phi, theta, psi = att
            body_z = np.array([
                math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
                math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
                math.cos(phi) * math.cos(theta),
            ])
            a = -cmd.thrust_n / mass_kg * body_z + np.array([0.0, 0.0, g]) + wind_n(t + i * h) / mass_kg
            v += a * h
            p += v * h
    return Run(np.array(ts), np.array(ps), np.array(rs), cmds)
