"""Motor effectiveness as the FTC inner loop takes it: repaired and counted, never rejected.

The strategies (:mod:`companion.control.ftc_strategies`) are the vehicle's inner loop at the
plant's 400 Hz. An exception there stops the motor commands — worse than any bad estimate —
so the effectiveness vector (``l_i`` per motor, 1 healthy, 0 failed, from the FDI) is repaired
by :func:`repair_effectiveness`, and the repair is reported:

* a non-finite value (NaN, ±inf: no estimate) keeps that motor's last valid value (1,
  healthy, before any) — ``non_finite``;
* a finite value outside [0, 1] is clipped into it (−0.01 is a dead motor, 1.02 a healthy
  one) — ``out_of_range``.

Fewer than four usable motors is not repaired (the estimate may be right); the strategies flag
it (``beyond_tolerance``). A vector of the wrong length is a wiring error, not a glitch, and
raises ValueError: it shows on the first step, on the ground.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Repair kinds, as counted by the strategies.
NON_FINITE, OUT_OF_RANGE = "non_finite", "out_of_range"


def repair_effectiveness(values: Sequence[float],
                         last: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """(effectiveness in [0, 1], the repairs made) from ``values`` and the previous valid
    vector ``last`` (module docstring). ValueError only if the lengths differ."""
    l = np.asarray(values, dtype=float)
    if l.shape != last.shape:
        raise ValueError(f"motor health must be {last.size} effectiveness values, "
                         f"got {values!r}")
    repairs = []
    finite = np.isfinite(l)
    if not finite.all():
        repairs.append(NON_FINITE)
        l = np.where(finite, l, last)
    if np.any((l < 0.0) | (l > 1.0)):
        repairs.append(OUT_OF_RANGE)
        l = np.clip(l, 0.0, 1.0)
    return l, tuple(repairs)
