"""Expected ESC current of a healthy motor: the model shared by the simulator's ESC telemetry
(``sitl.sensors.esc``) and the companion's motor FDI (SPEC §6).

The FDI compares each ESC's measured current with :func:`expected_current_a` of the motor's
command and reads the effectiveness as ``l_i = I_measured / I_expected``; the simulator makes
a motor of effectiveness ``l_i`` draw ``l_i · I_expected``. Both sides therefore use this one
function, with the idle and full-command currents of the ESC configuration
(``configs/sensors/*.toml``, table ``[esc]``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def expected_current_a(
    thrust_n: ArrayLike, f_max_n: float, idle_current_a: float, max_current_a: float
) -> np.ndarray | float:
    """Current (A) a healthy motor draws to produce ``thrust_n`` (N), elementwise.

    Electrical power goes as the aerodynamic power, ``P ∝ ω³``, and the thrust as ``f ∝ ω²``,
    so at a constant battery voltage ``I ∝ f^1.5``. On top of that a spinning motor draws its
    idle (no-load) current:

        I = idle + (max − idle) · (f / f_max)^1.5          for f > 0
        I = 0                                              for f ≤ 0

    ``f ≤ 0`` is a stopped motor: the rotor maps give exactly 0 N at or below the minimum PWM
    (disarmed, or commanded to stop), and a stopped ESC draws no motor current. ``f`` above
    ``f_max_n`` (N) is clipped to it (the plant never exceeds it). Returns a float for a scalar
    ``thrust_n`` and an array of the same shape otherwise.
    """
    ratio = np.clip(np.asarray(thrust_n, dtype=float) / f_max_n, 0.0, 1.0)
    current = np.where(ratio > 0.0, idle_current_a + (max_current_a - idle_current_a) * ratio**1.5,
                       0.0)
    return current[()]
