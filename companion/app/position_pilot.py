"""ArduCopter's own position controller flying our targets, with the wind feed-forward
(controller ``ardupilot_ff``, issue 7 beyond the thesis), and the choice of pilot per scenario.

:class:`PositionPilot` runs :class:`~companion.control.wind_feedforward.WindFeedForward` on
the perception's voted state and returns SET_POSITION_TARGET_LOCAL_NED commands (position,
velocity, acceleration with the feed-forward, yaw) for the flight core to send. Its first
command primes the observer from the current lean (the vehicle is already flying on
ArduCopter's controller). :func:`build_pilot` gives the flight core the pilot of a scenario's
controller: ``None`` for ``ardupilot`` (the core sends the reference as position targets
itself), :class:`PositionPilot` for ``ardupilot_ff``, else an
:class:`~companion.app.attitude_pilot.AttitudePilot`.
"""

from __future__ import annotations

import numpy as np

from companion.app.attitude_pilot import AttitudePilot, voted_state
from companion.control.controller_config import build_wind_feedforward, load_named_control_config
from companion.control.reference import Reference
from companion.control.state import finite_inputs
from companion.estimation.perception import Perception
from companion.link.commands import PositionTarget
from companion.model.params import VehicleParams


class PositionPilot:
    """``ardupilot_ff`` for ``vehicle``, gains from ``configs/control/CONFIG.toml``.
    ``attitude_setpoints`` is False: the core need not set GUID_OPTIONS bit 3."""

    attitude_setpoints = False

    def __init__(self, vehicle: VehicleParams, config: str = "default") -> None:
        self.controller = build_wind_feedforward(vehicle, load_named_control_config(config))
        self.name = self.controller.name
        self._last_t: float | None = None

    def command(self, perception: Perception, reference: Reference, t: float) -> PositionTarget:
        """The position target for run time ``t`` (s), from the perception's latest estimate."""
        state = voted_state(perception)
        if self._last_t is None:
            if finite_inputs(state, reference, 1.0) is not None:
                self.controller.prime(state, reference)
            target = reference
        else:
            target = self.controller.update(state, reference, t - self._last_t)
        self._last_t = t
        return PositionTarget(tuple(target.position_ned), tuple(target.velocity_ned),
                              tuple(target.acceleration_ned), target.yaw_rad)

    @property
    def wind_estimate_n(self) -> np.ndarray:
        """The observer's wind-force estimate (N, NED x/y)."""
        return np.asarray(self.controller.wind_estimate_n, dtype=float)


def build_pilot(vehicle: VehicleParams, controller: str) -> AttitudePilot | PositionPilot | None:
    """The flight core's pilot for a scenario's ``controller`` (module docstring)."""
    if controller == "ardupilot":
        return None
    if controller == "ardupilot_ff":
        return PositionPilot(vehicle)
    return AttitudePilot(vehicle, controller)
