"""Recording and reading MAVLink logs (``.tlog``: pymavlink's 8-byte µs timestamp before each packet) for
replay, through the same link path as live data; :class:`TlogWriter` records a run's
``flight.tlog`` (flushed every message, so a crash keeps everything before it).

:class:`TlogReplay` is a :class:`~companion.link.transport.Transport` over a log: each
:meth:`TlogReplay.advance` makes the next message's bytes readable and returns its log time
(s since the log's first message), so :class:`~companion.link.ArduPilotLink` decodes and
validates a recording exactly as it does a live link. What we write is dropped. Corrupt data
is skipped by pymavlink's robust parser and counted. The recording's extras that only a
simulator sends — SIMSTATE (ArduPilot SITL's ground truth) and PARAM_VALUE echoes of SIM_*
fault parameters (the injection instants) — are exposed for scoring.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pymavlink import mavutil


@dataclass(frozen=True)
class TruthFix:
    """SIMSTATE: the simulator's true position (WGS-84 deg) and attitude (rad) at log time t."""

    t: float
    lat_deg: float
    lon_deg: float
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class ParamEcho:
    """A PARAM_VALUE seen in the log at log time t (e.g. a SIM_* fault being set)."""

    t: float
    name: str
    value: float


class TlogReplay:
    """A recorded log as a transport (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such log")
        self._log = mavutil.mavlink_connection(str(self.path), robust_parsing=True)
        self._first: float | None = None
        self._pending = b""
        self.truth: list[TruthFix] = []
        self.params: list[ParamEcho] = []
        self.bad_data = 0

    def advance(self) -> float | None:
        """Make the next message readable; its log time (s), or None at the end of the log."""
        while True:
            msg = self._log.recv_match(blocking=False)
            if msg is None:
                return None
            if msg.get_type() == "BAD_DATA":
                self.bad_data += 1
                continue
            stamp = getattr(msg, "_timestamp", None)
            if self._first is None:
                self._first = stamp or 0.0
            t = (stamp or self._first) - self._first
            self._note(msg, t)
            self._pending = bytes(msg.get_msgbuf())
            return t

    def _note(self, msg: object, t: float) -> None:
        kind = msg.get_type()
        if kind == "SIMSTATE":
            self.truth.append(TruthFix(t, msg.lat / 1e7, msg.lng / 1e7, msg.roll, msg.pitch, msg.yaw))
        elif kind == "PARAM_VALUE":
            self.params.append(ParamEcho(t, msg.param_id, float(msg.param_value)))

    def read(self) -> bytes:
        data, self._pending = self._pending, b""
        return data

    def write(self, data: bytes) -> None:
        """A replay answers nothing: what the link sends is dropped."""

    def close(self) -> None:
        self._log.close()


class TlogWriter:
    """Append messages to a ``.tlog``: 8-byte big-endian µs timestamp, then the packet.

    ``epoch_unix_s`` is the UNIX time of the caller's clock zero (live: the start time; a
    lockstep run: a fixed epoch, so the log is reproducible). Use as the ``recorder`` of
    :class:`~companion.link.ArduPilotLink`.
    """

    def __init__(self, path: str | Path, epoch_unix_s: float) -> None:
        self._file = Path(path).open("wb")
        self.epoch_unix_s = epoch_unix_s
        self.messages = 0

    def __call__(self, t: float, data: bytes) -> None:
        stamp = int(round((self.epoch_unix_s + t) * 1e6))
        self._file.write(stamp.to_bytes(8, "big") + data)
        self._file.flush()
        self.messages += 1

    def close(self) -> None:
        self._file.close()
