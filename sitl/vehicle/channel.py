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

_UNSIGNED_ACCEPTED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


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
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True   # bad frames come back as BAD_DATA instead of raising
        self.stats = ChannelStats()
        self._out = bytearray()

    def receive(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Decode ``data``; returns the good messages (bad frames are counted and dropped)."""
        try:
            messages = self.mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.stats.bad_frames += 1
            return []
        good = []
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.stats.bad_frames += 1
            else:
                good.append(msg)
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
        signing = self.mav.signing
        if not any(key):
            signing.secret_key = None
            signing.sign_outgoing = False
            signing.allow_unsigned_callback = None
            return
        signing.secret_key = bytes(key)
        signing.sign_outgoing = True
        signing.link_id = self.index
        signing.timestamp = max(signing.timestamp, timestamp)
        signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in _UNSIGNED_ACCEPTED
