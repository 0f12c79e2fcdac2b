"""Vehicle parameters, rotor maps and the effectiveness matrix B against SPEC §2 and Table 5.1."""

from __future__ import annotations

import re

import numpy as np
import pytest

from companion.config import ConfigError
from companion.model.airframe import X8_TOP_MOTORS
from companion.model.params import GRAVITY_M_S2, VehicleParams, load_vehicle, vehicle_path

# SPEC §2 motor table, thesis z-up frame: (roll φ, pitch θ, yaw ψ) torque signs per motor 1..8.
SPEC_X8_TABLE = {
    1: (-1, -1, -1), 2: (-1, -1, +1), 3: (-1, +1, +1), 4: (-1, +1, -1),
    5: (+1, +1, -1), 6: (+1, +1, +1), 7: (+1, -1, +1), 8: (+1, -1, -1),
}
# Thesis ↔ NED/FRD (SPEC §1): roll keeps its sign, pitch and yaw torques flip.
THESIS_FROM_NED = np.diag([1.0, -1.0, -1.0])


def thesis_torque_signs(v: VehicleParams) -> np.ndarray:
    """Sign of each motor's (τφ, τθ, τψ) in the thesis frame, from B (rows 1..3) — n×3."""
    return np.sign(THESIS_FROM_NED @ v.effectiveness_matrix()[1:, :]).T


def test_x8_motor_signs_match_spec_table(x8: VehicleParams) -> None:
    signs = thesis_torque_signs(x8)
    for motor, expected in SPEC_X8_TABLE.items():
        assert tuple(signs[motor - 1]) == expected, f"motor {motor}"


def test_table_5_1_fault_signs_come_out_of_b(x8: VehicleParams) -> None:
    """Table 5.1: the torque fault when motor i fails is Δu = −B·f_i e_i: the table's negative."""
    hover = x8.hover_thrusts_n()
    b = x8.effectiveness_matrix()
    for motor, expected in SPEC_X8_TABLE.items():
        healthy = b @ hover
        l = np.ones(8)
        l[motor - 1] = 0.0
        fault = THESIS_FROM_NED @ ((b * l) @ hover - healthy)[1:]
        assert tuple(np.sign(fault)) == tuple(-s for s in expected), f"motor {motor}"


def test_x8_top_motors_and_coaxial_efficiency(x8: VehicleParams) -> None:
    assert X8_TOP_MOTORS == (2, 4, 6, 8)
    b = x8.effectiveness_matrix()
    assert np.allclose(b[0], 0.9)  # η_coax = α/2 = 0.9, S = 1
    arm = 0.25 * np.sqrt(2) / 2 * 0.9
    assert np.allclose(np.abs(b[1:3]), arm)
    assert np.allclose(np.abs(b[3]), 3.5e-7 / 2.25e-5)  # κ = K_t / K_f


def test_hover_allocation_balances_weight_with_zero_torque(vehicle: VehicleParams) -> None:
    f = vehicle.hover_thrusts_n()
    u = vehicle.effectiveness_matrix() @ f
    assert u[0] == pytest.approx(vehicle.mass_kg * GRAVITY_M_S2, rel=1e-12)
    assert np.allclose(u[1:], 0.0, atol=1e-12)
    assert np.all(f > 0) and np.all(f < vehicle.rotor.f_max_n)


def test_tarot_polynomial_map_matches_spec(tarot: VehicleParams) -> None:
    rotor = tarot.rotor
    assert rotor.thrust_n(1500) == pytest.approx(2.17, abs=0.01)
    assert rotor.thrust_n(1600) == pytest.approx(2.87, abs=0.01)
    hover = tarot.hover_pwm_us()
    assert all(abs(p - 1750) < 25 for p in hover), hover  # SPEC §2: hover ≈ 1750 µs
    for f in (0.5, 2.0, 4.17, 6.0):
        assert rotor.thrust_n(rotor.pwm_for_thrust(f)) == pytest.approx(f, abs=1e-9)
    assert rotor.thrust_n(1000) == 0.0


def test_quadratic_rotor_map(x8: VehicleParams) -> None:
    rotor = x8.rotor
    assert rotor.thrust_n(2000) == pytest.approx(5.0)
    omega = rotor.speed_rad_s(1700)
    assert rotor.thrust_n(1700) == pytest.approx(2.25e-5 * omega**2)
    assert rotor.torque_nm(1700) == pytest.approx(3.5e-7 * omega**2)
    assert rotor.thrust_n(rotor.pwm_for_thrust(2.2)) == pytest.approx(2.2)
    assert rotor.thrust_n(900) == 0.0 and rotor.thrust_n(2500) == pytest.approx(5.0)


def test_residual_rotor_speed_cancels_for_balanced_x8(x8: VehicleParams) -> None:
    assert x8.airframe.residual_rotor_speed([100.0] * 8) == 0.0


# --- bad input ------------------------------------------------------------------------------

def _vehicle_text(name: str) -> str:
    return vehicle_path(name).read_text()


@pytest.mark.parametrize(
    ("edit", "key", "allowed"),
    [
        (("mass_kg = 1.6", "mass_kg = -1.0"), "mass_kg", "(0.0, 100.0]"),
        (("efficiency = 0.9", "efficiency = 1.2"), "coaxial.efficiency", "(0.0, 1.0]"),
        (("k_f = 2.25e-5", 'k_f = "big"'), "rotor.k_f", "is not a number"),
        (("mass_kg = 1.6", "mass_kilograms = 1.6"), "mass_kg", "missing"),
        (('frame = "x8"', 'frame = "hexa"'), "frame", "quad_x, x8"),
        (("f_max_n = 5.0", "f_max_n = 1.0"), "rotor", "cannot lift"),
    ],
)
def test_bad_vehicle_config_names_file_key_and_range(write_toml, edit, key, allowed) -> None:
    text = _vehicle_text("modulo_x8")
    assert edit[0] in text
    path = write_toml(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError) as err:
        load_vehicle(path)
    message = str(err.value)
    assert str(path) in message
    assert f"key '{key}'" in message
    assert allowed in message


def test_unknown_key_is_rejected(write_toml) -> None:
    text = _vehicle_text("dji_s500").replace("mass_kg = 1.05", "mass_kg = 1.05\nmass_lbs = 2.3", 1)
    path = write_toml(text)
    with pytest.raises(ConfigError, match=re.escape("key 'mass_lbs': unknown key")):
        load_vehicle(path)


def test_malformed_toml_and_missing_file(write_toml, tmp_path) -> None:
    with pytest.raises(ConfigError, match="malformed TOML"):
        load_vehicle(write_toml("mass_kg = = 1"))
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.toml")


def test_ardupilot_servo_channels_are_validated(write_toml) -> None:
    text = _vehicle_text("modulo_x8").replace("servo_channels = [1, 6, 4, 7, 3, 8, 2, 5]",
                                              "servo_channels = [1, 6, 4, 7, 3, 8, 2, 2]")
    with pytest.raises(ConfigError, match=r"key 'ardupilot.servo_channels': servo channels .* must be distinct"):
        load_vehicle(write_toml(text))
