"""Vehicle parameters (SPEC §2, Tables 2.1–2.3, 5.5, 6.1) loaded from ``configs/vehicles/*.toml``.

:func:`load_vehicle` reads a vehicle file into a frozen :class:`VehicleParams`, checking every
value's type and range and naming the file and key of anything wrong. The derived pieces — the
:class:`~companion.model.airframe.Airframe`, the rotor map and the
:class:`~companion.model.rigid_body.RigidBody` — are built once here so that the simulator's
plant and the companion's dynamic model share one set of numbers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.config import ConfigTable, load_toml
from companion.model.airframe import FRAMES, Airframe
from companion.model.rigid_body import RigidBody
from companion.model.rotors import PolynomialRotor, QuadraticRotor, RotorMap
from companion.model.servo_map import ServoMap

#: Standard gravity, m/s².
GRAVITY_M_S2 = 9.80665


def config_dir() -> Path:
    """The ``configs/`` folder: ``$FTC_CONFIG_DIR`` if set, else the one beside the packages."""
    env = os.environ.get("FTC_CONFIG_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "configs"


#: the named vehicle configs shipped in ``configs/vehicles/`` (what ``--vehicle`` and a
#: scenario's ``vehicle`` accept): the thesis's three airframes and ArduPilot SITL's quad
#: (``--model quad``'s SIM_Frame, for flights on the real autopilot)
VEHICLES = ("tarot650", "dji_s500", "modulo_x8", "ardupilot_sitl_quad")


def vehicle_path(name: str) -> Path:
    """Path of ``configs/vehicles/NAME.toml``."""
    return config_dir() / "vehicles" / f"{name}.toml"


@dataclass(frozen=True)
class TorqueLimits:
    """Optional virtual-input bounds (SPEC §2, Modulo-X8): |τφ|, |τθ| ≤ roll_pitch, |τψ| ≤ yaw."""

    roll_pitch_nm: float
    yaw_nm: float


@dataclass(frozen=True)
class VehicleParams:
    """One multirotor: mass, inertia, airframe, rotors, motors and aerodynamics (SI, FRD)."""

    name: str
    frame: str
    mass_kg: float
    arm_length_m: float
    inertia_kg_m2: tuple[float, float, float]
    rotor: RotorMap
    rotor_inertia_kg_m2: float
    motor_time_constant_s: float
    coaxial_efficiency: float
    shape_factor: float
    wind_force_coefficient: float
    effective_area_m2: tuple[float, float, float]
    torque_limits: TorqueLimits | None
    servo_map: ServoMap               # ArduPilot SERVO output of each motor, FRAME_CLASS/TYPE
    airframe: Airframe
    body: RigidBody
    source: str

    @property
    def n_motors(self) -> int:
        return self.airframe.n_motors

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    def hover_thrusts_n(self) -> np.ndarray:
        """Per-motor thrust (N) that balances the weight with zero torque (min-norm, eq 3.80)."""
        kappa = self.rotor.torque_per_thrust_m(self.weight_n / self.n_motors)
        return self.airframe.min_norm_allocation((self.weight_n, 0.0, 0.0, 0.0), kappa)

    def hover_pwm_us(self) -> tuple[float, ...]:
        """Per-motor PWM (µs) of :meth:`hover_thrusts_n` through the rotor map."""
        return tuple(self.rotor.pwm_for_thrust(f) for f in self.hover_thrusts_n())

    def effectiveness_matrix(self) -> np.ndarray:
        """B (4×n, N and N·m per N of motor thrust) linearised about hover (eq 3.77–3.78)."""
        kappa = self.rotor.torque_per_thrust_m(self.weight_n / self.n_motors)
        return self.airframe.effectiveness_matrix(kappa)


def _load_rotor(t: ConfigTable) -> RotorMap:
    kind = t.string("map", ("quadratic", "polynomial"))
    pwm_min = t.number("pwm_min_us", 800, 1500)
    pwm_max = t.number("pwm_max_us", 1500, 2200)
    if pwm_max <= pwm_min:
        raise t.error("pwm_max_us", f"{pwm_max} must be greater than pwm_min_us {pwm_min}")
    if kind == "quadratic":
        return QuadraticRotor(
            k_f=t.number("k_f", 0.0, 1e-2, lo_open=True),
            k_t=t.number("k_t", 0.0, 1e-3, lo_open=True),
            f_max_n=t.number("f_max_n", 0.0, 200.0, lo_open=True),
            pwm_min_us=pwm_min,
            pwm_max_us=pwm_max,
        )
    thrust = t.vector("thrust_poly", 4)
    torque = t.vector("torque_poly", 4)
    rotor = PolynomialRotor(
        thrust_poly=thrust,  # type: ignore[arg-type]
        torque_poly=torque,  # type: ignore[arg-type]
        omega_max_rad_s=t.number("omega_max_rad_s", 0.0, 5000.0, lo_open=True),
        pwm_min_us=pwm_min,
        pwm_max_us=pwm_max,
    )
    grid = np.linspace(pwm_min + 1.0, pwm_max, 200)
    if np.any(np.diff([rotor.thrust_n(p) for p in grid]) <= 0.0):
        raise t.error("thrust_poly", "thrust must increase with PWM over [pwm_min_us, pwm_max_us]")
    return rotor


def load_vehicle(path: str | Path) -> VehicleParams:
    """Read and validate a vehicle TOML file (see ``configs/vehicles/*.toml`` for the keys)."""
    root = load_toml(path)
    name = root.string("name")
    frame = root.string("frame", FRAMES)
    mass = root.number("mass_kg", 0.0, 100.0, lo_open=True)
    arm = root.number("arm_length_m", 0.0, 5.0, lo_open=True)

    inertia_t = root.section("inertia")
    inertia = (
        inertia_t.number("ixx_kg_m2", 0.0, 10.0, lo_open=True),
        inertia_t.number("iyy_kg_m2", 0.0, 10.0, lo_open=True),
        inertia_t.number("izz_kg_m2", 0.0, 10.0, lo_open=True),
    )
    inertia_t.finish()

    rotor_t = root.section("rotor")
    rotor = _load_rotor(rotor_t)
    rotor_inertia = rotor_t.number("inertia_kg_m2", 0.0, 1e-2)
    motor_tau = rotor_t.number("time_constant_s", 0.0, 1.0)
    rotor_t.finish()

    coax_t = root.table("coaxial", optional=True)
    if frame == "x8" and coax_t is None:
        raise root.error("coaxial", "missing (required for frame 'x8')")
    coax_eff, shape = 1.0, 1.0
    if coax_t is not None:
        coax_eff = coax_t.number("efficiency", 0.0, 1.0, lo_open=True)
        shape = coax_t.number("shape_factor", 0.0, 2.0, lo_open=True)
        coax_t.finish()

    aero_t = root.section("aero")
    wind_coeff = aero_t.number("wind_force_coefficient", 0.0, 2.0)
    area = aero_t.vector("effective_area_m2", 3, 0.0, 5.0)
    aero_t.finish()

    limits_t = root.table("limits", optional=True)
    limits = None
    if limits_t is not None:
        limits = TorqueLimits(
            roll_pitch_nm=limits_t.number("roll_pitch_torque_nm", 0.0, 100.0, lo_open=True),
            yaw_nm=limits_t.number("yaw_torque_nm", 0.0, 100.0, lo_open=True),
        )
        limits_t.finish()
    n_motors = len(Airframe.build(frame, arm, 1.0, 1.0).x_m)
    servo_map = ServoMap.identity(n_motors, 4 if frame == "x8" else 1, 1)  # OCTAQUAD/QUAD, X
    ardupilot_t = root.table("ardupilot", optional=True)
    if ardupilot_t is not None:
        frame_class = ardupilot_t.integer("frame_class", 0, 20, default=servo_map.frame_class)
        frame_type = ardupilot_t.integer("frame_type", 0, 20, default=servo_map.frame_type)
        channels = ardupilot_t.vector("servo_channels", n_motors, 1, 32,
                                      default=tuple(map(float, servo_map.channels)))
        try:
            if any(c != int(c) for c in channels):
                raise ValueError("servo channels must be whole numbers")
            servo_map = ServoMap(tuple(int(c) for c in channels), frame_class, frame_type)
        except ValueError as exc:
            raise ardupilot_t.error("servo_channels", str(exc)) from None
        ardupilot_t.finish()
    root.finish()

    airframe = Airframe.build(frame, arm, coax_eff, shape)
    body = RigidBody(
        mass_kg=mass, ixx=inertia[0], iyy=inertia[1], izz=inertia[2],
        gravity_m_s2=GRAVITY_M_S2,
        drag_x=wind_coeff * area[0], drag_y=wind_coeff * area[1], drag_z=wind_coeff * area[2],
        rotor_inertia_kg_m2=rotor_inertia,
    )
    params = VehicleParams(
        name=name, frame=frame, mass_kg=mass, arm_length_m=arm, inertia_kg_m2=inertia,
        rotor=rotor, rotor_inertia_kg_m2=rotor_inertia, motor_time_constant_s=motor_tau,
        coaxial_efficiency=coax_eff, shape_factor=shape, wind_force_coefficient=wind_coeff,
        effective_area_m2=area, torque_limits=limits, servo_map=servo_map,
        airframe=airframe, body=body,
        source=str(path),
    )
    max_total = sum(e * rotor.f_max_n for e in airframe.thrust_factor)
    if max_total <= params.weight_n:
        raise root.error("rotor", f"full thrust {max_total:.2f} N cannot lift the weight "
                                  f"{params.weight_n:.2f} N")
    return params


def load_named_vehicle(name: str) -> VehicleParams:
    """:func:`load_vehicle` of ``configs/vehicles/NAME.toml``."""
    return load_vehicle(vehicle_path(name))
