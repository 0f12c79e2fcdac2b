"""The offline mixing table in ArduPilot's form (companion/control/ardupilot_mixer.py): the factors
of each entry, the failure-mask encoding, the generated Lua script and parameter file, and the
``ftc ardupilot-script`` command. That the script loads and flies on the real autopilot is
tests/ardupilot/test_octa_mixer.py's."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from companion.app.cli import main
from companion.control.ardupilot_mixer import (DYNAMIC_FRAME_CLASS, LOADED_PARAM, MIX_PARAM,
                                               ArduPilotFactors, ardupilot_factors,
                                               failed_motors, failure_mask, lua_script,
                                               parm_file, script_factors, vehicle_table,
                                               yaw_free_script_factors)
from companion.control.mixing import MixingTable
from companion.model.params import load_named_vehicle

X8 = load_named_vehicle("modulo_x8")
TABLE = MixingTable.load()
SERVOS = X8.servo_map

# AP_MotorsMatrix.cpp setup_octaquad_matrix, MOTOR_FRAME_TYPE_X (ArduCopter 4.7), restated:
# ArduPilot motor n → (angle° clockwise from the nose, yaw factor +1 CCW / −1 CW). add_motor
# gives roll cos(angle + 90°), pitch cos(angle), then normalise_rpy_factors scales each axis to a
# largest magnitude of 0.5; the throttle factor is 1.
OCTAQUAD_X = {1: (45, 1), 2: (-45, -1), 3: (-135, 1), 4: (135, -1),
              5: (-45, 1), 6: (45, -1), 7: (135, 1), 8: (-135, -1)}


def _octaquad_x() -> ArduPilotFactors:
    roll = [math.cos(math.radians(a + 90.0)) for a, _ in OCTAQUAD_X.values()]
    pitch = [math.cos(math.radians(a)) for a, _ in OCTAQUAD_X.values()]
    yaw = [float(y) for _, y in OCTAQUAD_X.values()]
    half = [tuple(0.5 * v / max(map(abs, axis)) for v in axis) for axis in (roll, pitch, yaw)]
    return ArduPilotFactors(0, frozenset(), *half, (1.0,) * 8)


def _b_ardupilot_order() -> np.ndarray:
    """B (4×8, per N of thrust; [T, τx, τy, τz] FRD) with columns in ArduPilot motor order."""
    b = X8.effectiveness_matrix()
    out = np.zeros_like(b)
    for motor, servo in enumerate(SERVOS.channels):
        out[:, servo - 1] = b[:, motor]
    return out


def test_the_nominal_entry_is_arducopters_own_octaquad_x() -> None:
    """Pass: the nominal entry's roll, pitch, yaw and throttle factors per ArduPilot motor equal
    setup_octaquad_matrix's X frame after normalise_rpy_factors, within 1e-12 (so the dynamic
    matrix flies exactly as FRAME_CLASS 4 / FRAME_TYPE 1 until the companion asks)."""
    ours = ardupilot_factors(X8, TABLE.nominal, TABLE.nominal)
    theirs = _octaquad_x()
    for axis in ("roll", "pitch", "yaw", "throttle"):
        assert getattr(ours, axis) == pytest.approx(getattr(theirs, axis), abs=1e-12), axis
    assert ours.mask == 0


def test_a_failed_motors_factors_are_zero() -> None:
    """Pass: in every feasible entry, the four factors of each failed motor (at its ArduPilot
    output) are exactly 0, and every healthy motor has a non-negative throttle factor."""
    factors = script_factors(X8, TABLE)
    assert len(factors) == 77                      # 76 feasible entries and the nominal one
    for f in factors:
        for motor in f.failed:
            k = SERVOS.channels[motor - 1] - 1
            assert (f.roll[k], f.pitch[k], f.yaw[k], f.throttle[k]) == (0.0, 0.0, 0.0, 0.0)
        assert min(f.throttle) >= 0.0


def test_each_entry_produces_the_commanded_axis_only() -> None:
    """Pass, for every feasible entry, with B in ArduPilot's motor order: a unit roll (pitch,
    yaw) command through its factors gives the same torque about that axis as the nominal
    matrix and nothing on the other three axes (1e-9 relative) — or, for the entries whose
    healthy motors cannot span the four axes (6 of the 8 feasible quadruples, e.g. 1&2&5&6:
    two coaxial pairs on opposite arms), the least-squares closest wrench they can give; the throttle
    factors at the nominal hover collective give the weight and no torque. So ArduPilot's tuned
    rate and altitude loops keep their gains after a switch."""
    b = _b_ardupilot_order()
    nominal = ardupilot_factors(X8, TABLE.nominal, TABLE.nominal)
    gains = [b[axis] @ np.array(getattr(nominal, name))
             for axis, name in ((1, "roll"), (2, "pitch"), (3, "yaw"))]
    hover_n = X8.hover_thrusts_n()[0]
    degenerate = 0
    for f in script_factors(X8, TABLE):
        moved = b[:, [k for k in range(8) if (f.roll[k], f.pitch[k], f.yaw[k]) != (0, 0, 0)]]
        reach = moved @ np.linalg.pinv(moved)          # projection onto what they can give
        degenerate += np.linalg.matrix_rank(moved) < 4
        for axis, name, gain in zip((1, 2, 3), ("roll", "pitch", "yaw"), gains):
            wrench = b @ np.array(getattr(f, name))
            expected = np.zeros(4)
            expected[axis] = gain
            assert wrench == pytest.approx(reach @ expected, abs=1e-9 * abs(gain)), (
                sorted(f.failed), name)
        hover = b @ (np.array(f.throttle) * hover_n)
        assert hover == pytest.approx([X8.weight_n, 0.0, 0.0, 0.0], abs=1e-9 * X8.weight_n), \
            sorted(f.failed)
    assert degenerate == 6       # 6 of the 8 feasible quadruples (1&2&5&6, 1&3&6&8, ...): rank 3


def test_an_infeasible_entry_has_no_factors() -> None:
    """Pass: 1&2&3 (Table 5.3 "no solution") raises ValueError naming the motors."""
    with pytest.raises(ValueError, match=r"\[1, 2, 3\]"):
        ardupilot_factors(X8, TABLE.lookup(frozenset({1, 2, 3})), TABLE.nominal)


def test_failure_masks_use_ardupilot_outputs() -> None:
    """Pass: our motors 8 and 1 (SERVO5, SERVO1) are 0x11, the top layer 2, 4, 6, 8 (SERVO6, 7,
    8, 5) is 0xF0; every combination of the table round-trips; a bit no motor has is refused."""
    assert failure_mask({8, 1}, SERVOS) == 0x11
    assert failure_mask({2, 4, 6, 8}, SERVOS) == 0xF0
    for failed in TABLE.entries:
        assert failed_motors(failure_mask(failed, SERVOS), SERVOS) == failed
    with pytest.raises(ValueError, match="0x100"):
        failed_motors(0x100, SERVOS)


def _lua_entries(text: str) -> dict[int, list[float]]:
    rows = re.findall(r"^  \[0x([0-9A-F]{2})\] = \{([^}]*)\},", text, flags=re.M)
    return {int(mask, 16): [float(v) for v in values.split(",")] for mask, values in rows}


def test_the_script_carries_every_feasible_entry_and_the_protocol() -> None:
    """Pass: the Lua table has one row per feasible entry and the nominal one (77) and one
    per yaw-free entry (18, tests/unit/test_yaw_free_mixer.py), keyed by failure mask, no
    other infeasible combination; each row's 32 numbers are the entry's roll,
    pitch, yaw, throttle factors within the 5 decimals written; the script creates FTC_MIX and
    FTC_MIX_LD, resets both at boot, reloads with Motors_dynamic:load_factors under pcall."""
    text = lua_script(X8, TABLE)
    rows = _lua_entries(text)
    factors = {f.mask: f for f in (*script_factors(X8, TABLE),
                                   *yaw_free_script_factors(X8, TABLE))}
    assert sorted(rows) == sorted(factors) and len(rows) == 77 + 18
    infeasible = [failure_mask(s, SERVOS) for s, e in TABLE.entries.items() if not e.feasible]
    assert len(set(infeasible) & set(rows)) == 18
    for mask, values in rows.items():
        f = factors[mask]
        assert values == pytest.approx([*f.roll, *f.pitch, *f.yaw, *f.throttle], abs=5e-6)
    for needle in (f'add_param(71, 1, "{MIX_PARAM[4:]}", 0)', f'Parameter("{LOADED_PARAM}")',
                   "mix:set_and_save(0)", "Motors_dynamic:load_factors(factors(mask))",
                   "pcall(update)", "assert(Motors_dynamic:init(N)"):
        assert needle in text, needle
    assert "collectgarbage" not in text            # not in ArduPilot's Lua sandbox (measured)


def test_the_parameter_file_selects_the_dynamic_matrix() -> None:
    """Pass: FRAME_CLASS 17, SCR_ENABLE 1, a heap above the 129161 bytes the script with its
    yaw-free entries used on the real binary (SCR_DEBUG_OPTS 2; the feasible entries alone:
    112440, 100000 was "not enough mem"), and SERVOk_FUNCTION = 32 + k (Motor k on SERVOk,
    the mask's bit k − 1)."""
    lines = dict(line.split() for line in parm_file(X8).splitlines() if not line.startswith("#"))
    assert lines["FRAME_CLASS"] == str(DYNAMIC_FRAME_CLASS) == "17"
    assert lines["SCR_ENABLE"] == "1" and int(lines["SCR_HEAP_SIZE"]) > 129_161
    assert [lines[f"SERVO{k}_FUNCTION"] for k in range(1, 9)] == [str(32 + k) for k in range(1, 9)]


def test_only_the_x8_has_a_table() -> None:
    """Pass: the Modulo-X8 has the packaged table, the Tarot (a quad) none."""
    assert vehicle_table(X8) is not None
    assert vehicle_table(load_named_vehicle("tarot650")) is None


def test_cli_writes_both_files_and_refuses_a_vehicle_without_a_table(tmp_path: Path,
                                                                     capsys) -> None:
    """Pass: ``ftc ardupilot-script --vehicle modulo_x8 --out DIR`` exits 0 and writes
    DIR/scripts/ftc_mixer.lua (the generated text) and DIR/ftc_mixer.parm; --vehicle tarot650
    exits 2 with one line naming the argument and the allowed vehicle, writing nothing."""
    assert main(["ardupilot-script", "--vehicle", "modulo_x8", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "scripts" / "ftc_mixer.lua").read_text() == lua_script(X8, TABLE)
    assert (tmp_path / "ftc_mixer.parm").read_text() == parm_file(X8)
    other = tmp_path / "quad"
    assert main(["ardupilot-script", "--vehicle", "tarot650", "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--vehicle tarot650" in err[0] and "modulo_x8" in err[0]
    assert not other.exists()


def test_the_hover_point_leaves_arducopter_headroom() -> None:
    """Pass: in every feasible entry the throttle factors (hover thrust / nominal hover thrust)
    peak at ≤ 2.0 and never above the thesis's own hover gains' peak (which reach f_max =
    2.29·F_hover in 8 triples, e.g. 2&4&8, where ArduPilot's mixer has no headroom left); where
    the hover solution is unique (1&8: motors 2, 4, 5, 7 at 2×) they are the thesis's gains; a
    single failure peaks at 4/3 (the thesis: 1.5)."""
    for f in script_factors(X8, TABLE)[1:]:
        gains = TABLE.entries[f.failed].gains
        assert max(f.throttle) <= min(2.0, max(gains)) + 1e-6, sorted(f.failed)
    assert max(TABLE.lookup(frozenset({2, 4, 8})).gains) == pytest.approx(2.294, abs=1e-3)
    pair = ardupilot_factors(X8, TABLE.lookup(frozenset({1, 8})), TABLE.nominal)
    assert SERVOS.from_servo(pair.throttle) == pytest.approx(
        TABLE.lookup(frozenset({1, 8})).gains, abs=1e-9)
    single = ardupilot_factors(X8, TABLE.lookup(frozenset({8})), TABLE.nominal)
    assert max(single.throttle) == pytest.approx(4.0 / 3.0, abs=1e-6)
