"""One MAVLink channel of the simulated vehicle: real MAVLink 2 bytes in and out, and signing.

A channel is what ArduPilot calls a GCS_MAVLINK instance (one serial port or network link): its
own encoder (sequence numbers), parser and signing state. Bytes come from whatever transport
carries the channel (the in-memory lockstep link, a TCP client, a UDP peer); the vehicle feeds
them to :meth:`receive` and drains :meth:`outgoing`.

Signing follows ArduPilot's ``GCS_Signing.cpp`` (``handle_setup_signing`` /
``accept_unsigned_callback``): once a secret key is set (SETUP_SIGNING), outgoing messages are
signed and incoming unsigned messages are dropped, except RADIO_STATUS; an all-zero key turns
signing off. Telemetry keeps flowing either way. Rejected and malformed frames are counted,
never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.wire import new_mav, parse_frames, set_signing


@dataclass
class ChannelStats:
    """Frames this channel received and dropped."""

    received: int = 0
    bad_frames: int = 0      # checksum/length errors, or signature rejected
    sent: int = 0


class MavChannel:
    """Encoder + parser of one link, as system ``system_id`` / component ``component_id``."""

    def __init__(self, index: int, system_id: int = 1, component_id: int = 1) -> None:
        self.index = index
        self.mav = new_mav(system_id, component_id)
        self.stats = ChannelStats()
        self._out = bytearray()

    def receive(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Decode ``data``; returns the good messages (bad frames are counted and dropped)."""
        good, bad = parse_frames(self.mav, data)
        self.stats.bad_frames += bad
        self.stats.received += len(good)
        return good

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode ``msg`` (signed when a key is set) into the outgoing buffer."""
        self._out += msg.pack(self.mav)
        self.stats.sent += 1

    def outgoing(self) -> bytes:
        """The bytes encoded since the last call."""
        data = bytes(self._out)
        self._out.clear()
        return data

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    def set_signing_key(self, key: bytes, timestamp: int) -> None:
        """SETUP_SIGNING: sign with ``key`` (32 bytes) from ``timestamp`` (10 µs since
        2015-01-01); an all-zero key turns signing off."""
        set_signing(self.mav, key, timestamp, link_id=self.index)
