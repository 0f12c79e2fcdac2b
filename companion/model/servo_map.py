"""Which ArduPilot SERVO output drives each of our motors, and ArduPilot's name for the frame.

Our motor order is the airframe's (:mod:`companion.model.airframe`: ArduPilot's QUAD/X order for
quads, the thesis numbering for the X8). ArduPilot numbers its outputs SERVO1..SERVO32; with its
default ``SERVOn_FUNCTION`` (Motor n on output n) the SERVO number is ArduPilot's motor number.
One map serves every place that crosses that boundary: the simulated vehicle's
SERVO_OUTPUT_RAW, the SIM_JSON backend's servo packets and, on the companion, decoding
SERVO_OUTPUT_RAW for the dynamic model and motor fault detection.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

MAX_SERVO_CHANNELS = 32


@dataclass(frozen=True, slots=True)
class ServoMap:
    """``channels[i]`` is the SERVO number (1-based) driving our motor i + 1; ``frame_class``
    and ``frame_type`` are ArduPilot's FRAME_CLASS / FRAME_TYPE of the airframe."""

    channels: tuple[int, ...]
    frame_class: int
    frame_type: int

    def __post_init__(self) -> None:
        channels = self.channels
        if len(set(channels)) != len(channels) or not all(
                isinstance(c, int) and 1 <= c <= MAX_SERVO_CHANNELS for c in channels):
            raise ValueError(f"servo channels {channels} must be distinct whole SERVO numbers "
                             f"in [1, {MAX_SERVO_CHANNELS}]")

    @classmethod
    def identity(cls, n_motors: int, frame_class: int, frame_type: int) -> "ServoMap":
        """Motor i on SERVO i (ArduPilot's QUAD/X order is ours)."""
        return cls(tuple(range(1, n_motors + 1)), frame_class, frame_type)

    def from_servo(self, values: Sequence[float]) -> tuple[float, ...]:
        """Per-channel values in SERVO order (SERVO1 first) → per motor in our order.

        Raises ValueError when ``values`` has fewer channels than the map needs.
        """
        needed = max(self.channels)
        if len(values) < needed:
            raise ValueError(f"servo map needs SERVO{needed} but only {len(values)} channels "
                             "were given")
        return tuple(float(values[c - 1]) for c in self.channels)

    def to_servo(self, values: Sequence[float], n_channels: int | None = None) -> tuple[float, ...]:
        """Per-motor values in our order → in SERVO order, ``n_channels`` long (default: up to
        the highest channel used); unused channels are 0."""
        out = [0.0] * (max(self.channels) if n_channels is None else n_channels)
        for value, channel in zip(values, self.channels, strict=True):
            out[channel - 1] = float(value)
        return tuple(out)
