"""Command objects → MAVLink (companion/link/commands.py), packed and decoded back."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.commands import (
    Arm,
    AttitudeTarget,
    PositionTarget,
    SetMode,
    Takeoff,
    encode,
)
from companion.link.wire import new_mav

TARGET_SYSTEM, TARGET_COMPONENT = 1, 1
F32 = dict(rel=1e-6, abs=1e-6)   # the fields are float32 on the wire


def roundtrip(command, time_boot_ms: int = 12345):
    """Encode, pack as the companion (255/190), decode with a fresh parser."""
    message = encode(command, TARGET_SYSTEM, TARGET_COMPONENT, time_boot_ms)
    frame = message.pack(new_mav(255, 190))
    decoded = mavlink.MAVLink(None).decode(bytearray(frame))
    assert decoded.get_srcSystem() == 255 and decoded.get_srcComponent() == 190
    return decoded


# ----------------------------------------------------------------------------- COMMAND_LONG
@pytest.mark.parametrize("mode, number", [("GUIDED", 4), ("LAND", 9), ("STABILIZE", 0),
                                          ("LOITER", 5), ("RTL", 6), ("BRAKE", 17)])
def test_set_mode(mode: str, number: int) -> None:
    m = roundtrip(SetMode(mode))
    assert m.get_type() == "COMMAND_LONG"
    assert m.command == 176                       # MAV_CMD_DO_SET_MODE
    assert m.target_system == 1 and m.target_component == 1 and m.confirmation == 0
    assert m.param1 == 1.0                        # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert m.param2 == float(number)              # ArduCopter custom mode
    assert (m.param3, m.param4, m.param5, m.param6, m.param7) == (0, 0, 0, 0, 0)


@pytest.mark.parametrize("mode", ["AUTO_PILOT", "guided", ""])
def test_unknown_mode_raises(mode: str) -> None:
    with pytest.raises(ValueError, match="unknown ArduCopter mode"):
        encode(SetMode(mode), 1, 1, 0)


@pytest.mark.parametrize("arm, param1", [(True, 1.0), (False, 0.0)])
def test_arm_disarm(arm: bool, param1: float) -> None:
    m = roundtrip(Arm(arm))
    assert m.get_type() == "COMMAND_LONG"
    assert m.command == 400                       # MAV_CMD_COMPONENT_ARM_DISARM
    assert m.param1 == param1
    assert (m.param2, m.param3, m.param4, m.param5, m.param6, m.param7) == (0, 0, 0, 0, 0, 0)


def test_arm_defaults_to_arming() -> None:
    assert roundtrip(Arm()).param1 == 1.0


def test_takeoff() -> None:
    m = roundtrip(Takeoff(3.25))
    assert m.get_type() == "COMMAND_LONG"
    assert m.command == 22                        # MAV_CMD_NAV_TAKEOFF
    assert m.param7 == 3.25                       # altitude above home, m
    assert (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6) == (0, 0, 0, 0, 0, 0)


# ----------------------------------------------------------------------------- set-points
def test_position_target() -> None:
    target = PositionTarget((1.5, -2.25, -3.0), (0.5, 0.25, -0.125), (0.1, -0.2, 0.3), 1.2)
    m = roundtrip(target, time_boot_ms=987654)
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert m.time_boot_ms == 987654
    assert m.target_system == 1 and m.target_component == 1
    assert m.coordinate_frame == 1                # MAV_FRAME_LOCAL_NED
    # bits 0–8 (position, velocity, acceleration) and 10 (yaw) clear: used; 11 set: no yaw rate;
    # bit 9 (force) clear: acceleration, not force
    assert m.type_mask == 0b1000_0000_0000 == 2048
    assert (m.x, m.y, m.z) == (1.5, -2.25, -3.0)
    assert (m.vx, m.vy, m.vz) == (0.5, 0.25, -0.125)
    assert (m.afx, m.afy, m.afz) == pytest.approx((0.1, -0.2, 0.3), **F32)
    assert m.yaw == pytest.approx(1.2, **F32)
    assert m.yaw_rate == 0.0


def _quat_to_dcm(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _euler_to_dcm(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(ψ)·Ry(θ)·Rx(φ): body FRD → NED."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


@pytest.mark.parametrize("roll, pitch, yaw, expected", [
    (0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0)),
    (0.0, 0.0, math.pi / 2, (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))),
    (math.pi / 2, 0.0, 0.0, (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)),
    (0.0, -math.pi / 3, 0.0, (math.sqrt(3) / 2, 0.0, -0.5, 0.0)),
])
def test_attitude_target_quaternion_of_single_axes(roll, pitch, yaw, expected) -> None:
    m = roundtrip(AttitudeTarget(roll, pitch, yaw, 0.5))
    assert list(m.q) == pytest.approx(expected, **F32)


def test_attitude_target_quaternion_is_the_zyx_rotation() -> None:
    roll, pitch, yaw = 0.2, -0.35, 2.5
    m = roundtrip(AttitudeTarget(roll, pitch, yaw, 0.6), time_boot_ms=4242)
    assert m.get_type() == "SET_ATTITUDE_TARGET"
    assert m.time_boot_ms == 4242
    assert m.target_system == 1 and m.target_component == 1
    assert m.type_mask == 0b111                   # roll, pitch, yaw rates ignored
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0)
    assert m.q[0] > 0.0
    assert sum(v * v for v in m.q) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(_quat_to_dcm(m.q), _euler_to_dcm(roll, pitch, yaw), atol=1e-6)
    assert m.thrust == pytest.approx(0.6, **F32)


@pytest.mark.parametrize("thrust, sent", [(0.42, 0.42), (0.0, 0.0), (1.0, 1.0), (1.7, 1.0),
                                          (-0.2, 0.0), (1e9, 1.0)])
def test_attitude_target_thrust_is_clamped_to_unit_range(thrust: float, sent: float) -> None:
    assert roundtrip(AttitudeTarget(0.0, 0.0, 0.0, thrust)).thrust == pytest.approx(sent, **F32)


# ----------------------------------------------------------------------------- refusals
def _position_with(index: int, bad: float) -> PositionTarget:
    values = [1.0, 2.0, -3.0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03, 0.5]
    values[index] = bad
    return PositionTarget(tuple(values[0:3]), tuple(values[3:6]), tuple(values[6:9]), values[9])


def _attitude_with(index: int, bad: float) -> AttitudeTarget:
    values = [0.1, -0.1, 1.0, 0.5]
    values[index] = bad
    return AttitudeTarget(*values)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", range(10))
def test_non_finite_position_target_raises(index: int, bad: float) -> None:
    with pytest.raises(ValueError, match="non-finite"):
        encode(_position_with(index, bad), 1, 1, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", range(4))
def test_non_finite_attitude_target_raises(index: int, bad: float) -> None:
    with pytest.raises(ValueError, match="non-finite"):
        encode(_attitude_with(index, bad), 1, 1, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_takeoff_raises(bad: float) -> None:
    with pytest.raises(ValueError, match="non-finite"):
        encode(Takeoff(bad), 1, 1, 0)


def test_not_a_command_raises() -> None:
    with pytest.raises(TypeError):
        encode("GUIDED", 1, 1, 0)   # type: ignore[arg-type]
