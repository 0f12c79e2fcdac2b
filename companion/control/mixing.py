"""Offline control mixing for the coaxial X8 (SPEC §6, thesis §5.1.2, Tables 5.2–5.4, eq 5.30).

Owns the lookup table of the multiplexing strategy: for every combination of complete motor
failures leaving at least four motors (C(8,1)+C(8,2)+C(8,3)+C(8,4) = 8+28+56+70 = 162), a
static reallocation solved offline by :class:`~companion.control.allocation.Allocator`, and
the combination's symmetry class. Each entry holds two forms of it:

* the thesis's: per-motor gains ``F'_i = g_i·F_i`` on the nominal hover commands
  (``g_i = 0`` for a failed motor), what Tables 5.2–5.4 and eq 5.30 print; exact at hover only;
* the one the strategy flies with, valid for every virtual input: the affine map
  ``u* = offset + P·v`` (v = [T, τx, τy, τz], N and N·m, FRD; u* per-motor thrust, N), with P
  (8×4) the minimum-norm right inverse (eq 3.80, W = I) of B restricted to the motors free at
  hover — healthy and strictly inside their bounds — and ``offset`` the motors held at a bound
  (with their share of v removed), so that ``B·u* = v`` for every v and the hover commands are
  ``u*`` of the hover wrench. Where the free motors cannot span the four axes (hover on the
  edge of the attainable set, ``controllable`` false) P spans all the healthy motors; where
  even those cannot (two coaxial pairs on opposite arms, e.g. 1&2&5&6: no torque across that
  diagonal) ``u*`` reaches the least-squares closest v. At run
  time this is one 8×4 product and a clip to the bounds (thesis §5.1.2: no solver in flight).

Hover solution. ``F'`` is the bounded minimum-norm allocation (eq 3.79, W = I, bounds eq 3.75) of
the hover wrench ``[m·g, 0, 0, 0]`` with the failed motors at 0 and ``0 ≤ F'_i ≤ f_max``;
``g_i = F'_i / F_hover`` with ``F_hover`` the nominal (all motors healthy) hover thrust. At
hover all nominal commands are equal, so minimising ``Σ F'_i²`` is minimising the change
``Σ (F'_i − F_i)²`` too; it is the objective the thesis used: its eq 5.30 (motor 1 lost:
``F6' = 0.5·F6``, ``F2,4,8' = 1.5·F``, others unchanged) and every printed entry of Tables
5.2–5.4 are this solution without the upper bound. The diagonal gains reproduce the wrench
exactly at hover (equal nominal commands), which is where the thesis defines them.

Feasibility criterion (the thesis's): the hover wrench is reached exactly within the motor
limits. With the Modulo-X8's limits (F_hover = m·g/(8·η_coax) ≈ 2.18 N, f_max = 5 N, so
g ≤ 2.29) this marks infeasible exactly the combinations the thesis marks "no solution" —
each would need a motor at 4·F_hover. Three printed thesis entries (1&3&5, 1&3&7, 1&5&7) put
a motor at 2.5·F_hover = 5.45 N > f_max; ours reach the same wrench with that motor at f_max.
Feasible is not the same as controllable: each entry also records its torque authority at
hover — the largest |τ| reachable along ±x, ±y, ±z (N·m, FRD) with the thrust held at m·g
and the other torques zero. Where the hover solution needs a healthy motor at 0 (e.g. 1&2:
motors 5, 6 off) some authority is 0: the hover is on the edge of the attainable set, and a
disturbance torque that way cannot be rejected. ``controllable`` flags the entries with
authority in all six directions; the thesis does not make this distinction.

Symmetry classes. Two combinations are equivalent when a symmetry of the vehicle maps one onto
the other: a rotation about z_body by a multiple of 90° or a mirror in a vertical plane (the
point group C4v of the square of arms), each carrying a motor to the motor at the image
position whose spin is the image spin (kept by rotations, reversed by mirrors). With the
thesis's numbering a 90° rotation or a diagonal mirror carries a bottom motor to a top one,
so the coaxial top/bottom swap is part of those symmetries (the model gives top and bottom
rotors the same thrust factor), never a symmetry on its own: swapping every pair alone reverses
every spin, which is the mirror image of the vehicle in its rotor plane (it maps the hover
problem to itself with τz negated, but not the vehicle). Under C4v (8 elements) the 162
combinations fall into 27 classes — the thesis's count. Adding the pure swap (16 elements, all
the signed permutations of B's columns that fix the thrust row) would give 21. (The thesis's
tables are not reduced by this symmetry: Table 5.3 prints 1&3&5, 1&3&7 and 1&5&7, one class,
and omits 1&4&8 and 1&5&8, both infeasible; Table 5.4 prints 7 of the 8 feasible quadruples,
three classes, without 1&3&6&8.)

Counts for the Modulo-X8: 76 of the 162 combinations feasible (all 8 single and 28 double
failures, 32 of 56 triples, 8 of 70 quadruples), 34 of them controllable.

Yaw-free entries (not in the data file: derived on demand by :func:`yaw_free_entry`, the same
code for the companion and ``ftc ardupilot-script``). "Infeasible" above means no hover with
roll, pitch *and* yaw control. Of the 86 infeasible combinations, 18 can still hover if yaw is
given up: the healthy motors give the weight with zero roll and pitch torque — the largest
such thrust is 1.147 of the weight for all 18 (four motors at f_max = 2.29·F_hover) — but
not with zero yaw torque as well; the other 68 give at most 0.574 of the weight with zero roll
and pitch torque, so that no allocation can keep them from falling. A yaw-free entry is
made when that thrust margin is at least :data:`YAW_FREE_MIN_MARGIN`; its hover is the
zero-roll/pitch-torque hover with the lowest peak motor (the headroom the flown entries keep,
``companion/control/ardupilot_mixer.py``), and of those the one with the least residual yaw
torque, which then spins the vehicle: yaw is given up.

Regenerate the data file with::

    python -m companion.control.mixing --out companion/control/data/x8_mixing.json
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from companion.control.allocation import Allocator
from companion.model.airframe import Airframe, weighted_pseudo_inverse
from companion.model.params import VehicleParams, load_named_vehicle

#: The vehicle and the smallest number of healthy motors the table covers (thesis §5.1.2).
VEHICLE = "modulo_x8"
MIN_HEALTHY = 4
#: Packaged table, and the command that regenerates it.
DATA_FILE = "data/x8_mixing.json"
COMMAND = "python -m companion.control.mixing"
#: Decimals kept in the file: gains far below the 1e-9 balance tolerance; torque authorities
#: (N·m, from LPs solved to ~1e-7) to the µN·m. Both stable across platforms.
DECIMALS = 12
AUTHORITY_DECIMALS = 6
#: Order of the six torque-authority values.
AUTHORITY_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: The least yaw-free thrust margin (largest thrust with zero roll/pitch torque / weight) that
#: makes an infeasible combination a yaw-free entry: the response policy's default
#: ``min_thrust_margin`` (configs/fdi/motor.toml), 10 % above the weight for climbing and for
#: the roll/pitch control on top of the hover. The 18 combinations that can hover yaw-free at
#: all have 1.147, the other 68 of the 86 infeasible ones 0.574 (module docstring).
YAW_FREE_MIN_MARGIN = 1.1
#: Rows of B kept when yaw is given up: thrust, roll and pitch torque.
YAW_FREE_AXES = 3

# The point group C4v of the square of arms as 2×2 maps of (x, y): rotations by 0°, 90°, 180°
# and 270° about z_body, and the mirrors in the x–z, y–z and the two diagonal planes.
_C4V = tuple(np.array(m, dtype=float) for m in (
    [[1, 0], [0, 1]], [[0, -1], [1, 0]], [[-1, 0], [0, -1]], [[0, 1], [-1, 0]],
    [[1, 0], [0, -1]], [[-1, 0], [0, 1]], [[0, 1], [1, 0]], [[0, -1], [-1, 0]],
))


def combinations(n_motors: int, min_healthy: int = MIN_HEALTHY) -> list[frozenset[int]]:
    """Every set of failed motors (1-based) leaving ≥ ``min_healthy``, by size then order."""
    return [frozenset(c) for k in range(1, n_motors - min_healthy + 1)
            for c in itertools.combinations(range(1, n_motors + 1), k)]


def symmetry_group(airframe: Airframe) -> list[tuple[int, ...]]:
    """Motor permutations of the C4v symmetries: ``perm[i-1]`` is the image of motor ``i``.

    A symmetry ``g`` carries motor i to the motor at ``g·(x_i, y_i)`` whose yaw sign is
    ``det(g)·s_i`` (a mirror reverses spin); ``g`` is skipped if no such motor exists.
    """
    pos = np.column_stack([airframe.x_m, airframe.y_m])
    group = []
    for g in _C4V:
        det = round(np.linalg.det(g))
        perm = []
        for p, s, e in zip(pos, airframe.yaw_sign, airframe.thrust_factor):
            image = [j for j in range(airframe.n_motors)
                     if np.allclose(pos[j], g @ p) and airframe.yaw_sign[j] == det * s
                     and airframe.thrust_factor[j] == e]
            if len(image) != 1:
                break
            perm.append(image[0] + 1)
        else:
            group.append(tuple(perm))
    return group


def symmetry_classes(sets: Sequence[frozenset[int]],
                     group: Sequence[tuple[int, ...]]) -> dict[frozenset[int], int]:
    """Class id (1, 2, … in order of first appearance in ``sets``) of each set under ``group``."""
    ids: dict[tuple[int, ...], int] = {}
    out = {}
    for s in sets:
        rep = min(tuple(sorted(perm[i - 1] for i in s)) for perm in group)
        out[s] = ids.setdefault(rep, len(ids) + 1)
    return out


@dataclass(frozen=True)
class MixingEntry:
    """One failure combination (motors numbered as the thesis, module docstring).

    ``gains``: the thesis form, ``F'_i = gains[i-1]·F_i`` at hover; ``allocation`` (8 rows of
    4, N of motor thrust per N or N·m) and ``offset`` (8, N): the reconfigured allocation
    ``u* = offset + allocation·v``. All three are None when ``feasible`` is false;
    ``torque_authority_nm`` are the largest torques (N·m, FRD) reachable at hover thrust along
    :data:`AUTHORITY_AXES` (None for the nominal entry, whose ``failed`` is empty).
    """

    failed: frozenset[int]
    feasible: bool
    gains: tuple[float, ...] | None
    allocation: tuple[tuple[float, ...], ...] | None
    offset: tuple[float, ...] | None
    symmetry_class: int
    torque_authority_nm: tuple[float, ...] | None

    @property
    def controllable(self) -> bool:
        """Feasible with torque authority in all six directions at hover."""
        return self.torque_authority_nm is not None and min(self.torque_authority_nm) > 0.0

    @cached_property
    def _affine(self) -> tuple[np.ndarray, np.ndarray]:
        if self.allocation is None or self.offset is None:
            raise ValueError(f"no reallocation for failed motors {sorted(self.failed)}")
        return np.array(self.allocation), np.array(self.offset)

    def allocate(self, v: np.ndarray) -> np.ndarray:
        """Per-motor thrusts (N) ``offset + P·v`` for the virtual input ``v`` = [T, τx, τy, τz]
        (N, N·m, FRD), unbounded (see :meth:`allocate_within`)."""
        p, offset = self._affine
        return offset + p @ v

    def allocate_within(self, v: np.ndarray, u_max: float) -> np.ndarray:
        """Per-motor thrusts (N) in [0, ``u_max``] for ``v``: roll and pitch first, then thrust,
        then yaw (ArduPilot's mixer priorities).

        ``u* = offset + P·v`` is linear in each input: with the roll and pitch torques kept, the
        thrust T is moved to the nearest value that keeps every motor within its bounds at zero
        yaw torque, then the yaw torque to the nearest value that still does. When no thrust
        fits the roll and pitch torques, T is the middle of the least-violating range, yaw is
        dropped and the commands are clipped. A few 8-vector operations per call.
        """
        p, offset = self._affine
        base = offset + p[:, 1:3] @ v[1:3]
        lo, hi = _range(base, p[:, 0], u_max)
        fits = lo <= hi
        base = base + p[:, 0] * (min(max(float(v[0]), lo), hi) if fits else 0.5 * (lo + hi))
        if fits:
            lo, hi = _range(base, p[:, 3], u_max)
            base = base + p[:, 3] * min(max(float(v[3]), lo), max(lo, hi))
        return np.clip(base, 0.0, u_max)

    def to_json(self) -> dict:
        return {"failed": sorted(self.failed), "feasible": self.feasible,
                "gains": _listed(self.gains), "class": self.symmetry_class,
                "torque_authority_nm": _listed(self.torque_authority_nm),
                "offset": _listed(self.offset),
                "allocation": (None if self.allocation is None
                               else [list(row) for row in self.allocation])}

    @classmethod
    def from_json(cls, d: dict) -> "MixingEntry":
        def vector(x: list | None) -> tuple[float, ...] | None:
            return None if x is None else tuple(float(v) for v in x)
        allocation = (None if d["allocation"] is None
                      else tuple(tuple(float(v) for v in row) for row in d["allocation"]))
        return cls(frozenset(d["failed"]), bool(d["feasible"]), vector(d["gains"]), allocation,
                   vector(d["offset"]), int(d["class"]), vector(d["torque_authority_nm"]))


def _listed(x: tuple[float, ...] | None) -> list[float] | None:
    return None if x is None else list(x)


def _range(base: np.ndarray, direction: np.ndarray, u_max: float) -> tuple[float, float]:
    """[lo, hi] of x with 0 ≤ base + direction·x ≤ u_max for every motor that x moves
    (lo > hi: no such x)."""
    moving = np.abs(direction) > 1e-12
    b, c = base[moving], direction[moving]
    lo = np.where(c > 0.0, -b, u_max - b) / c
    hi = np.where(c > 0.0, u_max - b, -b) / c
    return float(np.max(lo, initial=-math.inf)), float(np.min(hi, initial=math.inf))


@dataclass(frozen=True)
class MixingTable:
    """The offline mixing lookup table (thesis motor numbers 1–8); ``nominal`` is the
    fault-free allocation (no failed motor, symmetry class 0) in the same affine form."""

    vehicle: str
    inputs_sha256: str
    command: str
    nominal: MixingEntry
    entries: dict[frozenset[int], MixingEntry]

    @classmethod
    def load(cls, path: str | Path | None = None) -> "MixingTable":
        """Read a table written by :func:`main` (default: the packaged X8 table)."""
        source = (resources.files("companion.control").joinpath(DATA_FILE) if path is None
                  else Path(path))
        doc = json.loads(source.read_text(encoding="utf-8"))
        entries = [MixingEntry.from_json(e) for e in doc["entries"]]
        return cls(doc["vehicle"], doc["inputs_sha256"], doc["command"],
                   MixingEntry.from_json(doc["nominal"]), {e.failed: e for e in entries})

    def lookup(self, failed: frozenset[int]) -> MixingEntry:
        """The entry of a set of failed motors; KeyError when the table does not cover it."""
        try:
            return self.entries[frozenset(failed)]
        except KeyError:
            raise KeyError(f"no mixing entry for failed motors {sorted(failed)} (the table "
                           f"covers 1 to {MIN_HEALTHY} failures of motors 1–8)") from None

    @property
    def n_classes(self) -> int:
        return len({e.symmetry_class for e in self.entries.values()})


@dataclass(frozen=True)
class YawFreeEntry:
    """A combination the table marks infeasible that hovers with yaw given up (module
    docstring; motors numbered as the thesis).

    ``hover_n``: per-motor thrust (N, our order; 0 for a failed motor) giving the weight with
    zero roll and pitch torque; ``yaw_torque_nm``: the yaw torque it leaves (N·m, FRD, +
    clockwise seen from above), which nothing counters; ``thrust_margin``: the largest thrust
    with zero roll and pitch torque / weight (≥ :data:`YAW_FREE_MIN_MARGIN`).
    """

    failed: frozenset[int]
    hover_n: tuple[float, ...]
    yaw_torque_nm: float
    thrust_margin: float


def lowest_peak(b_healthy: np.ndarray, wrench: np.ndarray, f_max_n: float) -> float | None:
    """The lowest peak thrust ``p`` (N) over the healthy motors' thrusts f with
    ``b_healthy·f = wrench`` and ``0 ≤ f ≤ p ≤ f_max_n`` (an LP; columns of B for the healthy
    motors, any of its rows), 1e-9 relative above the LP's optimum so that a solver bounded by
    it finds that hover again; None when no such hover exists."""
    rows, n = b_healthy.shape
    # variables [f, p]: minimise p with B·f = wrench, f − p ≤ 0
    x = _linprog(np.r_[np.zeros(n), 1.0], A_ub=np.hstack([np.eye(n), -np.ones((n, 1))]),
                 b_ub=np.zeros(n), A_eq=np.hstack([b_healthy, np.zeros((rows, 1))]),
                 b_eq=wrench, bounds=[(0.0, None)] * n + [(0.0, f_max_n)])
    return None if x is None else min(f_max_n, float(x[-1]) * (1.0 + 1e-9))


def _linprog(c: np.ndarray, **kwargs) -> np.ndarray | None:
    """The solution of a HiGHS LP (:func:`scipy.optimize.linprog`), None if infeasible."""
    res = linprog(c, method="highs", **kwargs)
    return res.x if res.status == 0 else None


def yaw_free_entry(params: VehicleParams, failed: frozenset[int]) -> YawFreeEntry | None:
    """The yaw-free entry of ``failed`` (module docstring), or None when the healthy motors
    give less than :data:`YAW_FREE_MIN_MARGIN` of the weight with zero roll and pitch torque.
    (Defined for any combination; callers ask for the ones the table marks infeasible.)
    Three LPs over the healthy motors' thrusts f (N), with B's thrust, roll and pitch rows
    ``B3`` (eq 3.77) and ``0 ≤ f ≤ f_max`` (eq 3.75): the margin ``max s`` with
    ``B3·f = [s·W, 0, 0]``; the lowest peak ``p`` with ``B3·f = [W, 0, 0]``, ``f ≤ p``; the
    least ``|τz|`` with those and ``f ≤ p``."""
    b = params.effectiveness_matrix()
    healthy = np.array([i + 1 not in failed for i in range(params.n_motors)])
    n = int(healthy.sum())
    b3, yaw = b[:YAW_FREE_AXES, healthy], b[YAW_FREE_AXES, healthy]
    weight, f_max = params.weight_n, params.rotor.f_max_n
    hover = np.r_[weight, np.zeros(YAW_FREE_AXES - 1)]
    none = np.zeros((YAW_FREE_AXES, 1))
    # variables [f, s]: maximise s with B3·f − s·[W, 0, 0] = 0
    x = _linprog(np.r_[np.zeros(n), -1.0], A_eq=np.hstack([b3, -hover[:, None]]),
                 b_eq=np.zeros(YAW_FREE_AXES), bounds=[(0.0, f_max)] * n + [(0.0, None)])
    if x is None or x[-1] < YAW_FREE_MIN_MARGIN:
        return None
    margin = float(x[-1])
    peak = lowest_peak(b3, hover, f_max)
    assert peak is not None, "a margin above 1 has a hover"
    # variables [f, z]: minimise z with B3·f = hover, ±yaw·f − z ≤ 0, 0 ≤ f ≤ peak
    x = _linprog(np.r_[np.zeros(n), 1.0], A_ub=np.vstack([np.r_[yaw, -1.0], np.r_[-yaw, -1.0]]),
                 b_ub=np.zeros(2), A_eq=np.hstack([b3, none]), b_eq=hover,
                 bounds=[(0.0, peak)] * n + [(0.0, None)])
    assert x is not None, "the lowest peak's hover exists"
    f = x[:n]
    # HiGHS meets the equalities to its ~1e-7 tolerance: the least-norm correction over the
    # motors it left running makes B3·f the hover wrench to rounding
    running = f > 1e-9 * f_max
    f[running] += np.linalg.pinv(b3[:, running]) @ (hover - b3 @ f)
    thrusts = np.zeros(params.n_motors)
    thrusts[healthy] = f
    return YawFreeEntry(frozenset(failed), _rounded(thrusts),
                        round(float(b[YAW_FREE_AXES] @ thrusts), DECIMALS) + 0.0,
                        round(margin, AUTHORITY_DECIMALS))


def yaw_free_entries(params: VehicleParams,
                     table: MixingTable) -> dict[frozenset[int], YawFreeEntry]:
    """The yaw-free entry of every combination ``table`` marks infeasible that has one, in
    the table's order."""
    out = {}
    for failed, entry in table.entries.items():
        found = None if entry.feasible else yaw_free_entry(params, failed)
        if found is not None:
            out[failed] = found
    return out


def _torque_authority(b: np.ndarray, weight_n: float, f_max_n: float) -> tuple[float, ...]:
    """Largest torque along each of :data:`AUTHORITY_AXES` at hover thrust (LPs), N·m."""
    n = b.shape[1]
    out = []
    for axis in range(1, 4):
        for sign in (1.0, -1.0):
            # variables [f_1..f_n, t]: maximise t s.t. B·f = [W, 0, 0, 0] + t·sign·e_axis
            column = np.zeros((4, 1))
            column[axis] = -sign
            res = linprog(np.r_[np.zeros(n), -1.0], A_eq=np.hstack([b, column]),
                          b_eq=[weight_n, 0.0, 0.0, 0.0],
                          bounds=[(0.0, f_max_n)] * n + [(None, None)], method="highs")
            if res.status != 0:
                raise RuntimeError(f"torque-authority LP failed: {res.message}")
            out.append(max(0.0, round(float(res.x[-1]), AUTHORITY_DECIMALS)))
    return tuple(out)


def _inputs(params: VehicleParams) -> dict:
    return {"weight_n": params.weight_n, "f_max_n": params.rotor.f_max_n,
            "hover_thrust_n": float(params.hover_thrusts_n()[0]),
            "effectiveness_matrix": params.effectiveness_matrix().tolist()}


def reallocation(b: np.ndarray, hover_n: np.ndarray, healthy: np.ndarray, u_min: np.ndarray,
                 u_max: np.ndarray, wrench: np.ndarray,
                 tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """(P, offset) of the affine allocation ``u* = offset + P·v`` (module docstring).

    ``b`` is B (4×n, per N of thrust; or its first rows, e.g. the 3 of a yaw-free entry, with
    ``wrench`` as long), ``hover_n`` the bounded hover commands (N) reaching
    ``wrench`` ([T, τx, τy, τz], N and N·m), ``healthy`` the usable motors, ``u_min``/``u_max``
    the bounds (N). P (n×rows) is the minimum-norm right inverse of B over the motors free at
    hover (eq 3.80 with W = I), or over all the healthy ones if the free ones have a lower rank.
    """
    margin = tol * (u_max - u_min)
    free = healthy & (hover_n > u_min + margin) & (hover_n < u_max - margin)
    cols = free if np.linalg.matrix_rank(b[:, free]) == b.shape[0] else healthy
    p = np.zeros((b.shape[1], b.shape[0]))
    p[cols] = weighted_pseudo_inverse(b[:, cols])
    return p, hover_n - p @ wrench


def _rounded(x: np.ndarray) -> tuple[float, ...]:
    return tuple(round(float(v), DECIMALS) + 0.0 for v in x)


def _entry(failed: frozenset[int], hover_n: np.ndarray | None, params: VehicleParams,
           allocator: Allocator, symmetry_class: int) -> MixingEntry:
    """The entry of ``failed`` from its bounded hover commands (None: infeasible)."""
    if hover_n is None:
        return MixingEntry(failed, False, None, None, None, symmetry_class, None)
    healthy = np.array([i + 1 not in failed for i in range(params.n_motors)])
    wrench = np.array([params.weight_n, 0.0, 0.0, 0.0])
    b = allocator.b
    p, offset = reallocation(b, hover_n, healthy, allocator.u_min, allocator.u_max, wrench)
    authority = (_torque_authority(b[:, healthy], params.weight_n, params.rotor.f_max_n)
                 if failed else None)
    return MixingEntry(failed, True, _rounded(hover_n / params.hover_thrusts_n()),
                       tuple(_rounded(row) for row in p), _rounded(offset), symmetry_class,
                       authority)


def build_table(params: VehicleParams, command: str) -> MixingTable:
    """Solve every combination of :func:`combinations` for ``params`` (coaxial X8 geometry)."""
    hover = params.hover_thrusts_n()
    if not np.allclose(hover, hover[0]):
        raise ValueError("the thesis's gain form needs equal nominal hover thrusts")
    allocator = Allocator.from_vehicle(params)
    wrench = np.array([params.weight_n, 0.0, 0.0, 0.0])
    sets = combinations(params.n_motors)
    classes = symmetry_classes(sets, symmetry_group(params.airframe))
    entries = {}
    for failed in sets:
        healthy = np.array([i + 1 not in failed for i in range(params.n_motors)])
        result = allocator.allocate(wrench, effectiveness=healthy.astype(float))
        entries[failed] = _entry(failed, result.commands if result.feasible else None, params,
                                 allocator, classes[failed])
    nominal = _entry(frozenset(), hover, params, allocator, 0)
    digest = hashlib.sha256(json.dumps(_inputs(params), sort_keys=True).encode()).hexdigest()
    return MixingTable(params.name, digest, command, nominal, entries)


def to_json(table: MixingTable, params: VehicleParams) -> str:
    """The data file's text: provenance, the inputs used, the classes and the entries."""
    reps: dict[int, list[int]] = {}
    for e in table.entries.values():
        reps.setdefault(e.symmetry_class, sorted(e.failed))
    doc = {
        "description": "Offline control mixing (thesis §5.1.2): F'_i = gains[i-1]·F_i at hover "
                       "(thesis form) and u* = offset + allocation·v for every virtual input "
                       "v = [T, τx, τy, τz]; motors numbered as the thesis; see "
                       "companion/control/mixing.py.",
        "command": table.command,
        "vehicle": table.vehicle,
        "inputs_sha256": table.inputs_sha256,
        "inputs": _inputs(params),
        "symmetry": "C4v (rotations by 90° about z, vertical mirrors; spin kept by rotations, "
                    "reversed by mirrors)",
        "authority_axes": list(AUTHORITY_AXES),
        "classes": [reps[k] for k in sorted(reps)],
        "nominal": table.nominal.to_json(),
        "entries": [e.to_json() for e in table.entries.values()],
    }
    parts = []
    for key, value in doc.items():   # one line per class and per entry, for readable diffs
        if key in ("classes", "entries"):
            rows = ",\n".join("  " + json.dumps(x, ensure_ascii=False) for x in value)
            parts.append(f" {json.dumps(key)}: [\n{rows}\n ]")
        else:
            parts.append(f" {json.dumps(key)}: {json.dumps(value, ensure_ascii=False)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate the mixing table: ``python -m companion.control.mixing --out FILE``."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path, help="JSON file to write")
    parser.add_argument("--vehicle", default=VEHICLE, help="configs/vehicles/NAME.toml (x8 frame)")
    args = parser.parse_args(args_list)
    params = load_named_vehicle(args.vehicle)
    if params.frame != "x8":
        parser.error(f"vehicle {args.vehicle!r} is a {params.frame!r} frame, not a coaxial x8")
    table = build_table(params, shlex.join([*COMMAND.split(), *args_list]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(to_json(table, params), encoding="utf-8")
    feasible = sum(e.feasible for e in table.entries.values())
    print(f"{args.out}: {len(table.entries)} combinations, {feasible} feasible, "
          f"{table.n_classes} symmetry classes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
