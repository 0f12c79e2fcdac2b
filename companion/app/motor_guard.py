"""Motor FDI and its response in the companion's flight core (issue 4, SPEC §6, thesis §5.3.4).

This module owns :class:`MotorGuard`, what :class:`~companion.app.core.Companion` calls each
step with the link's samples: the motor FDI (:class:`~companion.estimation.motor_fdi.MotorFdi`
on SERVO_OUTPUT_RAW, RAW_IMU and ESC_TELEMETRY_1_TO_4/5_TO_8, the same code as in the
simulator loop) and, after each new detection, the response policy
(:class:`~companion.estimation.motor_response.ResponsePolicy`, ``configs/fdi/motor.toml
[response]``) on the FDI's effectiveness estimates.

What a step returns:

* the ``summary.json`` events (DESIGN.md "Contracts"): one ``motor_failure`` per detection,
  stamped with the run time ``t`` (the detector's sample time kept as ``sample_t``), and, when
  the policy first decides that the vehicle is near its fault-tolerance limit, one
  ``fallback`` event (fault ``motor``) saying why;
* the command of that decision — ``SetMode(mode)`` (LAND for ``land``) — once, or None.
  Re-sending it until the HEARTBEAT shows the mode is the core's job (its FALLBACK phase), as
  is not commanding anything in monitor mode. The action ``report`` never commands.

The decision is taken once: later detections add events but no second command.

On a vehicle with an offline mixing table (the Modulo-X8's, :mod:`companion.control.mixing`)
every detection also updates :attr:`MotorGuard.mixing`, the feasible table entry of the motors
failed so far; the core hands it to the recovery layer, which loads it into ArduPilot's mixer
through the FTC script (:class:`~companion.app.autopilot_recovery.AutopilotRecovery`,
``[mixer]``). A combination the table marks infeasible makes the policy land; if it can still
hover with yaw given up (:func:`~companion.control.mixing.yaw_free_entry`: 18 of the X8's 86)
the entry becomes its yaw-free one, so that the LAND flies on it — level, spinning —, and the
``fallback`` event says so; otherwise the last feasible entry is kept (the healthy motors
cannot carry the weight even without yaw control: nothing better to load).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from companion.control.ardupilot_mixer import vehicle_table
from companion.control.mixing import MixingEntry, MixingTable, YawFreeEntry, yaw_free_entry
from companion.estimation.motor_fdi import MotorFdi
from companion.estimation.motor_fdi_config import MotorFdiConfig
from companion.estimation.motor_response import Response, ResponsePolicy
from companion.events import Event
from companion.link.commands import COPTER_MODES, Command, SetMode
from companion.model.params import VehicleParams
from companion.samples import Sample


class MotorGuard:
    """Motor FDI + response policy of ``vehicle`` with ``config`` (e.g. ``configs/fdi/motor.toml``,
    read by the caller: a guard reads no file).

    ValueError at construction if the configured response mode is not an ArduCopter mode
    (better on the ground than when the vehicle is losing motors).
    """

    def __init__(self, vehicle: VehicleParams, config: MotorFdiConfig) -> None:
        mode = config.response.mode
        if mode is not None and mode not in COPTER_MODES:
            raise ValueError(f"{config.source}: [response] mode {mode!r} is not one of "
                             + ", ".join(COPTER_MODES))
        self.fdi = MotorFdi(vehicle, config)
        self._vehicle = vehicle
        self._table: MixingTable | None = vehicle_table(vehicle)
        self.policy = ResponsePolicy(vehicle, config.response, config.decision, self._table)
        self.response: Response | None = None     # the latest evaluation, None before any
        self.decided: Response | None = None      # the one that commanded, once
        # the table entry to fly with (None: nominal), or the yaw-free one (module docstring)
        self.mixing: MixingEntry | YawFreeEntry | None = None

    def step(self, samples: Sequence[Sample], t: float) -> tuple[list[Event], Command | None]:
        """Feed ``samples`` (accepted by the link) at run time ``t`` (s); the new events and
        the response's command, if this step decided it."""
        detections = self.fdi.step(samples)
        events = [_on_run_clock(d.event(), t) for d in detections]
        if not detections:
            return events, None
        self.response = response = self.policy.evaluate(self.fdi.effectiveness)
        degraded = None if response.mixing is not None else self._yaw_free(response)
        if response.mixing is not None or degraded is not None:
            self.mixing = response.mixing or degraded
        if response.action == "report" or self.decided is not None:
            return events, None
        self.decided = response
        mixer = "" if degraded is None else (
            f"; mixer: the yaw-free entry for motors {sorted(degraded.failed)} requested, yaw "
            f"given up (thrust, roll and pitch only; residual yaw torque "
            f"{degraded.yaw_torque_nm:+.3f} N·m, yaw-free thrust margin "
            f"{degraded.thrust_margin:.2f})")
        events.append(Event(round(t, 4), "fallback", fault="motor",
                            detail=(f"motor response {response.action}: {response.reason} "
                                    f"(failed motors {list(response.failed_motors)}, thrust "
                                    f"margin {response.thrust_margin:.2f}); mode "
                                    f"{response.mode} commanded{mixer}")))
        assert response.mode is not None           # land → LAND; mode → the configured one
        return events, SetMode(response.mode)

    def _yaw_free(self, response: Response) -> YawFreeEntry | None:
        """The yaw-free entry of the failed motors when the table marks them infeasible."""
        failed = frozenset(response.failed_motors)
        entry = None if self._table is None else self._table.entries.get(failed)
        if entry is None or entry.feasible:
            return None
        return yaw_free_entry(self._vehicle, failed)


def _on_run_clock(event: Event, t: float) -> Event:
    """A detector's event stamped with run time ``t`` (s), its sample time kept as ``sample_t``."""
    return replace(event, t=round(t, 4), extra={**event.extra, "sample_t": event.t})
