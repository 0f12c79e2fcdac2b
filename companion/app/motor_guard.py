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
failed so far (kept when a later combination has none: the policy lands then); the core hands
it to the recovery layer, which loads it into ArduPilot's mixer through the FTC script
(:class:`~companion.app.autopilot_recovery.AutopilotRecovery`, ``[mixer]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from companion.control.ardupilot_mixer import vehicle_table
from companion.control.mixing import MixingEntry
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
        self.policy = ResponsePolicy(vehicle, config.response, config.decision,
                                     vehicle_table(vehicle))
        self.response: Response | None = None     # the latest evaluation, None before any
        self.decided: Response | None = None      # the one that commanded, once
        self.mixing: MixingEntry | None = None    # the table entry to fly with (None: nominal)

    def step(self, samples: Sequence[Sample], t: float) -> tuple[list[Event], Command | None]:
        """Feed ``samples`` (accepted by the link) at run time ``t`` (s); the new events and
        the response's command, if this step decided it."""
        detections = self.fdi.step(samples)
        events = [_on_run_clock(d.event(), t) for d in detections]
        if not detections:
            return events, None
        self.response = response = self.policy.evaluate(self.fdi.effectiveness)
        if response.mixing is not None:
            self.mixing = response.mixing
        if response.action == "report" or self.decided is not None:
            return events, None
        self.decided = response
        events.append(Event(round(t, 4), "fallback", fault="motor",
                            detail=(f"motor response {response.action}: {response.reason} "
                                    f"(failed motors {list(response.failed_motors)}, thrust "
                                    f"margin {response.thrust_margin:.2f}); mode "
                                    f"{response.mode} commanded")))
        assert response.mode is not None           # land → LAND; mode → the configured one
        return events, SetMode(response.mode)


def _on_run_clock(event: Event, t: float) -> Event:
    """A detector's event stamped with run time ``t`` (s), its sample time kept as ``sample_t``."""
    return replace(event, t=round(t, 4), extra={**event.extra, "sample_t": event.t})
