"""``ftc sitl``: the simulated vehicle on the network, as ArduPilot SITL puts itself there.

A TCP listener (default 127.0.0.1:5760, ArduPilot SITL's SERIAL0 port — on loopback only by
default, where ArduPilot binds every interface) serves one client at a time on MAVLink channel
0; a new client is accepted once the previous one has gone, and gets the stream rates it left
(ArduPilot keeps a port's rates). Each ``--out udp:HOST:PORT`` is a further channel that sends
to that address and takes commands from whoever answers from it (MAVProxy's ``--out``,
QGroundControl on 14550). Simulated time is paced against the wall clock, ``speedup`` times
faster than real time; the world itself never reads the clock.
"""

from __future__ import annotations

import ipaddress
import logging
import select
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass

from sitl.vehicle.vehicle import SimVehicle

log = logging.getLogger(__name__)

_RECV_BYTES = 65536


@dataclass(frozen=True)
class Endpoint:
    """``tcp:HOST:PORT`` or ``udp:HOST:PORT``."""

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, url: str, schemes: Sequence[str]) -> "Endpoint":
        """Parse ``url``; ValueError naming the expected form when it is not one."""
        parts = url.split(":")
        if len(parts) != 3 or parts[0] not in schemes:
            raise ValueError(f"{url!r} is not {' or '.join(s + ':HOST:PORT' for s in schemes)}")
        try:
            port = int(parts[2])
            ipaddress.ip_address(socket.gethostbyname(parts[1]))
        except (ValueError, OSError):
            raise ValueError(f"{url!r}: bad host or port") from None
        if not 0 <= port <= 65535:
            raise ValueError(f"{url!r}: port outside 0..65535")
        return cls(parts[0], parts[1], port)


class SitlServer:
    """Serve ``vehicle`` on a TCP listener and UDP outputs (see the module docstring)."""

    def __init__(self, vehicle: SimVehicle, listen: Endpoint | None,
                 outs: Sequence[Endpoint] = (), speedup: float = 1.0) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup {speedup} must be > 0")
        self.vehicle = vehicle
        self.speedup = speedup
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        self._udp: list[tuple[socket.socket, tuple[str, int], int]] = []
        self._stopping = False
        if listen is not None:
            self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((listen.host, listen.port))
            self._listener.listen(1)
            self._listener.setblocking(False)
            vehicle.channel(0)
        for index, out in enumerate(outs, start=1):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            self._udp.append((sock, (socket.gethostbyname(out.host), out.port), index))
            vehicle.channel(index)

    @property
    def address(self) -> tuple[str, int] | None:
        """The TCP listener's (host, port), e.g. after binding port 0."""
        return None if self._listener is None else self._listener.getsockname()

    def stop(self) -> None:
        """Make :meth:`run` return after its current poll (thread-safe)."""
        self._stopping = True

    def close(self) -> None:
        for sock in (self._client, self._listener, *(u[0] for u in self._udp)):
            if sock is not None:
                sock.close()

    def __enter__(self) -> "SitlServer":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def run(self, duration_s: float | None = None) -> None:
        """Step the vehicle in paced simulated time until ``duration_s`` (forever if None) or
        :meth:`stop`."""
        world = self.vehicle.world
        start_wall, start_sim = time.monotonic(), world.t
        while (duration_s is None or world.t - start_sim < duration_s) and not self._stopping:
            target = start_sim + (time.monotonic() - start_wall) * self.speedup
            steps = 0
            while world.t < target and steps < 400 and (duration_s is None
                                                       or world.t - start_sim < duration_s):
                self.vehicle.step()
                steps += 1
            self._flush()
            ahead_s = (world.t - target) / self.speedup
            self._poll(max(0.0, ahead_s))

    def _sockets(self) -> list[socket.socket]:
        socks = [u[0] for u in self._udp]
        if self._listener is not None:
            socks.append(self._client or self._listener)
        return socks

    def _poll(self, timeout_s: float) -> None:
        readable, _, _ = select.select(self._sockets(), [], [], timeout_s)
        for sock in readable:
            if sock is self._listener:
                self._accept()
            elif sock is self._client:
                self._read_client()
            else:
                self._read_udp(sock)

    def _accept(self) -> None:
        assert self._listener is not None
        client, address = self._listener.accept()
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client = client
        self.vehicle.outgoing(0)   # nothing queued for a client that was not there
        log.info("TCP client %s:%d connected", *address)

    def _read_client(self) -> None:
        assert self._client is not None
        try:
            data = self._client.recv(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            log.info("TCP client disconnected")
            self._client.close()
            self._client = None
            return
        self.vehicle.receive(0, data)

    def _read_udp(self, sock: socket.socket) -> None:
        index = next(i for s, _, i in self._udp if s is sock)
        try:
            data, _ = sock.recvfrom(_RECV_BYTES)
        except (BlockingIOError, ConnectionRefusedError, InterruptedError):
            return
        self.vehicle.receive(index, data)

    def _flush(self) -> None:
        out = self.vehicle.outgoing(0) if self._listener is not None else b""
        if self._client is not None and out:
            try:
                self._client.sendall(out)
            except OSError:
                self._client.close()
                self._client = None
        for sock, address, index in self._udp:
            data = self.vehicle.outgoing(index)
            if data:
                try:
                    sock.sendto(data, address)
                except OSError:
                    pass   # nobody listening there (yet): UDP telemetry is fire-and-forget
