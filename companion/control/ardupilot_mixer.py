"""The offline mixing table inside ArduPilot's mixer: a generated Lua dynamic-matrix script.

This module owns the translation of :class:`~companion.control.mixing.MixingTable` (thesis
§5.1.2, Tables 5.2–5.4, eq 5.30; motors numbered as the thesis) into ArduPilot's motor-factor
form, the failure-mask encoding the companion and the script share, and the text of the two
files ``ftc ardupilot-script`` writes: ``scripts/ftc_mixer.lua`` and ``ftc_mixer.parm``.

**ArduPilot's mixer** (``AP_MotorsMatrix::output_armed_stabilizing``, checked against
ArduPilot's source): per motor k the normalised thrust command is
``throttle·T_k + scale·(roll·R_k + pitch·P_k + yaw·Y_k)`` in [0, 1], with roll, pitch, yaw
the rate controllers' normalised outputs (FRD: +roll right side down, +pitch nose up, +yaw
clockwise seen from above) and ``throttle`` the collective. A built-in frame normalises
each of R, P, Y to a largest magnitude of 0.5 (``normalise_rpy_factors``) with T = 1; the
scripting dynamic matrix (FRAME_CLASS 17, ``AP_MotorsMatrix_Scripting_Dynamic::load_factors``)
copies the four arrays as given, no normalisation, and may be reloaded in flight.

**The factors of an entry** (the table's failed set and healthy motors; our allocation
``u* = offset + P·v``, v = [T, τx, τy, τz], N and N·m, FRD; :mod:`companion.control.mixing`):

* throttle: ``F_i / F_hover`` of the entry's *headroom* hover — of all the motor thrusts that
  give the hover wrench ``[m·g, 0, 0, 0]`` with the healthy motors, those with the lowest
  peak (an LP), and of those the minimum-norm one (the table's bounded allocation with that
  peak as the bound). The thesis's own hover gains (Tables 5.2–5.4, eq 5.30: minimum norm)
  put a motor at f_max = 2.29·F_hover in 8 triples (e.g. 2&4&8); ArduPilot's mixer has no
  headroom left on such a motor, and the octa-quad of ArduPilot SITL gives at most ≈ 2.07·its
  hover thrust (MOT_THST_HOVER 0.48, MOT_THST_EXPO 0): on 2&4&8 with the thesis's gains it fell
  2.3 m when the fourth top motor failed (README "Octorotor FTC on ArduPilot"). The headroom
  hover's peak is 2.0·F_hover in every feasible entry (1.33 for single failures, where the
  thesis has 1.5: the lowest peak idles the failed motor's diagonal opposite in the other
  layer, e.g. 3 for 8 — measured better on ArduPilot SITL all the same, SERVO5 then SERVO1
  0.34 m against 0.40 m with the thesis's gains); it equals the thesis's gains wherever the
  hover solution is unique (e.g. 1&8: four motors at 2×);
* roll, pitch, yaw: the τx, τy, τz columns of the entry's reallocation P about that hover
  point (:func:`companion.control.mixing.reallocation`: the minimum-norm right inverse over
  the motors free there), each multiplied by the scale that makes the *nominal* entry's column
  peak at 0.5. One scale per axis for every entry keeps the torque per unit of ArduPilot's
  rate-controller output the same after a reconfiguration, so its tuned gains stay right.

At the collective that hovers the nominal vehicle, the motors give exactly the headroom hover;
any roll, pitch or yaw command adds exactly that torque (the least-squares closest where the
healthy motors cannot span the axes: 6 of the 8 feasible quadruples). A failed motor's four
factors are 0. (``offset`` has no place in ArduPilot's linear mixer and is not needed: the
throttle factors carry the hover point.)

**Yaw-free entries** (:func:`companion.control.mixing.yaw_free_entry`: 18 of the table's 86
infeasible combinations, e.g. 1&4&5): throttle ``F_i / F_hover`` of the entry's yaw-free hover
(the weight with zero roll and pitch torque at the lowest peak, 2.0·F_hover on four motors,
one per arm), roll and pitch the τx, τy columns of the reallocation of B's thrust, roll and
pitch rows about it (scaled as above), **yaw factors 0**: at that hover no motor can move to
lessen the residual yaw torque without going above the peak (the yaw-free hover already has
the least residual at that peak), so a yaw column would only spend roll/pitch headroom; the
vehicle spins and ArduPilot's yaw controller has nothing to act on. The companion asks for
such an entry together with its LAND (:mod:`companion.app.motor_guard`).

**Failure mask** (the protocol): bit k−1 set = ArduPilot motor k failed, where ArduPilot motor
k is the SERVO output with function "Motor k" (``ftc_mixer.parm`` sets SERVOk_FUNCTION =
32 + k, so it is SERVOk); our motor i is ArduPilot motor ``servo_channels[i−1]``
(``configs/vehicles/NAME.toml [ardupilot]``). 0 is the nominal matrix.

**The script** (its header repeats this): it creates ``FTC_MIX`` (the combination requested,
a failure mask, set by the companion with PARAM_SET) and ``FTC_MIX_LD`` (the combination
loaded, written by the script) with ``param:add_table`` / ``param:add_param``; at boot it
loads the nominal matrix and sets both to 0 (a request stored by a previous flight is never
applied); every :data:`PERIOD_MS` it reads FTC_MIX and, when it changed, loads that entry's
factors (``Motors_dynamic:load_factors``), sets FTC_MIX_LD and says
``FTC mix 0x11 loaded (off 1,5)`` (STATUSTEXT), or refuses a mask it has no entry for
(``FTC mix 0x07 refused ...``, the loaded matrix kept); a yaw-free entry says so:
``FTC mix 0x45 loaded yaw-free (off 1,3,7)``. Its update runs under ``pcall``.

Regenerate (e.g. for SITL)::

    ftc ardupilot-script --vehicle modulo_x8 --out DIR
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.control.allocation import Allocator
from companion.control.mixing import (VEHICLE, YAW_FREE_AXES, MixingEntry, MixingTable,
                                      YawFreeEntry, lowest_peak, reallocation,
                                      yaw_free_entries)
from companion.model.params import VehicleParams
from companion.model.servo_map import ServoMap

#: ArduPilot's FRAME_CLASS of the scripting dynamic matrix (AP_Motors_Class::MOTOR_FRAME_DYNAMIC_SCRIPTING_MATRIX)
DYNAMIC_FRAME_CLASS = 17
#: SERVOn_FUNCTION of "Motor 1" (SRV_Channel::k_motor1); Motor k is 32 + k
MOTOR1_FUNCTION = 33
#: the script's parameters: requested and loaded failure masks (module docstring)
MIX_PARAM, LOADED_PARAM = "FTC_MIX", "FTC_MIX_LD"
#: the script's AP_Param dynamic table key (0–200, distinct from other scripts' tables)
PARAM_TABLE_KEY = 71
#: how often the script reads FTC_MIX (ms)
PERIOD_MS = 50
#: file names written under ``--out``
SCRIPT_PATH, PARM_PATH = Path("scripts") / "ftc_mixer.lua", Path("ftc_mixer.parm")
#: decimals of the factors in the script (ArduPilot stores them as float32)
DECIMALS = 5
#: AP_Scripting's heap (bytes): on ArduCopter 4.7 SITL the script's largest use (SCR_DEBUG_OPTS
#: 2) is 129161 bytes with its 18 yaw-free entries, 112440 without them (then 120000 fitted
#: and 100000 did not: README "Octorotor FTC on ArduPilot")
SCRIPT_HEAP_BYTES = 204800


@dataclass(frozen=True)
class ArduPilotFactors:
    """One mixing entry in ArduPilot's form: the failure mask, the failed motors (thesis
    numbering), the four factors per ArduPilot motor (index k−1 = Motor k, normalised) and
    whether it is a yaw-free entry (its yaw factors all 0, module docstring)."""

    mask: int
    failed: frozenset[int]
    roll: tuple[float, ...]
    pitch: tuple[float, ...]
    yaw: tuple[float, ...]
    throttle: tuple[float, ...]
    yaw_free: bool = False


def vehicle_table(vehicle: VehicleParams) -> MixingTable | None:
    """The packaged offline mixing table when it is ``vehicle``'s (the Modulo-X8), else None."""
    return MixingTable.load() if vehicle.name == VEHICLE and vehicle.frame == "x8" else None


def failure_mask(failed: Iterable[int], servo_map: ServoMap) -> int:
    """The mask of our failed motors (1-based, thesis numbering): bit ``servo − 1`` each."""
    mask = 0
    for motor in failed:
        mask |= 1 << (servo_map.channels[motor - 1] - 1)
    return mask


def failed_motors(mask: int, servo_map: ServoMap) -> frozenset[int]:
    """Our motors (1-based) a failure mask names; ValueError for a bit no motor of ours has."""
    known = failure_mask(range(1, len(servo_map.channels) + 1), servo_map)
    if mask < 0 or mask & ~known:
        raise ValueError(f"failure mask 0x{mask:X} names outputs outside 0x{known:X}")
    return frozenset(i + 1 for i, c in enumerate(servo_map.channels) if mask >> (c - 1) & 1)


def headroom_hover(vehicle: VehicleParams, failed: frozenset[int]) -> np.ndarray | None:
    """Per-motor thrusts (N, our order) of the headroom hover of ``failed`` (module
    docstring), or None when no hover within f_max exists."""
    b = vehicle.effectiveness_matrix()
    healthy = np.array([i + 1 not in failed for i in range(vehicle.n_motors)])
    wrench = np.array([vehicle.weight_n, 0.0, 0.0, 0.0])
    bound = lowest_peak(b[:, healthy], wrench, vehicle.rotor.f_max_n)
    if bound is None:
        return None
    result = Allocator(b, 0.0, bound).allocate(wrench, effectiveness=healthy.astype(float))
    return result.commands if result.feasible else None


def _scales(nominal: MixingEntry) -> np.ndarray:
    """Per torque axis (τx, τy, τz) the factor that makes the nominal column peak at 0.5."""
    p = np.array(nominal.allocation)
    return 0.5 / np.max(np.abs(p[:, 1:]), axis=0)


def ardupilot_factors(vehicle: VehicleParams, entry: MixingEntry,
                      nominal: MixingEntry) -> ArduPilotFactors:
    """``entry``'s factors in ``vehicle``'s ArduPilot motor order (module docstring);
    ValueError when the table marks it infeasible."""
    hover = headroom_hover(vehicle, entry.failed) if entry.feasible else None
    if hover is None:
        raise ValueError(f"no reallocation for failed motors {sorted(entry.failed)}")
    return _factors(vehicle, entry.failed, hover, nominal, axes=4)


def yaw_free_factors(vehicle: VehicleParams, entry: YawFreeEntry,
                     nominal: MixingEntry) -> ArduPilotFactors:
    """A yaw-free entry's factors in ``vehicle``'s ArduPilot motor order (module docstring)."""
    return _factors(vehicle, entry.failed, np.array(entry.hover_n), nominal,
                    axes=YAW_FREE_AXES)


def _factors(vehicle: VehicleParams, failed: frozenset[int], hover: np.ndarray,
             nominal: MixingEntry, axes: int) -> ArduPilotFactors:
    """The factors about ``hover`` (N per motor, our order) with ``failed`` motors: throttle
    ``hover / F_hover``, torque columns of the reallocation over B's first ``axes`` rows
    (4: thrust, roll, pitch, yaw; :data:`YAW_FREE_AXES`: yaw given up, its factors 0) on the
    nominal per-axis scale (module docstring)."""
    n = vehicle.n_motors
    healthy = np.array([i + 1 not in failed for i in range(n)])
    wrench = np.r_[vehicle.weight_n, np.zeros(axes - 1)]
    p, _ = reallocation(vehicle.effectiveness_matrix()[:axes], hover, healthy, np.zeros(n),
                        np.full(n, vehicle.rotor.f_max_n), wrench)
    torque = p[:, 1:] * _scales(nominal)[:axes - 1]
    yaw = (np.zeros(n),) if axes < 4 else ()
    servo_map = vehicle.servo_map
    columns = [servo_map.to_servo(np.round(col, 12) + 0.0)
               for col in (*torque.T, *yaw, hover / vehicle.hover_thrusts_n())]
    return ArduPilotFactors(failure_mask(failed, servo_map), failed, *columns,
                            yaw_free=axes < 4)


def script_factors(vehicle: VehicleParams, table: MixingTable) -> list[ArduPilotFactors]:
    """The nominal entry, then every feasible entry of ``table`` in the table's order."""
    nominal = table.nominal
    return [ardupilot_factors(vehicle, e, nominal)
            for e in (nominal, *table.entries.values()) if e.feasible]


def yaw_free_script_factors(vehicle: VehicleParams,
                            table: MixingTable) -> list[ArduPilotFactors]:
    """Every yaw-free entry of ``table``'s infeasible combinations, in the table's order."""
    return [yaw_free_factors(vehicle, e, table.nominal)
            for e in yaw_free_entries(vehicle, table).values()]


def _number(x: float) -> str:
    text = f"{x:.{DECIMALS}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def lua_script(vehicle: VehicleParams, table: MixingTable, *, yaw_free: bool = True) -> str:
    """The text of ``scripts/ftc_mixer.lua`` for ``vehicle`` (module docstring); ``yaw_free``
    False leaves the yaw-free entries out (the script then refuses those masks, as before
    they existed: the comparison flight of tests/ardupilot/test_octa_mixer.py)."""
    servo_map = vehicle.servo_map
    n = max(servo_map.channels)
    rows = []
    degraded = yaw_free_script_factors(vehicle, table) if yaw_free else []
    for f in (*script_factors(vehicle, table), *degraded):
        values = ",".join(_number(v) for v in (*f.roll, *f.pitch, *f.yaw, *f.throttle))
        failed = ",".join(map(str, sorted(f.failed))) or "none"
        kind = " (yaw-free)" if f.yaw_free else ""
        rows.append(f"  [0x{f.mask:02X}] = {{{values}}},  -- our motors failed: {failed}{kind}")
    marks = "".join(f"[0x{f.mask:02X}] = true, " for f in degraded)
    return _LUA.format(vehicle=vehicle.name, n=n, count=len(rows), free=len(degraded),
                       yaw_free=f"{{{marks.rstrip(', ')}}}", key=PARAM_TABLE_KEY,
                       period=PERIOD_MS, mix=MIX_PARAM, loaded=LOADED_PARAM,
                       prefix=MIX_PARAM.split("_")[0] + "_",
                       mix_suffix=MIX_PARAM.split("_", 1)[1],
                       loaded_suffix=LOADED_PARAM.split("_", 1)[1],
                       entries="\n".join(rows))


def parm_file(vehicle: VehicleParams) -> str:
    """The text of ``ftc_mixer.parm``: the dynamic frame, scripting, the motor outputs."""
    n = max(vehicle.servo_map.channels)
    lines = [f"# ftc_mixer.parm for {vehicle.name}: ArduPilot's mixer from the FTC script "
             "scripts/ftc_mixer.lua",
             "# (generated by `ftc ardupilot-script`; companion/control/ardupilot_mixer.py).",
             "# The dynamic scripting matrix: the script defines the motors and their factors.",
             f"FRAME_CLASS {DYNAMIC_FRAME_CLASS}",
             "# Lua scripts from ./scripts (APM/scripts on an SD card), and their heap (bytes).",
             "SCR_ENABLE 1",
             f"SCR_HEAP_SIZE {SCRIPT_HEAP_BYTES}",
             "# Motor k on SERVOk: bit k-1 of FTC_MIX / FTC_MIX_LD."]
    lines += [f"SERVO{k}_FUNCTION {MOTOR1_FUNCTION + k - 1}" for k in range(1, n + 1)]
    return "\n".join(lines) + "\n"


def write_files(vehicle: VehicleParams, table: MixingTable, out: Path, *,
                yaw_free: bool = True) -> tuple[Path, Path]:
    """Write the script (``yaw_free``: :func:`lua_script`'s) and the parameter file under
    ``out``; their paths."""
    if vehicle.frame != "x8" or table.vehicle != vehicle.name:
        raise ValueError(f"the mixing table is {table.vehicle!r}'s (x8); vehicle "
                         f"{vehicle.name!r} is a {vehicle.frame!r} frame")
    script, parm = out / SCRIPT_PATH, out / PARM_PATH
    script.parent.mkdir(parents=True, exist_ok=True)
    script.write_text(lua_script(vehicle, table, yaw_free=yaw_free), encoding="utf-8")
    parm.write_text(parm_file(vehicle), encoding="utf-8")
    return script, parm


_LUA = """\
-- ftc_mixer.lua: the thesis's offline mixing table (ch5, Tables 5.2-5.4) for {vehicle} as
-- ArduPilot's dynamic motor matrix (FRAME_CLASS 17). GENERATED by `ftc ardupilot-script`
-- (companion/control/ardupilot_mixer.py) from companion/control's table: do not edit.
--
-- Protocol with the companion (ftc run):
--   {mix}    requested combination: bit k-1 set = ArduPilot motor k (SERVOk) failed; 0 = nominal.
--              Set by the companion with PARAM_SET.
--   {loaded} the combination loaded, same encoding; written by this script only.
-- At boot: the nominal matrix, {mix} = {loaded} = 0 (a request stored by an earlier flight is
-- never applied). Every {period} ms: if {mix} changed, load its entry's factors
-- (Motors_dynamic:load_factors) and set {loaded}, with the STATUSTEXT "FTC mix 0x11 loaded
-- (off 1,5)"; a mask with no entry is refused ("FTC mix 0x.. refused") and the loaded matrix
-- kept. A script that never hears from the companion stays on the nominal matrix.
-- Yaw-free entries (YAW_FREE; combinations with no hover under yaw control): thrust, roll and
-- pitch only, yaw factors 0, "FTC mix 0x45 loaded yaw-free (off 1,3,7)".
-- Factors per entry: roll[1..{n}], pitch[1..{n}], yaw[1..{n}], throttle[1..{n}] (ArduPilot motor order).

local N = {n}
local PERIOD_MS = {period}
local F = {{
{entries}
}}
local YAW_FREE = {yaw_free}

assert(param:add_table({key}, "{prefix}", 2), "FTC: parameter table {prefix} not created")
assert(param:add_param({key}, 1, "{mix_suffix}", 0), "FTC: {mix} not created")
assert(param:add_param({key}, 2, "{loaded_suffix}", 0), "FTC: {loaded} not created")
local mix = Parameter("{mix}")
local loaded = Parameter("{loaded}")

local function factors(mask)
  local e = F[mask]
  local t = motor_factor_table()
  for k = 0, N - 1 do
    t:roll(k, e[k + 1])
    t:pitch(k, e[N + k + 1])
    t:yaw(k, e[2 * N + k + 1])
    t:throttle(k, e[3 * N + k + 1])
  end
  return t
end

local function off(mask)
  local out = {{}}
  for k = 1, N do
    if (mask >> (k - 1)) & 1 == 1 then out[#out + 1] = tostring(k) end
  end
  return table.concat(out, ",")
end

for k = 0, N - 1 do
  Motors_dynamic:add_motor(k, k + 1)
end
Motors_dynamic:load_factors(factors(0))
assert(Motors_dynamic:init(N), "FTC: Motors_dynamic:init failed")
motors:set_frame_string("FTC mixer {vehicle}")
mix:set_and_save(0)
loaded:set(0)
local current, requested = 0, 0
gcs:send_text(6, "FTC mix: {count} entries ({free} yaw-free), nominal loaded")

local function update()
  local value = mix:get()
  if value == requested then return end
  requested = value
  local mask = math.floor(value)
  if value ~= mask or F[mask] == nil then
    gcs:send_text(4, string.format("FTC mix %g refused: not in table, 0x%02X kept", value, current))
    return
  end
  Motors_dynamic:load_factors(factors(mask))
  current = mask
  loaded:set(mask)
  local which = mask == 0 and "nominal" or ("off " .. off(mask))
  local how = YAW_FREE[mask] and "loaded yaw-free" or "loaded"
  gcs:send_text(5, string.format("FTC mix 0x%02X %s (%s)", mask, how, which))
end

local function protected()
  local ok, err = pcall(update)
  if not ok then gcs:send_text(3, "FTC mix error: " .. tostring(err)) end
  return protected, PERIOD_MS
end

return protected, PERIOD_MS
"""
