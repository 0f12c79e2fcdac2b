"""The shared integral-sliding-surface law of the octorotor FTC strategies (SPEC §4, eq 3.64–3.73).

Owns: the four subsystems' drift and input gains f_i, g_i (eq 3.69), the integral sliding
variable s_i (eq 3.72) and the terms every strategy builds its virtual input from (eq 5.5):

    a_i = ẍ_{2i}^d − λ_i ė_i − k_i e_i − f_i          ("equivalent" acceleration)
    u_i = g_i⁻¹·(a_i − K_i·sat(s_i/ε_i))              (eq 5.5; STSMC, Multiplexing, ASMCA
                                                        modify K_i and the g_i⁻¹ factor)

Subsystems and frames. The thesis writes them z-up, body y left, with the state
X = [z, ż, φ, φ̇, θ, θ̇, ψ, ψ̇] (eq 3.64). Here the four subsystem coordinates are, in NED/FRD,

    q = [h, φ, θ, ψ]   with h = −z_NED the altitude (m, up),  φ, θ, ψ ZYX Euler angles (rad)
    q̇ ≈ [ḣ, p, q, r]   (the thesis's small-angle rates (φ̇, θ̇, ψ̇) ≈ body rates, SPEC §1)
    u = [u_f, τφ, τθ, τψ] = [T, τx, τy, τz]   (N, N·m, FRD; T along −z_body)

Converting eq 3.65–3.69 (SPEC §1: h = −z, θ and ψ and their torques flip sign, φ keeps it):

* altitude: ḧ = −g + cosφ·cosθ/m·T, so f1 = −g, g1 = cosφ·cosθ/m — unchanged;
* roll: ṗ = [τx + q·r·(Iyy − Izz)]/Ixx — f2 = θ̇ψ̇(Iyy − Izz)/Ixx is invariant because θ̇ and ψ̇
  both flip (their product does not);
* pitch: thesis −θ̈ = −φ̇ψ̇(Izz − Ixx)/Iyy − τθ/Iyy, i.e. q̇ = [τy + p·r·(Izz − Ixx)]/Iyy;
* yaw: likewise ṙ = [τz + p·q·(Ixx − Iyy)]/Izz.

So in NED/FRD the subsystems keep the thesis's form ẍ = f_i + g_i·u_i with the same f_i, g_i;
only the meaning of the coordinates (altitude up, NED pitch/yaw) changes. These match the
plant's Euler equations (:mod:`companion.model.rigid_body`) without the gyroscopic term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.model.frames import wrap_pi

#: Subsystem names, in the order of every 4-vector of this module.
SUBSYSTEMS = ("altitude", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class SlidingGains:
    """Gains of the four subsystems (altitude, roll, pitch, yaw), eq 3.72 and 5.5.

    ``lam`` (λ, 1/s) and ``k`` (1/s²) shape the sliding surface; ``K`` (m/s², rad/s²) is the
    discontinuous gain in the subsystems' acceleration units; ``eps`` (m/s, rad/s) the width of
    the sat(·) boundary layer (eq 5.2).
    """

    lam: np.ndarray
    k: np.ndarray
    K: np.ndarray
    eps: np.ndarray

    def __post_init__(self) -> None:
        for name in ("lam", "k", "K", "eps"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (4,) or not np.all(np.isfinite(value)) or np.any(value <= 0.0):
                raise ValueError(f"sliding gain {name} must be 4 positive finite numbers, "
                                 f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)

    def with_K(self, K: np.ndarray) -> "SlidingGains":
        """The same surface with the discontinuous gains ``K``."""
        return SlidingGains(self.lam, self.k, K, self.eps)


@dataclass(frozen=True)
class SubsystemReference:
    """Desired subsystem coordinates [h (m, up), φ, θ, ψ (rad, NED/FRD)] with their first and
    second time derivatives (m/s, rad/s; m/s², rad/s²)."""

    position: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True)
class SubsystemState:
    """Measured subsystem coordinates ``position`` = [h, φ, θ, ψ] and rates ``rate`` =
    [ḣ, p, q, r] (m, rad; m/s, rad/s), see the module docstring for the frames."""

    position: np.ndarray
    rate: np.ndarray

    @classmethod
    def from_ned(cls, z_ned_m: float, vz_ned_m_s: float, euler_rad: tuple[float, float, float],
                 rates_body_rad_s: tuple[float, float, float]) -> "SubsystemState":
        """From NED altitude and vertical speed, ZYX Euler angles and FRD body rates."""
        return cls(np.array([-z_ned_m, *euler_rad]), np.array([-vz_ned_m_s, *rates_body_rad_s]))


@dataclass(frozen=True)
class LawTerms:
    """One evaluation of the shared law: everything a strategy needs (all 4-vectors).

    ``a`` equivalent acceleration (eq 5.5), ``g`` input gains (eq 3.69), ``s`` sliding
    variables (eq 3.72), ``sat`` = sat(s/ε) (eq 5.2), ``error`` e and ``error_rate`` ė
    (eq 3.73).
    """

    a: np.ndarray
    g: np.ndarray
    s: np.ndarray
    sat: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray


def drift_and_gain(state: SubsystemState, mass_kg: float, inertia_kg_m2: tuple[float, float, float],
                   gravity_m_s2: float) -> tuple[np.ndarray, np.ndarray]:
    """f_i and g_i of eq 3.69 (NED/FRD form, module docstring) at ``state``."""
    ixx, iyy, izz = inertia_kg_m2
    _, phi, theta, _ = state.position
    _, p, q, r = state.rate
    f = np.array([
        -gravity_m_s2,
        q * r * (iyy - izz) / ixx,
        p * r * (izz - ixx) / iyy,
        p * q * (ixx - iyy) / izz,
    ])
    g = np.array([math.cos(phi) * math.cos(theta) / mass_kg, 1.0 / ixx, 1.0 / iyy, 1.0 / izz])
    return f, g


def saturation(x: np.ndarray) -> np.ndarray:
    """sat(x) of eq 5.2: x inside [−1, 1], sign(x) outside."""
    return np.clip(x, -1.0, 1.0)


class FtcLaw:
    """The integral sliding surface and equivalent term of the four subsystems (eq 3.69–3.73).

    ``mass_kg``, ``inertia_kg_m2`` (Ixx, Iyy, Izz) and ``gravity_m_s2`` are the model's.
    :meth:`update` integrates ∫e over its ``dt`` (explicit Euler) and remembers the first
    errors e_0, ė_0 after :meth:`reset`, so s starts at 0 (eq 3.72).
    """

    def __init__(self, mass_kg: float, inertia_kg_m2: tuple[float, float, float],
                 gravity_m_s2: float) -> None:
        self.mass_kg = mass_kg
        self.inertia_kg_m2 = inertia_kg_m2
        self.gravity_m_s2 = gravity_m_s2
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the initial errors (a new flight or a re-engagement)."""
        self._integral = np.zeros(4)
        self._e0: np.ndarray | None = None
        self._edot0 = np.zeros(4)

    def update(self, state: SubsystemState, reference: SubsystemReference, dt: float,
               gains: SlidingGains) -> LawTerms:
        """Evaluate the law at ``state`` against ``reference`` after ``dt`` seconds."""
        error = state.position - reference.position            # eq 3.73
        error[3] = wrap_pi(error[3])                           # yaw error on the circle
        error_rate = state.rate - reference.rate
        if self._e0 is None:
            self._e0, self._edot0 = error.copy(), error_rate.copy()
        else:
            self._integral += error * dt
        s = (error_rate + gains.lam * error + gains.k * self._integral      # eq 3.72
             - gains.lam * self._e0 - self._edot0)
        f, g = drift_and_gain(state, self.mass_kg, self.inertia_kg_m2, self.gravity_m_s2)
        a = reference.acceleration - gains.lam * error_rate - gains.k * error - f   # eq 5.5
        return LawTerms(a=a, g=g, s=s, sat=saturation(s / gains.eps), error=error,
                        error_rate=error_rate)
