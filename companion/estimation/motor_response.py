"""What to do about detected motor losses: the response policy (thesis §5.3.4 "health
monitoring"; issue 4: report only, LAND, or a mode change near the fault-tolerance limit).

This module owns :class:`ResponsePolicy` and the :class:`Response` it returns — data, which
the flight loop turns into MAVLink (a mode change; LAND is the mode ``LAND``). The vehicle is
near its limit when either

* the number of failed motors (effectiveness ≤ the failed level) reaches
  ``max_failed_motors``, or
* the hover thrust margin left is below ``min_thrust_margin``: the largest total thrust the
  motors can give with zero torque, ``max s`` subject to ``B·L·f = [s·m·g, 0, 0, 0]``,
  ``0 ≤ f ≤ f_max`` (eq 3.77–3.79, L = diag(l̂)), divided by the weight — an LP (scipy).

Otherwise the response is ``report``: the events are the whole answer.

With the vehicle's offline mixing table (:class:`~companion.control.mixing.MixingTable`, the
X8's; thesis §5.1.2) the response also names the table entry of the motors that have failed
completely (:attr:`Response.mixing`), for ArduPilot's mixer to fly with
(:mod:`companion.control.ardupilot_mixer`) — whatever the action, so that a vehicle told to
land lands on the reconfigured matrix. A combination the table marks infeasible is near the
limit too (the thesis's "no solution": the hover wrench cannot be reached within the motor
limits). Partially failed motors (effectiveness above the failed level) stay in the matrix
as they are: the entry is the complete failures' (README "Octorotor FTC on ArduPilot": on
ArduPilot SITL a SERVO5 at 50 % held 0.186 m on the nominal matrix, 0.183 m with the entry
that turns it off — the same, and the nominal keeps the motor's remaining thrust).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from companion.control.mixing import MixingEntry, MixingTable
from companion.estimation.motor_fdi_config import DecisionConfig, ResponseConfig
from companion.model.params import VehicleParams


@dataclass(frozen=True)
class Response:
    """``action`` ∈ report, land, mode; ``mode`` the flight mode to switch to (None for
    report); ``reason`` in words; the failed motors (1-based) and the thrust margin it saw;
    ``mixing`` the feasible table entry of the failed motors (None: no table, no failed
    motor, or no feasible entry)."""

    action: str
    mode: str | None
    reason: str
    failed_motors: tuple[int, ...]
    thrust_margin: float
    mixing: MixingEntry | None = None


class ResponsePolicy:
    """The configured response to the motors' estimated effectiveness on ``vehicle``;
    ``table``: its offline mixing table (module docstring), or None."""

    def __init__(self, vehicle: VehicleParams, config: ResponseConfig,
                 decision: DecisionConfig, table: MixingTable | None = None) -> None:
        if table is not None and table.vehicle != vehicle.name:
            raise ValueError(f"mixing table of {table.vehicle!r} given for {vehicle.name!r}")
        self._table = table
        self._config = config
        self._failed_level = decision.failed_max_effectiveness
        self._b = vehicle.effectiveness_matrix()
        self._f_max = vehicle.rotor.f_max_n
        self._weight = vehicle.weight_n

    def thrust_margin(self, effectiveness: Sequence[float]) -> float:
        """Largest zero-torque thrust with effectiveness ``l̂`` (our motor order) / weight."""
        l_hat = np.asarray(effectiveness, dtype=float)
        if l_hat.shape != (self._b.shape[1],) or not np.all(np.isfinite(l_hat)):
            raise ValueError(f"effectiveness {list(effectiveness)} must be "
                             f"{self._b.shape[1]} finite values")
        n = len(l_hat)
        b = self._b * np.clip(l_hat, 0.0, 1.0)
        # variables [f_1..f_n, s]: maximise s with B·L·f − [s·W, 0, 0, 0] = 0
        a_eq = np.hstack([b, -np.array([[self._weight], [0.0], [0.0], [0.0]])])
        result = linprog(np.r_[np.zeros(n), -1.0], A_eq=a_eq, b_eq=np.zeros(4),
                         bounds=[(0.0, self._f_max)] * n + [(0.0, None)], method="highs")
        return max(0.0, float(result.x[-1])) if result.status == 0 else 0.0

    def evaluate(self, effectiveness: Sequence[float]) -> Response:
        """The response to the current estimates (e.g. :attr:`MotorFdi.effectiveness`)."""
        margin = self.thrust_margin(effectiveness)
        failed = tuple(i + 1 for i, l in enumerate(effectiveness) if l <= self._failed_level)
        c = self._config
        reasons = []
        if len(failed) >= c.max_failed_motors:
            reasons.append(f"{len(failed)} motors failed (limit {c.max_failed_motors})")
        if margin < c.min_thrust_margin:
            reasons.append(f"thrust margin {margin:.2f} < {c.min_thrust_margin}")
        mixing = None
        if self._table is not None and failed:
            try:
                entry = self._table.lookup(frozenset(failed))
            except KeyError:
                entry = None          # more failures than the table covers: the limit above
            if entry is not None and entry.feasible:
                mixing = entry
            elif entry is not None:
                reasons.append(f"no feasible mixing entry for motors {list(failed)}")
        if not reasons:
            return Response("report", None, "within the fault-tolerance limit", failed, margin,
                            mixing)
        return Response(c.action, c.mode, "; ".join(reasons), failed, margin, mixing)
