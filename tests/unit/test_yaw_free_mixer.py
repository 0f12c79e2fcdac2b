"""Yaw-free entries (companion/control/mixing.py ``yaw_free_entry``, their ArduPilot factors and
script rows in companion/control/ardupilot_mixer.py): the combinations the offline table marks
infeasible that can still hover with yaw given up. That the script loads one on the real
autopilot is tests/ardupilot/test_octa_mixer.py's."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.optimize import linprog

from companion.control.ardupilot_mixer import (failure_mask, lua_script, script_factors,
                                               yaw_free_factors, yaw_free_script_factors)
from companion.control.mixing import (YAW_FREE_MIN_MARGIN, MixingTable, yaw_free_entries,
                                      yaw_free_entry)
from companion.model.params import load_named_vehicle

X8 = load_named_vehicle("modulo_x8")
TABLE = MixingTable.load()
SERVOS = X8.servo_map
B = X8.effectiveness_matrix()
F_HOVER = float(X8.hover_thrusts_n()[0])
ENTRIES = yaw_free_entries(X8, TABLE)
INFEASIBLE = [s for s, e in TABLE.entries.items() if not e.feasible]


def _hover_exists(rows: int, failed: frozenset[int]) -> bool:
    """Whether some 0 ≤ f ≤ f_max on the healthy motors gives B[:rows]·f = [W, 0, …]
    (an LP written here independently of the module's)."""
    healthy = [i for i in range(8) if i + 1 not in failed]
    target = np.r_[X8.weight_n, np.zeros(rows - 1)]
    res = linprog(np.zeros(len(healthy)), A_eq=B[:rows, healthy], b_eq=target,
                  bounds=[(0.0, X8.rotor.f_max_n)] * len(healthy), method="highs")
    return res.status == 0


def test_eighteen_infeasible_combinations_hover_yaw_free() -> None:
    """Pass: exactly 18 of the table's 86 infeasible combinations get a yaw-free entry; for
    each of the 86 an independent LP finds no hover with the yaw row (so they are infeasible
    with yaw) and, for exactly the 18, one without it; each entry's thrust margin is
    ≥ YAW_FREE_MIN_MARGIN (1.147 measured) and every other infeasible combination's
    yaw-free margin below it (none returned)."""
    assert len(INFEASIBLE) == 86 and len(ENTRIES) == 18
    for failed in INFEASIBLE:
        assert not _hover_exists(4, failed), sorted(failed)
        assert _hover_exists(3, failed) == (failed in ENTRIES), sorted(failed)
        entry = yaw_free_entry(X8, failed)
        assert (entry is not None) == (failed in ENTRIES), sorted(failed)
    for entry in ENTRIES.values():
        assert entry.thrust_margin >= YAW_FREE_MIN_MARGIN
        assert entry.thrust_margin == pytest.approx(1.147, abs=1e-3)
    assert frozenset({1, 2, 3}) not in ENTRIES and frozenset({1, 4, 5}) in ENTRIES


def test_a_yaw_free_hover_meets_the_weight_level_within_the_motor_limits() -> None:
    """Pass, for each of the 18: B·hover gives the weight (1e-9 relative) with zero roll and
    pitch torque (1e-9 N·m) and the recorded residual yaw torque (1e-9 N·m), which is not
    zero (else the combination would be feasible); failed motors at 0, every motor within
    [0, f_max], the peak at 2·F_hover (the headroom the flown entries keep, not f_max)."""
    for failed, entry in ENTRIES.items():
        hover = np.array(entry.hover_n)
        wrench = B @ hover
        assert wrench[0] == pytest.approx(X8.weight_n, rel=1e-9), sorted(failed)
        assert wrench[1:3] == pytest.approx([0.0, 0.0], abs=1e-9), sorted(failed)
        assert wrench[3] == pytest.approx(entry.yaw_torque_nm, abs=1e-9), sorted(failed)
        assert abs(entry.yaw_torque_nm) > 0.1, sorted(failed)      # 0.136 or 0.271 N·m
        assert all(hover[m - 1] == 0.0 for m in failed)
        assert hover.min() >= 0.0 and hover.max() <= X8.rotor.f_max_n
        assert hover.max() == pytest.approx(2.0 * F_HOVER, rel=1e-6), sorted(failed)


def _b_ardupilot() -> np.ndarray:
    out = np.zeros_like(B)
    for motor, servo in enumerate(SERVOS.channels):
        out[:, servo - 1] = B[:, motor]
    return out


def test_yaw_free_factors_give_thrust_roll_pitch_and_no_yaw_command() -> None:
    """Pass, for each of the 18 in ArduPilot's motor order: every yaw factor is 0 and a failed
    motor's four are 0; the throttle factors × F_hover are the yaw-free hover (weight, zero
    roll/pitch torque); a unit roll (pitch) command through the factors gives the nominal
    matrix's roll (pitch) torque per unit and no thrust nor the other tilt torque (1e-9)."""
    b = _b_ardupilot()
    nominal = script_factors(X8, TABLE)[0]
    per_unit = {axis: (b @ np.array(getattr(nominal, axis)))[row]
                for axis, row in (("roll", 1), ("pitch", 2))}
    for entry in ENTRIES.values():
        f = yaw_free_factors(X8, entry, TABLE.nominal)
        assert f.yaw_free and f.yaw == (0.0,) * 8
        assert f.mask == failure_mask(entry.failed, SERVOS)
        for motor in entry.failed:
            k = SERVOS.channels[motor - 1] - 1
            assert (f.roll[k], f.pitch[k], f.throttle[k]) == (0.0, 0.0, 0.0)
        hover = b @ (np.array(f.throttle) * F_HOVER)
        assert hover[:3] == pytest.approx([X8.weight_n, 0.0, 0.0], abs=1e-9 * X8.weight_n)
        for axis, row in (("roll", 1), ("pitch", 2)):
            w = b @ np.array(getattr(f, axis))
            expected = np.zeros(3)
            expected[row] = per_unit[axis]
            assert w[:3] == pytest.approx(expected, abs=1e-9), (sorted(entry.failed), axis)


def _rows(text: str) -> dict[int, str]:
    return {int(m, 16): line for m, line in
            re.findall(r"^  \[0x([0-9A-F]{2})\] = (\{[^}]*\},.*)$", text, flags=re.M)}


def test_the_script_carries_the_yaw_free_entries_and_refuses_the_rest() -> None:
    """Pass: the script has a row for each of the 18 yaw-free masks (marked "(yaw-free)" and
    listed in YAW_FREE), none for the other 68 infeasible combinations (refused by its
    unchanged ``F[mask] == nil`` check), says "loaded yaw-free" for a YAW_FREE mask and counts
    them at boot; without the yaw-free entries (``yaw_free=False``) none of the 18 masks has
    a row."""
    text = lua_script(X8, TABLE)
    rows = _rows(text)
    masks = {f.mask for f in yaw_free_script_factors(X8, TABLE)}
    assert len(masks) == 18
    for mask in masks:
        assert mask in rows and rows[mask].endswith("(yaw-free)"), hex(mask)
        assert f"[0x{mask:02X}] = true" in text
    others = {failure_mask(s, SERVOS) for s in INFEASIBLE} - masks
    assert len(others) == 68 and not others & set(rows)
    assert 'YAW_FREE[mask] and "loaded yaw-free" or "loaded"' in text
    assert "if value ~= mask or F[mask] == nil then" in text
    assert "95 entries (18 yaw-free), nominal loaded" in text
    without = lua_script(X8, TABLE, yaw_free=False)
    assert not masks & set(_rows(without)) and "77 entries (0 yaw-free)" in without
