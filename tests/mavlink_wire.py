"""Test helpers: MAVLink messages as a link delivers them (packed to MAVLink 2 bytes, decoded)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

GCS_SYSTEM, GCS_COMPONENT = 255, 190


def over_the_wire(msg: mavlink.MAVLink_message, src_system: int = GCS_SYSTEM,
                  src_component: int = GCS_COMPONENT) -> mavlink.MAVLink_message:
    """``msg`` packed as MAVLink 2 bytes by ``src_system`` and decoded again, as a link gives it."""
    sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    decoded = mavlink.MAVLink(None).parse_char(msg.pack(sender))
    assert decoded is not None
    return decoded


def param_set(name: str, value: float, target_system: int = 1) -> mavlink.MAVLink_message:
    return over_the_wire(mavlink.MAVLink_param_set_message(
        target_system, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))


