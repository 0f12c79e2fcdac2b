"""MAVLink 2 framing shared by every endpoint we run: the companion's link and, in the
simulator, each channel of the simulated vehicle (which imports it from here).

Owns: a pymavlink encoder/parser in robust mode (a bad frame comes back as BAD_DATA and is
counted, never raised), and MAVLink2 signing as ArduPilot applies it (``GCS_Signing.cpp``): a
32-byte key signs every outgoing frame; incoming unsigned frames are accepted only for
RADIO_STATUS (strict) or always (lenient); an all-zero key, or ``None``, turns signing off.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

UNSIGNED_ACCEPTED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


def new_mav(system_id: int, component_id: int) -> mavlink.MAVLink:
    """An encoder/parser sending as ``system_id``/``component_id``, in robust-parsing mode."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def parse_frames(mav: mavlink.MAVLink, data: bytes) -> tuple[list[mavlink.MAVLink_message], int]:
    """Decode ``data``: (the good messages, the number of bad frames dropped)."""
    try:
        messages = mav.parse_buffer(data) or []
    except mavlink.MAVError:
        return [], 1
    good = [m for m in messages if m.get_type() != "BAD_DATA"]
    return good, len(messages) - len(good)


def set_signing(mav: mavlink.MAVLink, key: bytes | None, timestamp: int, link_id: int = 0,
                strict: bool = True) -> None:
    """Sign with ``key`` from ``timestamp`` (10 µs units since 2015-01-01); ``None`` or an
    all-zero key turns signing off. ``strict`` drops unsigned frames but RADIO_STATUS."""
    signing = mav.signing
    if key is None or not any(key):
        signing.secret_key = None
        signing.sign_outgoing = False
        signing.allow_unsigned_callback = None
        return
    if len(key) != 32:
        raise ValueError(f"a MAVLink2 signing key has 32 bytes, got {len(key)}")
    signing.secret_key = bytes(key)
    signing.sign_outgoing = True
    signing.link_id = link_id
    signing.timestamp = max(signing.timestamp, timestamp)
    signing.allow_unsigned_callback = (
        (lambda _mav, msg_id: msg_id in UNSIGNED_ACCEPTED) if strict
        else (lambda _mav, _msg_id: True))
