"""Weighted average voter with soft threshold over the three perception branches (SPEC §7).

This module owns the vote: for each voted quantity (x, y, z, φ, θ, ψ, and the horizontal
distance on which horizontal faults are judged, thesis Fig 6.13) it computes the agreement
indicators s12, s13, s23 of the branches B1 = KF1, B2 = KF2, B3 = DM (thesis eq 6.1), their
weights (eq 6.2) and the voted value (eq 6.3), and raises an alarm when no branch carries
weight. It also owns the angle arithmetic every other perception module uses
(:func:`weighted_mean`, :func:`mean_pose`; angles are wrapped by
:func:`companion.model.frames.wrap_pi`).

Poses are 6-vectors ``[x, y, z, φ, θ, ψ]``: NED position in m, Euler ZYX angles in rad.

Angles. A difference of two angles is wrapped to (−π, π] before its absolute value is used as
a distance. The weighted mean of angles is taken *around a reference*: the input of the
heaviest module is the reference r, and ``mean = wrap(r + Σ w_i·wrap(x_i − r) / Σ w_i)``.
When the inputs lie within a half-turn of r this is exactly the linear weighted mean of the
unwrapped angles (so 179° and −179° average to 180°, not 0°), it keeps eq 6.3's behaviour of
a convex combination, and it is continuous across ±π. (A circular mean atan2(Σw sin, Σw cos)
would also be continuous, but is not the weighted average of eq 6.3 for spread inputs.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from companion.estimation.perception_config import ANGULAR_QUANTITIES, SoftThreshold, VoterConfig
from companion.model.frames import wrap_pi as wrap_angle

#: The three voted modules, in the order of the indices of s_ij (1 = KF1, 2 = KF2, 3 = DM).
MODULES = ("B1", "B2", "DM")
#: Layout of a pose vector: the scalar quantity voted at each index.
POSE = ("x", "y", "z", "roll", "pitch", "yaw")
#: True at the angular entries of a pose vector.
POSE_ANGULAR = tuple(name in ANGULAR_QUANTITIES for name in POSE)
#: Pose indices each voted quantity is made of; ``horizontal`` is the (x, y) position.
QUANTITY_INDICES: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {**{name: (i,) for i, name in enumerate(POSE)}, "horizontal": (0, 1)}
)
_PAIRS = ((0, 1), (0, 2), (1, 2))


def weighted_mean(values: Sequence[float], weights: Sequence[float], angular: bool) -> float:
    """Weighted mean Σ w_i x_i / Σ w_i (eq 6.3); for angles around the heaviest input (see top).

    ``weights`` are ≥ 0 with a positive sum.
    """
    total = float(sum(weights))
    if not angular:
        return sum(w * x for w, x in zip(weights, values)) / total
    ref = values[max(range(len(values)), key=lambda i: weights[i])]
    offset = sum(w * wrap_angle(x - ref) for w, x in zip(weights, values)) / total
    return wrap_angle(ref + offset)


def mean_pose(poses: Sequence[np.ndarray], weights: Sequence[float] | None = None) -> np.ndarray:
    """Entry-wise (weighted) mean of pose vectors, angle-aware on φ, θ, ψ."""
    w = [1.0] * len(poses) if weights is None else list(weights)
    return np.array([
        weighted_mean([float(p[i]) for p in poses], w, angular)
        for i, angular in enumerate(POSE_ANGULAR)
    ])


@dataclass(frozen=True)
class VoterInputs:
    """One cycle's poses of the three branches; ``active`` False excludes a dropped branch.

    A dropped branch (recovery Sol2) still gets its agreement indicators computed, for
    comparison, but carries no weight, and k in eq 6.2 counts the active branches only.
    """

    b1: np.ndarray
    b2: np.ndarray
    dm: np.ndarray
    active: tuple[bool, bool, bool] = (True, True, True)

    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (self.b1, self.b2, self.dm)


@dataclass(frozen=True)
class Agreement:
    """Agreement indicators of one quantity (eq 6.1): 1 = KF1, 2 = KF2, 3 = DM."""

    s12: float
    s13: float
    s23: float


@dataclass(frozen=True)
class QuantityVote:
    """The vote on one quantity.

    ``value`` holds one number per pose index of the quantity (``QUANTITY_INDICES``): one for
    x … ψ, two (x, y) for ``horizontal``. ``weights`` are w_B1, w_B2, w_DM (eq 6.2).
    ``alarm``: Σw = 0 this cycle, ``value`` is the last trusted one.
    """

    value: tuple[float, ...]
    agreement: Agreement
    weights: tuple[float, float, float]
    alarm: bool


@dataclass(frozen=True)
class VoterOutput:
    """One cycle of the voter: the voted pose and the vote of every quantity.

    ``pose`` is assembled from the per-axis votes x … ψ; the ``horizontal`` vote only serves
    to judge horizontal faults (and offers a jointly voted (x, y) in ``votes``).
    ``alarm`` is True when any quantity raised one.
    """

    pose: np.ndarray
    votes: Mapping[str, QuantityVote]
    alarm: bool

    @property
    def agreements(self) -> Mapping[str, Agreement]:
        """The indicators of every quantity: the detector's input."""
        return {name: vote.agreement for name, vote in self.votes.items()}


class Voter:
    """Weighted average voter with soft threshold (thesis §6.2, eqs 6.1–6.3; SPEC §7).

    Stateful only for the last trusted value of each quantity (kept when Σw = 0). If Σw = 0
    before any trusted value exists (first cycle), the plain mean of the active inputs is
    output, with the alarm raised.
    """

    def __init__(self, config: VoterConfig) -> None:
        self._thresholds: Mapping[str, SoftThreshold] = config.thresholds
        self._last: dict[str, tuple[float, ...]] = {}

    def step(self, inputs: VoterInputs) -> VoterOutput:
        if sum(inputs.active) < 2:
            raise ValueError("the voter needs at least two active branches")
        poses = [[float(v) for v in p] for p in inputs.poses()]
        votes = {
            name: self._vote(name, [tuple(p[i] for i in idx) for p in poses], inputs.active)
            for name, idx in QUANTITY_INDICES.items()
        }
        pose = np.array([votes[name].value[0] for name in POSE])
        return VoterOutput(pose, MappingProxyType(votes), any(v.alarm for v in votes.values()))

    def _vote(self, name: str, values: list[tuple[float, ...]],
              active: tuple[bool, bool, bool]) -> QuantityVote:
        angular = name in ANGULAR_QUANTITIES
        threshold = self._thresholds[name]
        s = {}
        for i, j in _PAIRS:
            diff = [a - b for a, b in zip(values[i], values[j])]
            if angular:
                diff = [wrap_angle(d) for d in diff]
            s[i, j] = s[j, i] = threshold.agreement(math.hypot(*diff))
        # eq 6.2 over the k active modules; a dropped module weighs 0.
        k = sum(active)
        w = [
            sum(s[i, j] for j in range(3) if j != i and active[j]) / (k - 1) if active[i] else 0.0
            for i in range(3)
        ]
        weights = (w[0], w[1], w[2])
        alarm = sum(weights) == 0.0
        if alarm:
            # Σw = 0: keep the last trusted value; before any, the plain mean of active inputs.
            fallback = [1.0 if a else 0.0 for a in active]
            value = self._last.get(name) or self._mean(values, fallback, angular)
        else:
            value = self._mean(values, weights, angular)  # eq 6.3
            self._last[name] = value
        agreement = Agreement(s12=s[0, 1], s13=s[0, 2], s23=s[1, 2])
        return QuantityVote(value, agreement, weights, alarm)

    @staticmethod
    def _mean(values: list[tuple[float, ...]], weights: Sequence[float],
              angular: bool) -> tuple[float, ...]:
        return tuple(
            weighted_mean([v[c] for v in values], weights, angular) for c in range(len(values[0]))
        )
