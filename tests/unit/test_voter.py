"""Weighted average voter (SPEC §7, thesis eqs 6.1–6.3) and the perception config's voter part."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import ConfigError
from companion.estimation.perception_config import (
    QUANTITIES,
    SoftThreshold,
    load_named_perception_config,
    load_perception_config,
)
from companion.estimation.voter import (
    QUANTITY_INDICES,
    Voter,
    VoterInputs,
    mean_pose,
    wrap_angle,
    weighted_mean,
)

CONFIG = load_named_perception_config("thesis")
THESIS_TOML = Path(__file__).resolve().parents[2] / "configs" / "perception" / "thesis.toml"
DEG = math.pi / 180.0


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, roll: float = 0.0,
         pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    return np.array([x, y, z, roll, pitch, yaw])


def vote(b1: np.ndarray, b2: np.ndarray, dm: np.ndarray, voter: Voter | None = None):
    return (voter or Voter(CONFIG.voter)).step(VoterInputs(b1, b2, dm))


def test_thesis_config_has_table_6_2() -> None:
    th = CONFIG.voter.thresholds
    assert th["x"] == th["y"] == th["horizontal"] == SoftThreshold(0.5, 6.0)
    assert th["z"] == SoftThreshold(0.5, 2.0)
    assert th["roll"] == th["pitch"] == SoftThreshold(pytest.approx(1 * DEG), 3.0)
    assert th["yaw"] == SoftThreshold(pytest.approx(2 * DEG), 3.0)


@pytest.mark.parametrize("d, expected", [
    (0.0, 1.0), (0.3, 1.0), (0.5, 1.0),   # d <= a
    (1.5, 0.6),    # 6/5 · (1 − 1.5/3) = 1.2 · 0.5
    (2.25, 0.3),   # 1.2 · (1 − 2.25/3) = 1.2 · 0.25
    (3.0, 0.0),    # d = n·a: the soft region ends at 0
    (3.5, 0.0),    # d > n·a
])
def test_agreement_eq_6_1_for_x(d: float, expected: float) -> None:
    assert CONFIG.voter.thresholds["x"].agreement(d) == pytest.approx(expected)


def test_soft_region_hand_computed() -> None:
    # x: B1 = 0, B2 = 1.0, DM = 0.25, (a, n) = (0.5, 6):
    #   d12 = 1.0  → s12 = 1.2·(1 − 1/3)    = 0.8
    #   d13 = 0.25 → s13 = 1
    #   d23 = 0.75 → s23 = 1.2·(1 − 0.75/3) = 0.9
    #   w = ((0.8+1)/2, (0.8+0.9)/2, (1+0.9)/2) = (0.9, 0.85, 0.95)
    #   y = (0·0.9 + 1·0.85 + 0.25·0.95) / 2.7 = 1.0875 / 2.7
    out = vote(pose(x=0.0), pose(x=1.0), pose(x=0.25))
    v = out.votes["x"]
    assert (v.agreement.s12, v.agreement.s13, v.agreement.s23) == pytest.approx((0.8, 1.0, 0.9))
    assert v.weights == pytest.approx((0.9, 0.85, 0.95))
    assert v.value[0] == pytest.approx(1.0875 / 2.7)
    assert out.pose[0] == pytest.approx(1.0875 / 2.7)
    assert not out.alarm


def test_beyond_n_a_the_faulty_branch_has_no_weight() -> None:
    # x: B1 = 5 (GPS1 +5 m), B2 = 0, DM = 0.1: d12 = 5 > 3, d13 = 4.9 > 3 → s12 = s13 = 0;
    # d23 = 0.1 → s23 = 1. w = (0, 0.5, 0.5), y = (0 + 0.05)/1 = 0.05.
    v = vote(pose(x=5.0), pose(x=0.0), pose(x=0.1)).votes["x"]
    assert (v.agreement.s12, v.agreement.s13, v.agreement.s23) == (0.0, 0.0, 1.0)
    assert v.weights == (0.0, 0.5, 0.5)
    assert v.value[0] == pytest.approx(0.05)


def test_horizontal_distance_is_euclidean() -> None:
    # B1 at (1.2, 1.6), B2 and DM at (0, 0): d = 2 → s = 1.2·(1 − 2/3) = 0.4, while per axis
    # x: 1.2·(1 − 1.2/3) = 0.72 and y: 1.2·(1 − 1.6/3) = 0.56.
    out = vote(pose(x=1.2, y=1.6), pose(), pose())
    assert out.votes["horizontal"].agreement.s12 == pytest.approx(0.4)
    assert out.votes["x"].agreement.s12 == pytest.approx(0.72)
    assert out.votes["y"].agreement.s12 == pytest.approx(0.56)
    # w = ((0.4+0.4)/2, (0.4+1)/2, (0.4+1)/2) = (0.4, 0.7, 0.7): (x, y) = 0.4·(1.2, 1.6)/1.8
    assert out.votes["horizontal"].value == pytest.approx((0.48 / 1.8, 0.64 / 1.8))


def test_no_weight_keeps_last_trusted_value_and_raises_alarm() -> None:
    voter = Voter(CONFIG.voter)
    assert vote(pose(z=-3.0), pose(z=-3.0), pose(z=-3.0), voter).votes["z"].value == (-3.0,)
    # z, (a, n) = (0.5, 2): all pairwise distances ≥ 5 > n·a = 1 → every s = 0, Σw = 0.
    out = vote(pose(z=0.0), pose(z=-5.0), pose(z=-10.0), voter)
    v = out.votes["z"]
    assert v.weights == (0.0, 0.0, 0.0)
    assert v.alarm and out.alarm
    assert v.value == (-3.0,) and out.pose[2] == -3.0
    assert not out.votes["x"].alarm


def test_no_weight_before_any_trusted_value_gives_the_plain_mean() -> None:
    out = vote(pose(z=0.0), pose(z=-5.0), pose(z=-10.0))
    assert out.votes["z"].alarm and out.votes["z"].value == (pytest.approx(-5.0),)


def test_angles_wrap_around_180_deg() -> None:
    # ψ: 179°, −179°, 180° are 2°, 1°, 1° apart (not 358°): all within a = 2° → s = 1, w = 1,
    # mean = 180° (not 0°, the naive mean of 179 and −179 and 180 would be 60°).
    out = vote(pose(yaw=179 * DEG), pose(yaw=-179 * DEG), pose(yaw=180 * DEG))
    v = out.votes["yaw"]
    assert (v.agreement.s12, v.agreement.s13, v.agreement.s23) == (1.0, 1.0, 1.0)
    assert abs(wrap_angle(v.value[0] - math.pi)) < 1e-12


def test_angle_soft_region_across_180_deg() -> None:
    # ψ, (a, n) = (2°, 3): B1 = 179°, B2 = −178° → d12 = 3° → s12 = 1.5·(1 − 3/6) = 0.75;
    # DM = 179° → s13 = 1, s23 = 0.75. w = (0.875, 0.75, 0.875);
    # mean around 179°: offsets (0, +3°, 0) → 179° + 0.75·3°/2.5 = 179.9°.
    v = vote(pose(yaw=179 * DEG), pose(yaw=-178 * DEG), pose(yaw=179 * DEG)).votes["yaw"]
    assert v.agreement.s12 == pytest.approx(0.75)
    assert v.weights == pytest.approx((0.875, 0.75, 0.875))
    assert v.value[0] == pytest.approx(179.9 * DEG)


def test_wrap_angle_range() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert weighted_mean([-170 * DEG, 170 * DEG], [1.0, 1.0], angular=True) == pytest.approx(math.pi)


def test_mean_pose_is_angle_aware() -> None:
    m = mean_pose([pose(x=1.0, yaw=170 * DEG), pose(x=3.0, yaw=-170 * DEG)])
    assert m[0] == 2.0 and m[5] == pytest.approx(math.pi)


def test_dropped_branch_has_no_weight_but_keeps_its_indicators() -> None:
    # B1 dropped: k = 2, w_B2 = s23/1, w_DM = s23/1. x: B2 = 0, DM = 1.5 → s23 = 0.6.
    out = Voter(CONFIG.voter).step(
        VoterInputs(pose(x=0.0), pose(x=0.0), pose(x=1.5), active=(False, True, True)))
    v = out.votes["x"]
    assert v.agreement.s12 == 1.0
    assert v.weights == pytest.approx((0.0, 0.6, 0.6))
    assert v.value[0] == pytest.approx(0.75)


def test_needs_two_active_branches() -> None:
    with pytest.raises(ValueError):
        Voter(CONFIG.voter).step(VoterInputs(pose(), pose(), pose(), active=(True, False, False)))


finite = st.floats(-20.0, 20.0, allow_nan=False)


@given(st.lists(finite, min_size=3, max_size=3))
def test_weights_in_unit_interval_and_output_between_inputs(xs: list[float]) -> None:
    out = vote(pose(x=xs[0]), pose(x=xs[1]), pose(x=xs[2]))
    v = out.votes["x"]
    assert all(0.0 <= w <= 1.0 for w in v.weights)
    if not v.alarm:
        assert min(xs) - 1e-9 <= v.value[0] <= max(xs) + 1e-9


@given(st.lists(finite, min_size=3, max_size=3), st.permutations([0, 1, 2]))
def test_symmetric_in_module_order(xs: list[float], order: list[int]) -> None:
    ref = vote(pose(z=xs[0]), pose(z=xs[1]), pose(z=xs[2])).votes["z"]
    perm = vote(*(pose(z=xs[i]) for i in order)).votes["z"]
    assert perm.value[0] == pytest.approx(ref.value[0])
    assert perm.weights == pytest.approx(tuple(ref.weights[i] for i in order))


@given(st.lists(st.floats(-60.0, 60.0), min_size=3, max_size=3), st.permutations([0, 1, 2]))
def test_angle_vote_symmetric_across_180_deg(offsets: list[float], order: list[int]) -> None:
    # Inputs within ±60° of 180°: the vote does not depend on which module is the reference.
    yaws = [wrap_angle(math.pi + o * DEG) for o in offsets]
    ref = vote(*(pose(yaw=y) for y in yaws)).votes["yaw"].value[0]
    perm = vote(*(pose(yaw=yaws[i]) for i in order)).votes["yaw"].value[0]
    assert abs(wrap_angle(perm - ref)) < 1e-9


def test_every_quantity_is_voted_and_configured() -> None:
    assert set(QUANTITY_INDICES) == set(QUANTITIES) == set(CONFIG.voter.thresholds)


@pytest.mark.parametrize("old, new, key, allowed", [
    ("a_m = 0.5          # Table 6.2", "a_m = -0.5", "voter.x.a_m", "(0.0, 100.0]"),
    ("a_deg = 2.0", "a_deg = 0", "voter.yaw.a_deg", "(0.0, 180.0]"),
    ("n = 2              # Table 6.2", "n = 1", "voter.z.n", "(1.0, 100.0]"),
])
def test_config_errors_name_file_key_range(write_toml, old: str, new: str, key: str,
                                           allowed: str) -> None:
    text = THESIS_TOML.read_text()
    assert old in text
    path = write_toml(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_perception_config(path)
    assert str(path) in str(err.value) and f"'{key}'" in str(err.value)
    assert allowed in str(err.value)


def test_config_rejects_unknown_keys(write_toml) -> None:
    path = write_toml(THESIS_TOML.read_text().replace("[voter.z]\n", "[voter.z]\nb = 1\n"))
    with pytest.raises(ConfigError, match="voter.z.b"):
        load_perception_config(path)
