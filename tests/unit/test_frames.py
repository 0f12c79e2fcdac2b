"""Rotations: quaternion ↔ ZYX Euler ↔ DCM agree, and the NED/FRD conventions of SPEC §1 hold."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from companion.model.frames import (
    dcm_from_euler,
    dcm_from_quat,
    euler_from_quat,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    rotate_body_to_ned,
    rotate_ned_to_body,
    thesis_to_ned_angles,
    wrap_pi,
)

angles = st.tuples(
    st.floats(-math.pi + 1e-6, math.pi - 1e-6),
    st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
    st.floats(-math.pi + 1e-6, math.pi - 1e-6),
)
vectors = st.tuples(*[st.floats(-100, 100)] * 3)


@given(angles)
def test_euler_quaternion_roundtrip(rpy: tuple[float, float, float]) -> None:
    back = euler_from_quat(quat_from_euler(*rpy))
    assert np.allclose([wrap_pi(b - a) for a, b in zip(rpy, back)], 0.0, atol=1e-7)


@given(angles)
def test_dcm_of_quaternion_equals_zyx_product(rpy: tuple[float, float, float]) -> None:
    assert np.allclose(dcm_from_quat(quat_from_euler(*rpy)), dcm_from_euler(*rpy), atol=1e-12)


@given(angles, vectors)
def test_rotations_match_dcm_and_invert(rpy: tuple[float, float, float], v: tuple[float, float, float]) -> None:
    q = quat_from_euler(*rpy)
    assert np.allclose(rotate_body_to_ned(q, v), dcm_from_quat(q) @ v, atol=1e-9)
    assert np.allclose(rotate_ned_to_body(q, rotate_body_to_ned(q, v)), v, atol=1e-9)


def test_positive_angles_follow_ned_frd() -> None:
    # Yaw 90°: the nose (body x) points east (NED y).
    assert np.allclose(rotate_body_to_ned(quat_from_euler(0, 0, math.pi / 2), (1, 0, 0)), (0, 1, 0))
    # Pitch up 90°: the nose points up (NED −z).
    assert np.allclose(rotate_body_to_ned(quat_from_euler(0, math.pi / 2, 0), (1, 0, 0)), (0, 0, -1))
    # Roll right 90°: the right wing (body y) points down (NED +z).
    assert np.allclose(rotate_body_to_ned(quat_from_euler(math.pi / 2, 0, 0), (0, 1, 0)), (0, 0, 1))


def test_quaternion_product_composes_rotations() -> None:
    a, b = quat_from_euler(0, 0, 0.3), quat_from_euler(0, 0, 0.4)
    assert np.allclose(euler_from_quat(quat_multiply(a, b)), (0, 0, 0.7))


def test_normalize_rejects_zero_and_nan() -> None:
    for bad in [(0, 0, 0, 0), (math.nan, 0, 0, 1)]:
        try:
            quat_normalize(bad)
        except ValueError:
            continue
        raise AssertionError(f"{bad} was accepted")
    assert np.isclose(np.linalg.norm(quat_normalize((2, 0, 0, 0))), 1.0)


def test_thesis_frame_conversion_flips_pitch_and_yaw() -> None:
    assert thesis_to_ned_angles(0.1, 0.2, 0.3) == (0.1, -0.2, -0.3)
