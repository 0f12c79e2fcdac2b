"""Byte transports under the MAVLink link: what a connection URL means, and opening it.

This module owns :class:`Transport` (non-blocking ``read() -> bytes``, ``write(bytes)``,
``close()``) and :func:`open_transport`. The link above it does all MAVLink encoding and
decoding; a transport only moves bytes. URLs are opened with pymavlink's ``mavutil`` (its
socket / serial port, not its parser); any object that already has ``read()`` and
``write(bytes)`` (the simulator's in-memory ``LockstepLink``) is used as it is, by duck typing
(the companion never imports the simulator).

Accepted URL forms (the meanings are mavutil's, which MAVProxy and ArduPilot SITL share):

==========================  =================================================================
``udp:HOST:PORT``           listen: bind HOST:PORT, reply to whoever sent last (the peer of
                            ArduPilot's ``--out udp:HOST:PORT``; same as ``udpin:``)
``udpin:HOST:PORT``         listen, as above
``udpout:HOST:PORT``        send to HOST:PORT (the autopilot listens there)
``tcp:HOST:PORT``           connect to a TCP server (ArduPilot SITL / ``ftc sitl`` on 5760)
``tcpin:HOST:PORT``         listen for one TCP client on HOST:PORT
``/dev/DEVICE``             serial port at ``baud`` (default 115200)
``/dev/DEVICE,BAUD``        serial port at BAUD, e.g. ``/dev/serial0,921600``
==========================  =================================================================
"""

from __future__ import annotations

import re
from typing import Any, Protocol, runtime_checkable

from pymavlink import mavutil

DEFAULT_BAUD = 115200
URL_FORMS = ("udp:HOST:PORT", "udpin:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT",
             "tcpin:HOST:PORT", "/dev/DEVICE", "/dev/DEVICE,BAUD")
_NETWORK = re.compile(r"^(udp|udpin|udpout|tcp|tcpin):(?P<host>[^:\s]+):(?P<port>\d{1,5})$")
_SERIAL = re.compile(r"^(?P<device>/dev/[^,\s]+)(,(?P<baud>\d+))?$")
_READ_CHUNK = 4096          # bytes per recv() call of a stream (TCP, serial)
_MAX_READS_PER_CALL = 64    # bounds one read() when bytes keep arriving


@runtime_checkable
class Transport(Protocol):
    """A bidirectional byte pipe; ``read`` never blocks (b"" when nothing arrived)."""

    def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class MavutilTransport:
    """The socket or serial port of a pymavlink ``mavfile``, used for bytes only."""

    def __init__(self, port: Any) -> None:
        self._port = port

    def read(self) -> bytes:
        chunks: list[bytes] = []
        for _ in range(_MAX_READS_PER_CALL):
            data = self._port.recv(_READ_CHUNK)
            if not data:
                break
            chunks.append(data.encode("latin-1") if isinstance(data, str) else bytes(data))
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        self._port.write(data)

    def close(self) -> None:
        self._port.close()

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The (host, port) a socket transport is bound to (e.g. after ``udpin:HOST:0``);
        None for a serial port."""
        getsockname = getattr(getattr(self._port, "port", None), "getsockname", None)
        if getsockname is None:
            return None
        host, port = getsockname()[:2]
        return host, port


class ObjectTransport:
    """Wraps an object with ``read()`` / ``write(bytes)`` (``close()`` optional)."""

    def __init__(self, obj: Any) -> None:
        self._obj = obj

    def read(self) -> bytes:
        return bytes(self._obj.read())

    def write(self, data: bytes) -> None:
        self._obj.write(data)

    def close(self) -> None:
        close = getattr(self._obj, "close", None)
        if callable(close):
            close()


def _bad_url(url: str, why: str) -> ValueError:
    return ValueError(f"connection {url!r}: {why}; accepted forms: " + ", ".join(URL_FORMS))


def open_transport(url_or_object: str | Any, *, baud: int = DEFAULT_BAUD) -> Transport:
    """A transport for a URL (see the module docstring) or for an object with read/write.

    Raises ValueError naming the accepted forms when the URL is none of them.
    """
    if not isinstance(url_or_object, str):
        if callable(getattr(url_or_object, "read", None)) and callable(
                getattr(url_or_object, "write", None)):
            return ObjectTransport(url_or_object)
        raise ValueError(f"{url_or_object!r} is neither a connection URL nor an object with "
                         "read() and write(bytes); accepted URL forms: " + ", ".join(URL_FORMS))
    url = url_or_object.strip()
    network = _NETWORK.match(url)
    if network is not None:
        if not 0 <= int(network["port"]) <= 65535:
            raise _bad_url(url, "port out of range 0..65535")
        # 'udp:' listens (mavutil's legacy form with input=True), like 'udpin:'
        return MavutilTransport(mavutil.mavlink_connection(url, input=True))
    serial = _SERIAL.match(url)
    if serial is not None:
        rate = int(serial["baud"]) if serial["baud"] else baud
        if rate <= 0:
            raise _bad_url(url, "baud rate must be positive")
        return MavutilTransport(mavutil.mavlink_connection(serial["device"], baud=rate))
    raise _bad_url(url, "not a recognised connection")
