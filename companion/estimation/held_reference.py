"""Which of two redundant sensors moved: a reference held across their disagreement.

This module owns :class:`HeldReference`, the isolation reference of the detector's residual
path (detector.py) for the sensors whose fault the one-step dynamic model cannot isolate: the
lidars, the accelerometers and the gyros (Table 6.3's z, ẍ ÿ and φ̇ θ̇).

Why. The DM predicts one step ahead *from the voter's previous output* (SPEC §7), so while two
branches drift apart it sits on the vote, between them, one step further along the vote's own
motion — toward the branch that moves, the faulty one (measured: a lidar1 drift of 0.58 m/s put
the DM 0.2 m from lidar1 and 1.0 m from the healthy lidar2 when the residual confirmed; a gyro1
offset of 0.1 rad/s put the DM's roll 0.6° from B1's and 3.6° from B2's, truth with B2). Its
distance to each sensor then names the healthy one. What the DM does know without the vote is
how the motion *changes* — eq 2.24's torques and forces of the motor commands — and an absolute
rate sensor (GNSS vertical velocity, where the receiver's message carries one) knows how the
height changes. So the reference is:

* while the two sensors agree — the norm of the difference of this cycle's readings at most
  ``hold_fraction`` × the residual's threshold (Table 6.3) — the mean of their readings;
* from the cycle they stop agreeing, *held*: the last mean (of readings that agreed, so a step
  on one sensor is not half in it) plus the change the independent
  source predicts each cycle (``change``: the DM's angular acceleration × dt for the gyros, the
  change of its specific force for the accelerometers, −v_z·dt of the GNSS velocity for the
  lidar heights — 0 over MAVLink: GPS_RAW_INT and GPS2_RAW carry no vertical velocity, so the
  height reference is held constant, right for the missions' level flight, wrong in a climb or
  descent, measured in the README's confusion campaign) — for at most ``max_hold_s`` (the prediction's error grows with time; after
  that the reference says nothing until the sensors agree again).

Each sensor's deviation is its reading less the reference, filtered into the residual's own
statistic (detector.py :class:`ResidualFilter`: its time constant, mean or RMS). The faulty sensor is the one that left the held reference: at the hold,
each sensor is hold_fraction/2 of the threshold from it; afterwards the healthy one stays there
(plus the prediction's error), the faulty one carries the whole of the fault.
"""

from __future__ import annotations

import math

import numpy as np

from companion.estimation.detector import ResidualFilter


class HeldReference:
    """The reference of one residual kind (module docstring); one :meth:`update` per cycle."""

    def __init__(self, threshold: float, tau_s: float, hold_fraction: float,
                 max_hold_s: float, rms: bool) -> None:
        """``threshold``: the residual's Table 6.3 threshold (SI); ``tau_s``: its low-pass time
        constant (s, 0 = unfiltered) and ``rms`` its statistic (:class:`ResidualFilter`);
        ``hold_fraction`` ∈ (0, 1]: the reference is held when
        this cycle's readings differ by more than this fraction of the threshold (unfiltered: a
        low-passed difference would cross it only after the step is in the mean);
        ``max_hold_s`` (s)."""
        self._hold_above = hold_fraction * threshold
        self._max_hold_s = max_hold_s
        self._errors = (ResidualFilter(tau_s, rms), ResidualFilter(tau_s, rms))
        self._reference: np.ndarray | None = None
        self._held_since: float | None = None   # None: the sensors agree, the reference is their mean

    @property
    def held(self) -> bool:
        """Whether the reference is held (the two sensors disagree)."""
        return self._held_since is not None

    def update(self, t: float, reading1: np.ndarray, reading2: np.ndarray,
               change: np.ndarray) -> tuple[float, float]:
        """Advance to time ``t`` (s) with both sensors' latest readings (same shape and unit)
        and the predicted change of the true value since the previous cycle; return each
        sensor's deviation from the reference (norm, SI), NaN once held longer than
        ``max_hold_s``."""
        r1, r2 = np.atleast_1d(reading1).astype(float), np.atleast_1d(reading2).astype(float)
        if float(np.linalg.norm(r1 - r2)) <= self._hold_above or self._reference is None:
            self._held_since = None
            self._reference = (r1 + r2) / 2.0
        else:
            self._held_since = t if self._held_since is None else self._held_since
            self._reference = self._reference + np.atleast_1d(change)
        e1 = self._errors[0].update(t, r1 - self._reference)
        e2 = self._errors[1].update(t, r2 - self._reference)
        if self._held_since is not None and t - self._held_since > self._max_hold_s:
            return math.nan, math.nan
        return e1, e2
