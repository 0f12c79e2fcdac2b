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




class LockstepClient:
    """A ground station / companion on a :class:`sitl.lockstep.LockstepLink`: encodes what it
    sends and decodes what it receives with its own pymavlink instance (real MAVLink 2 bytes)."""

    def __init__(self, link, system_id: int = GCS_SYSTEM, component_id: int = GCS_COMPONENT) -> None:
        self.link = link
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.received: list[mavlink.MAVLink_message] = []

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.link.write(msg.pack(self.mav))

    def command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))

    def run(self, seconds: float, every=None) -> list[mavlink.MAVLink_message]:
        """Step the link ``seconds`` of simulated time; ``every(t)`` is called before each step
        (to send periodic messages). Returns the messages received meanwhile."""
        got: list[mavlink.MAVLink_message] = []
        for _ in range(round(seconds / self.link.vehicle.world.dt)):
            if every is not None:
                every(self.link.t)
            self.link.step()
            got.extend(m for m in (self.mav.parse_buffer(self.link.read()) or [])
                       if m.get_type() != "BAD_DATA")
        self.received.extend(got)
        return got

    def wait(self, kind: str, seconds: float = 2.0, predicate=lambda m: True):
        """Run until a ``kind`` message matching ``predicate`` arrives (None after ``seconds``)."""
        dt = self.link.vehicle.world.dt
        for _ in range(round(seconds / dt)):
            for msg in self.run(dt):
                if msg.get_type() == kind and predicate(msg):
                    return msg
        return None

    def ack(self, command: int, seconds: float = 1.0):
        """The COMMAND_ACK of ``command`` (None if none came)."""
        return self.wait("COMMAND_ACK", seconds, lambda m: m.command == command)
