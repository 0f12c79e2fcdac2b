"""The lockstep link: the simulated vehicle and its client in one process, in simulated time.

Real MAVLink bytes cross in both directions (pymavlink encoding on each side, no sockets): the
client writes bytes, the vehicle reads them before its next step; after each step the vehicle's
bytes are there for the client to read. Nothing reads a wall clock, so a run is bit-for-bit
reproducible from the world's seed and the client's messages. Many times faster than real time
(DESIGN.md "Three ways to run").
"""

from __future__ import annotations

from sitl.vehicle.vehicle import SimVehicle


class LockstepLink:
    """A byte pipe between a client and channel ``channel`` of ``vehicle``, stepped by hand."""

    def __init__(self, vehicle: SimVehicle, channel: int = 0) -> None:
        self.vehicle = vehicle
        self.channel = channel
        self._to_vehicle = bytearray()
        self._to_client = bytearray()
        vehicle.channel(channel)   # open the channel: its HEARTBEAT flows from the first step

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self.vehicle.world.t

    def write(self, data: bytes) -> None:
        """Client → vehicle bytes (delivered before the vehicle's next step)."""
        self._to_vehicle += data

    def read(self) -> bytes:
        """Vehicle → client bytes produced since the last read."""
        data = bytes(self._to_client)
        self._to_client.clear()
        return data

    def step(self) -> None:
        """Deliver the client's bytes, advance the vehicle one world step, collect its bytes."""
        if self._to_vehicle:
            data = bytes(self._to_vehicle)
            self._to_vehicle.clear()
            self.vehicle.receive(self.channel, data)
        self.vehicle.step()
        self._to_client += self.vehicle.outgoing(self.channel)
