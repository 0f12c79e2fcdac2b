"""configs/vehicles/ardupilot_sitl_quad.toml: ArduPilot SITL's default quad, validated like the
other vehicle files, its derived values consistent with the SIM_Frame arithmetic they cite."""

from __future__ import annotations

import pytest

from companion.model.params import GRAVITY_M_S2, load_named_vehicle

#: SIM_Frame.h default_model: mass, diagonal_size, hoverThrOut
MASS_KG, DIAGONAL_M, HOVER_THR_OUT = 3.0, 0.35, 0.39


def test_sitl_quad_loads_and_matches_sim_frames_default_model() -> None:
    """The file validates (load_vehicle's ranges); mass and arm are SIM_Frame's; Ixx = Iyy =
    m·¼·(d/2)², Izz = m·½·(d/2)² (Frame::init's ring); full thrust × hoverThrOut = the weight
    (Frame::init's velocity_max = hover outflow / √hoverThrOut), each to 0.1 %; FRAME_CLASS 1 /
    FRAME_TYPE 0 as default_params/copter.parm."""
    v = load_named_vehicle("ardupilot_sitl_quad")
    r = DIAGONAL_M / 2.0
    assert v.mass_kg == MASS_KG and v.arm_length_m == pytest.approx(r, rel=1e-3)
    assert v.inertia_kg_m2 == pytest.approx((MASS_KG * 0.25 * r * r, MASS_KG * 0.25 * r * r,
                                             MASS_KG * 0.5 * r * r), rel=1e-3)
    full = v.rotor.f_max_n * v.n_motors
    assert full * HOVER_THR_OUT == pytest.approx(MASS_KG * GRAVITY_M_S2, rel=1e-3)
    assert (v.servo_map.frame_class, v.servo_map.frame_type) == (1, 0)
