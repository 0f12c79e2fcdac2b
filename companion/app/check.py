"""``ftc check --connect URL [--vehicle V]``: the preflight check before a flight.

This module owns :func:`run_check` and its report (:class:`CheckReport`, :class:`Item`). It
connects as the companion does (:class:`~companion.link.ArduPilotLink`, the same HEARTBEAT,
identity and stream requests: :func:`~companion.app.live.streams_for`, the rates ``ftc run``
asks for), then, within ``timeout_s`` of wall time whatever the link does, measures and reads:

* **streams**: per message the companion requests, the rate received (messages per second of
  the *autopilot's* clock, so that ArduPilot SITL's ``--speedup N`` does not inflate it) over
  ``window_s`` against the rate requested; below :data:`RATE_FRACTION` of it fails
  (ESC_TELEMETRY only warns: motor FDI from ESC current is optional);
* **sensors**: the streams the flight depends on (``Freshness.required``: both IMUs, both GPS,
  both compasses, both rangefinders) — samples decoded and accepted per second against the
  rate of the message that carries them, the GPS fix type and satellites (a rangefinder's
  samples are rejected below its minimum range on the ground: for it, received is what counts);
  a missing or slow one fails and names the parameter that enables it
  (:data:`SENSOR_PARAMS`); ESC telemetry present or not (never a failure);
* **autopilot**: HEARTBEAT (ArduPilot, MAV_TYPE's motor count against the vehicle config's;
  armed fails: the companion's sequence arms and takes off itself, so a companion restarted in
  flight must not start it — deploy/ftc-companion.service runs this check first),
  AUTOPILOT_VERSION (ArduCopter ≥ :data:`MIN_FIRMWARE`), FRAME_CLASS / FRAME_TYPE read with
  PARAM_REQUEST_READ against the vehicle config's, GUID_OPTIONS (bit 3 warns when clear: the
  core sets it itself before its first attitude set-point), GUID_TIMEOUT and FS_GCS_ENABLE
  (reported), the ``SIM_*`` probe (answered: a simulator; unanswered: an aircraft);
* **link**: signing (the autopilot's frames signed or not, against the key we were given:
  an autopilot that signs while we have no key refuses our commands, fails), the clock offset
  and round trip of TIMESYNC (best of :data:`TIMESYNC_COUNT` by round trip) and the
  autopilot's clock rate against ours.

Status of an item: ``ok``, ``warn`` (flyable, worth knowing), ``fail`` (the companion cannot fly
as configured: :attr:`CheckReport.ok` is False, ``ftc check`` exits 1), ``info``. A silent link
(no HEARTBEAT before the time-out) fails; a connection that cannot be opened raises
:class:`~companion.link.TransportError` (ValueError) — ``ftc check`` exits 2. Reads no file but
the vehicle config and the freshness contract; uses the caller's clocks (``wall``, ``sleep``).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from companion.app.console_commands import PROBE_PARAM
from companion.app.core import GUID_OPTION_THRUST
from companion.app.live import streams_for
from companion.link import (ArduPilotLink, Decoder, Transport, TransportError, load_freshness,
                            open_transport, signing_timestamp, stream_name)
from companion.link.ardupilot import PENDING, SENT, enum_name, frame_signed
from companion.link.commands import ParamRead
from companion.model.params import VehicleParams, load_named_vehicle

OK, WARN, FAIL, INFO = "ok", "warn", "fail", "info"
#: a stream is "at rate" from this fraction of its requested rate up: ArduPilot schedules
#: messages on its main loop (400 Hz) and drops slots when a port's buffer is full, so a
#: healthy 50 Hz stream measures 48-50 Hz; below 80 % the link (baud rate, other traffic) is
#: short of bandwidth, and the freshness limits (5 periods) have less margin than designed
RATE_FRACTION = 0.8
#: oldest ArduCopter whose MAVLink the companion is checked against (the simulated vehicle's
#: protocol, sitl/vehicle/vehicle.py: 4.5-4.7; the real-SITL tier: 4.7)
MIN_FIRMWARE = (4, 5)
#: the parameter that enables each required stream (ArduPilot 4.7 names)
SENSOR_PARAMS = {"imu1": "INS_USE", "imu2": "INS_USE2", "gps1": "GPS1_TYPE",
                 "gps2": "GPS2_TYPE", "mag1": "COMPASS_USE", "mag2": "COMPASS_USE2",
                 "lidar1": "RNGFND1_TYPE", "lidar2": "RNGFND2_TYPE"}
#: what else is read with PARAM_REQUEST_READ
AUTOPILOT_PARAMS = ("FRAME_CLASS", "FRAME_TYPE", "GUID_OPTIONS", "GUID_TIMEOUT",
                    "FS_GCS_ENABLE", PROBE_PARAM)
#: motors of each MAV_TYPE ArduCopter reports (its frame class decides the type)
MOTORS_OF_TYPE = {"MAV_TYPE_TRICOPTER": 3, "MAV_TYPE_QUADROTOR": 4, "MAV_TYPE_HEXAROTOR": 6,
                  "MAV_TYPE_OCTOROTOR": 8, "MAV_TYPE_DECAROTOR": 10,
                  "MAV_TYPE_DODECAROTOR": 12}
TIMESYNC_COUNT = 5                 # TIMESYNC requests, one per TIMESYNC_PERIOD_S
TIMESYNC_PERIOD_S = 0.3
READ_ATTEMPTS = 3                  # PARAM_REQUEST_READ / REQUEST_MESSAGE sends, one a second
#: wall s after the stream requests before the window opens (a further second without any
#: accepted sample: the window is then measured on the wall's clock)
SETTLE_S = 0.5
DEFAULT_TIMEOUT_S = 20.0
DEFAULT_WINDOW_S = 3.0
_SIGNING_FIX = "the key: --signing-key FILE (the one given to the autopilot with SETUP_SIGNING)"


@dataclass(frozen=True)
class Item:
    """One line of the report: ``group`` (streams, sensors, autopilot, link), ``name``,
    ``status`` (ok, warn, fail, info), what was measured, what is needed, and the fix (the
    parameter or action) when it is not ok."""

    group: str
    name: str
    status: str
    measured: str
    needed: str = ""
    fix: str = ""


@dataclass
class CheckReport:
    """What ``ftc check`` found (module docstring)."""

    url: str
    vehicle: str
    items: list[Item] = field(default_factory=list)
    duration_s: float = 0.0           # wall s the check took

    @property
    def ok(self) -> bool:
        """Whether the companion can fly: no item failed."""
        return not self.failures()

    def failures(self) -> list[Item]:
        """The items that failed, in report order."""
        return [i for i in self.items if i.status == FAIL]

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "url": self.url, "vehicle": self.vehicle,
                "duration_s": round(self.duration_s, 3),
                "items": [asdict(i) for i in self.items]}


@dataclass
class _Window:
    """Counts over the measurement window: messages per type, decoded samples per stream (and
    the message carrying them), accepted and rejected samples per stream; autopilot times."""

    t0_autopilot_s: float = math.nan
    t1_autopilot_s: float = math.nan
    t0_wall_s: float = math.nan
    t1_wall_s: float = math.nan
    messages: Counter[str] = field(default_factory=Counter)
    decoded: Counter[str] = field(default_factory=Counter)
    carrier: dict[str, str] = field(default_factory=dict)
    accepted: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, Counter[str]] = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        """The window's length on the autopilot's clock (the wall's when that never moved)."""
        span = self.t1_autopilot_s - self.t0_autopilot_s
        return span if math.isfinite(span) and span > 0 else self.t1_wall_s - self.t0_wall_s


class _Observer:
    """Sees every message of the link (its ``observer``): counts within the window, keeps the
    latest message of each type, the signed/unsigned frames and the TIMESYNC replies."""

    def __init__(self, decoder: Decoder, wall: Callable[[], float]) -> None:
        self.decoder = decoder
        self.wall = wall
        self.window: _Window | None = None       # counting while set and not closed
        self.closed = False
        self.latest: dict[str, Any] = {}
        self.frames: Counter[bool] = Counter()   # signed? → frames
        self.timesync: list[tuple[float, float, float]] = []   # (sent, received, theirs) s
        self.sent_ns: set[int] = set()

    def __call__(self, _now_s: float, msg: Any) -> None:
        kind = msg.get_type()
        self.latest[kind] = msg
        self.frames[frame_signed(msg)] += 1
        if kind == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 in self.sent_ns:
            self.timesync.append((msg.ts1 / 1e9, self.wall(), msg.tc1 / 1e9))
        samples = self.decoder.decode(msg)
        if self.window is None or self.closed:
            return
        self.window.messages[kind] += 1
        for sample in samples:
            name = stream_name(sample)
            self.window.decoded[name] += 1
            self.window.carrier[name] = kind


def _counts(link: ArduPilotLink) -> tuple[dict[str, int], dict[str, Counter[str]]]:
    """Accepted samples and rejections per stream so far (the link's validators)."""
    streams = link.validators.streams
    return ({n: v.accepted for n, v in streams.items()},
            {n: Counter(v.rejected) for n, v in streams.items()})


def open_within(url: str, timeout_s: float) -> Transport:
    """:func:`open_transport` given at most ``timeout_s``: a TCP connect to a host that never
    answers would otherwise wait for the kernel's SYN retries (minutes)."""
    result: list[Transport | BaseException] = []

    def attempt() -> None:
        try:
            result.append(open_transport(url))
        except BaseException as exc:          # handed to the caller's thread
            result.append(exc)

    worker = threading.Thread(target=attempt, daemon=True)
    worker.start()
    worker.join(timeout_s)
    if not result:
        raise TransportError(f"connection {url!r} cannot be opened: no answer in "
                             f"{timeout_s:g} s")
    if isinstance(result[0], BaseException):
        raise result[0]
    return result[0]


def run_check(url: str | Any, vehicle_name: str = "tarot650", *,
              timeout_s: float = DEFAULT_TIMEOUT_S, window_s: float = DEFAULT_WINDOW_S,
              signing_key: bytes | None = None, wall: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep,
              period_s: float = 0.005) -> CheckReport:
    """Check ``url`` (a connection URL or an object with read/write) for ``vehicle_name``
    (module docstring). ``timeout_s``: wall seconds the whole check may take; ``window_s``:
    autopilot seconds the rates are measured over; ``signing_key``: sign with it (the
    autopilot has it). Raises ValueError for a URL that is malformed or cannot be opened."""
    if not (math.isfinite(timeout_s) and timeout_s > 0 and math.isfinite(window_s)
            and 0 < window_s < timeout_s):
        raise ValueError(f"window {window_s:g} s and timeout {timeout_s:g} s: need "
                         "0 < window < timeout")
    vehicle = load_named_vehicle(vehicle_name)
    started = wall()
    transport = open_within(url, timeout_s) if isinstance(url, str) else open_transport(url)
    observer = _Observer(Decoder(vehicle.servo_map), wall)
    link = ArduPilotLink(transport, servo_map=vehicle.servo_map, freshness=load_freshness(),
                         signing_key=signing_key, observer=observer,
                         signing_time=signing_timestamp(time.time()) if signing_key else 0)
    rates = streams_for(vehicle.n_motors)
    link.request_streams(rates)
    reads = [*SENSOR_PARAMS.values(), *AUTOPILOT_PARAMS]
    sent: Counter[str] = Counter()          # PARAM reads and AUTOPILOT_VERSION requests
    next_read_s = last_read_s = -math.inf
    next_sync_s = -math.inf
    settle_until = math.inf
    window: _Window | None = None
    try:
        while (now := wall() - started) < timeout_s:
            link.poll(now)
            if link.closed is not None:
                break
            if link.autopilot is not None:
                if now >= next_read_s:
                    if _send_reads(link, reads, observer, sent):
                        last_read_s = now
                    next_read_s = now + 1.0
                if now >= next_sync_s and len(observer.sent_ns) < TIMESYNC_COUNT:
                    ts1 = int(wall() * 1e9)
                    observer.sent_ns.add(ts1)
                    link.send_timesync(ts1)
                    next_sync_s = now + TIMESYNC_PERIOD_S
                resolved = all(r.state not in (PENDING, SENT)
                               for r in link.stream_status.values())
                if resolved and settle_until == math.inf:
                    settle_until = now + SETTLE_S
                clock_known = math.isfinite(link.autopilot_time_s)
                if window is None and now >= settle_until + (0.0 if clock_known else 1.0):
                    window = observer.window = _Window(link.autopilot_time_s, math.nan, now, now)
                    window.accepted, window.rejected = _counts(link)
                if window is not None and not observer.closed:
                    window.t1_autopilot_s, window.t1_wall_s = link.autopilot_time_s, now
                    if _window_done(window, window_s):
                        observer.closed = True
                        _close_window(window, link)
                if observer.closed and _reads_done(link, reads, observer, sent,
                                                   now - last_read_s >= 1.0):
                    break
            sleep(period_s)
        if window is not None and not observer.closed:
            observer.closed = True
            _close_window(window, link)
        report = CheckReport(url if isinstance(url, str) else repr(url), vehicle.name)
        report.items = _items(link, observer, window, vehicle, rates, signing_key, timeout_s)
        report.duration_s = wall() - started
        return report
    finally:
        link.close()


def _send_reads(link: ArduPilotLink, reads: list[str], observer: _Observer,
                sent: Counter[str]) -> bool:
    """(Re-)send each PARAM_REQUEST_READ not yet answered, and the AUTOPILOT_VERSION request,
    up to :data:`READ_ATTEMPTS` times each; whether anything was sent."""
    before = sum(sent.values())
    read_unanswered(link, reads, sent)
    if "AUTOPILOT_VERSION" not in observer.latest and sent["AUTOPILOT_VERSION"] < READ_ATTEMPTS:
        link.request_message("AUTOPILOT_VERSION")
        sent["AUTOPILOT_VERSION"] += 1
    return sum(sent.values()) > before


def read_unanswered(link: ArduPilotLink, names: Iterable[str], sent: Counter[str],
                    attempts: int = READ_ATTEMPTS) -> None:
    """PARAM_REQUEST_READ of each of ``names`` the autopilot has not answered yet, up to
    ``attempts`` sends each (counted in ``sent``); the caller paces the rounds."""
    for name in names:
        if name not in link.params and sent[name] < attempts:
            link.send_command(ParamRead(name))
            sent[name] += 1


def _reads_done(link: ArduPilotLink, reads: list[str], observer: _Observer,
                sent: Counter[str], round_over: bool) -> bool:
    """Every PARAM read and the AUTOPILOT_VERSION request answered — or sent
    :data:`READ_ATTEMPTS` times, the last a second ago (``round_over``) — and a
    TIMESYNC answered (or all of them sent)."""
    waiting = [n for n in reads if n not in link.params]
    if "AUTOPILOT_VERSION" not in observer.latest:
        waiting.append("AUTOPILOT_VERSION")
    given_up = round_over and all(sent[n] >= READ_ATTEMPTS for n in waiting)
    sync = bool(observer.timesync) or len(observer.sent_ns) >= TIMESYNC_COUNT
    return (not waiting or given_up) and sync


def _window_done(window: _Window, window_s: float) -> bool:
    """Whether ``window_s`` of the autopilot's clock (the wall's without one) have passed."""
    span = window.t1_autopilot_s - window.t0_autopilot_s
    if math.isfinite(span):
        return span >= window_s
    return window.t1_wall_s - window.t0_wall_s >= window_s   # no autopilot time: the wall's


def _close_window(window: _Window, link: ArduPilotLink) -> None:
    """Turn the cumulative accepted/rejected counts into the window's own."""
    accepted, rejected = _counts(link)
    window.accepted = {n: accepted[n] - window.accepted.get(n, 0) for n in accepted}
    window.rejected = {n: rejected[n] - window.rejected.get(n, Counter()) for n in rejected}


# --- the report ------------------------------------------------------------------------------
def _items(link: ArduPilotLink, observer: _Observer, window: _Window | None,
           vehicle: VehicleParams, rates: dict[str, float], signing_key: bytes | None,
           timeout_s: float) -> list[Item]:
    if link.autopilot is None:
        why = (f"; the link closed: {link.closed}" if link.closed else
               f"; {link.stats.bad_frames} frames rejected (unsigned or another key)"
               if link.stats.bad_frames else "")
        return [Item("link", "heartbeat", FAIL, f"no HEARTBEAT from the autopilot in "
                     f"{timeout_s:g} s{why}", "ArduPilot's HEARTBEAT (system 1)",
                     "the wiring and the port's SERIALn_PROTOCOL 2 / SERIALn_BAUD "
                     "(configs/ardupilot/companion.parm)")]
    items: list[Item] = []
    if window is None:
        items.append(Item("streams", "window", FAIL, "the stream requests were not all "
                          f"answered in {timeout_s:g} s", "", "a longer --timeout"))
    else:
        items += _stream_items(link, window, rates)
        items += _sensor_items(link, observer, window, rates)
    items += _autopilot_items(link, observer, vehicle)
    items += _link_items(link, observer, signing_key)
    return items


def _hz(count: int, seconds: float) -> float:
    return count / seconds if seconds > 0 else 0.0


def _stream_items(link: ArduPilotLink, window: _Window, rates: dict[str, float]) -> list[Item]:
    refused = link.refused
    items = []
    for name, rate in rates.items():
        got = _hz(window.messages[name], window.seconds)
        optional = name.startswith("ESC_TELEMETRY")
        status = OK if got >= RATE_FRACTION * rate else WARN if optional else FAIL
        fix = ""
        if name in refused:
            fix = f"SET_MESSAGE_INTERVAL {refused[name]}: the autopilot does not send it"
        elif status != OK and optional:
            fix = ("ESC telemetry (SITL: SIM_ESC_TELEM 1); motor FDI from ESC current is off "
                   "without it")
        elif status != OK and not window.messages[name]:
            fix = ("none received: ArduPilot sends a message only once it has its data "
                   "(LOCAL_POSITION_NED: once the EKF has a position), see the sensor rows")
        elif status != OK:
            fix = ("short of bandwidth: SERIAL2_BAUD 921 on the companion's port "
                   "(configs/ardupilot/companion.parm)")
        items.append(Item("streams", name, status, f"{got:.1f} Hz",
                          f"≥ {RATE_FRACTION * rate:g} Hz (requested {rate:g})", fix))
    return items


def _sensor_items(link: ArduPilotLink, observer: _Observer, window: _Window,
                  rates: dict[str, float]) -> list[Item]:
    items = []
    for stream in link.watchdog.freshness.required:
        param = SENSOR_PARAMS.get(stream, "")
        value = link.params.get(param)
        setting = f"{param} = {value:g}" if value is not None else f"{param} (not read)"
        carrier = window.carrier.get(stream)
        needed = rates.get(carrier, 0.0) if carrier else 0.0
        decoded = _hz(window.decoded[stream], window.seconds)
        accepted = _hz(window.accepted.get(stream, 0), window.seconds)
        reasons = ", ".join(f"{k} {v}" for k, v in window.rejected.get(stream, {}).items() if v)
        measured = (f"{decoded:.1f} Hz received, {accepted:.1f} Hz valid"
                    + (f" (rejected: {reasons})" if reasons else ""))
        detail = _sensor_detail(stream, observer)
        if detail:
            measured += f"; {detail}"
        need = f"≥ {RATE_FRACTION * needed:g} Hz" if needed else "its stream"
        if carrier is None or decoded < RATE_FRACTION * needed:
            items.append(Item("sensors", stream, FAIL, "no samples" if carrier is None
                              else measured, need, f"{setting}: enable it"))
        elif stream.startswith("lidar") or accepted >= RATE_FRACTION * needed:
            # on the ground a rangefinder reads below its minimum: received is what counts
            items.append(Item("sensors", stream, OK, measured, need))
        else:
            fix = ("wait for a 3D fix (open sky)" if stream.startswith("gps")
                   else f"its values are rejected ({reasons}): calibrate, check {param}")
            items.append(Item("sensors", stream, FAIL, measured, need + " valid", fix))
    esc = sorted(s for s in window.decoded if s.startswith("esc"))
    items.append(Item("sensors", "esc", INFO, f"ESC telemetry for {', '.join(esc)}" if esc
                      else "no ESC telemetry (motor FDI from ESC current off)"))
    return items


def _sensor_detail(stream: str, observer: _Observer) -> str:
    """The latest fix type and satellites of GPS ``stream`` (from its message's fields)."""
    if stream in ("gps1", "gps2"):
        msg = observer.latest.get("GPS_RAW_INT" if stream == "gps1" else "GPS2_RAW")
        if msg is None:
            return ""
        fix = enum_name("GPS_FIX_TYPE", msg.fix_type).removeprefix("GPS_FIX_TYPE_")
        return f"fix {fix} ({msg.fix_type}), {msg.satellites_visible} satellites"
    return ""


def _autopilot_items(link: ArduPilotLink, observer: _Observer,
                     vehicle: VehicleParams) -> list[Item]:
    ap = link.autopilot
    assert ap is not None
    params = link.params
    items = []
    kind = enum_name("MAV_TYPE", ap.vehicle_type)
    autopilot = enum_name("MAV_AUTOPILOT", ap.autopilot)
    motors = MOTORS_OF_TYPE.get(kind)
    frame_fix = (f"FRAME_CLASS {vehicle.servo_map.frame_class}, FRAME_TYPE "
                 f"{vehicle.servo_map.frame_type} (configs/ardupilot/), or --vehicle")
    ardupilot = autopilot == "MAV_AUTOPILOT_ARDUPILOTMEGA"
    items.append(Item("autopilot", "heartbeat",
                      OK if ardupilot and motors == vehicle.n_motors else FAIL,
                      f"{autopilot}, {kind} ({motors} motors)",
                      f"ArduPilot, {vehicle.n_motors} motors ({vehicle.name})",
                      "" if motors == vehicle.n_motors else frame_fix))
    items.append(Item("autopilot", "armed", FAIL if ap.armed else OK,
                      "armed" if ap.armed else "disarmed", "disarmed: the companion starts "
                      "on the ground (GUIDED, arm, take off)",
                      "land and disarm first" if ap.armed else ""))
    version = observer.latest.get("AUTOPILOT_VERSION")
    if version is None:
        items.append(Item("autopilot", "firmware", WARN, "no AUTOPILOT_VERSION",
                          f"ArduCopter ≥ {MIN_FIRMWARE[0]}.{MIN_FIRMWARE[1]}"))
    else:
        v = version.flight_sw_version
        major, minor, patch = v >> 24 & 0xFF, v >> 16 & 0xFF, v >> 8 & 0xFF
        release = enum_name("FIRMWARE_VERSION_TYPE", v & 0xFF).removeprefix(
            "FIRMWARE_VERSION_TYPE_")
        items.append(Item("autopilot", "firmware", OK if (major, minor) >= MIN_FIRMWARE
                          else FAIL, f"{major}.{minor}.{patch} {release}",
                          f"ArduCopter ≥ {MIN_FIRMWARE[0]}.{MIN_FIRMWARE[1]}",
                          "" if (major, minor) >= MIN_FIRMWARE else "update ArduCopter"))
    for name, want in (("FRAME_CLASS", vehicle.servo_map.frame_class),
                       ("FRAME_TYPE", vehicle.servo_map.frame_type)):
        got = params.get(name)
        items.append(Item("autopilot", name, OK if got == want else FAIL,
                          "not read" if got is None else f"{got:g}", f"{want} ({vehicle.name})",
                          "" if got == want else frame_fix))
    options = params.get("GUID_OPTIONS")
    thrust = options is not None and int(options) & GUID_OPTION_THRUST
    items.append(Item("autopilot", "GUID_OPTIONS",
                      FAIL if options is None else OK if thrust else WARN,
                      "not read" if options is None else f"{options:g}",
                      "bit 3 (8): attitude set-points' thrust is thrust",
                      "" if thrust else "GUID_OPTIONS 8 (the companion sets bit 3 itself "
                      "before an attitude set-point; companion.parm sets it at boot)"))
    for name, meaning in (("GUID_TIMEOUT", "s without a set-point before ArduCopter stops "
                           "the target's motion"),
                          ("FS_GCS_ENABLE", "the ground link's failsafe (0 = off)")):
        value = params.get(name)
        items.append(Item("autopilot", name, INFO, "not read" if value is None
                          else f"{value:g}", meaning))
    simulator = PROBE_PARAM in params
    items.append(Item("autopilot", "SIM_*", INFO, f"{PROBE_PARAM} answered: a simulator"
                      if simulator else f"{PROBE_PARAM} unanswered: an aircraft"))
    return items


def _link_items(link: ArduPilotLink, observer: _Observer, signing_key: bytes | None) -> list[Item]:
    signed, unsigned = observer.frames[True], observer.frames[False]
    items = []
    theirs = ("signed" if signed and not unsigned else "unsigned" if not signed
              else f"mixed ({signed} signed, {unsigned} unsigned)")
    ours = "we sign (--signing-key)" if signing_key else "we do not sign"
    if signed and signing_key is None:
        items.append(Item("link", "signing", FAIL, f"autopilot {theirs}, {ours}",
                          "the autopilot's key", _SIGNING_FIX))
    else:
        bad = link.stats.bad_frames if signing_key else 0   # unsigned, or another key
        items.append(Item("link", "signing", WARN if bad else OK,
                          f"autopilot {theirs}, {ours}"
                          + (f"; {bad} frames rejected" if bad else ""),
                          "both sides alike", _SIGNING_FIX if bad else ""))
    items.append(_timesync_item(observer.timesync))
    return items


def _timesync_item(replies: list[tuple[float, float, float]]) -> Item:
    """Clock offset (autopilot boot time − our monotonic clock, at the best round trip's
    midpoint) and the autopilot's clock rate over the replies (2.00× under ``--speedup 2``)."""
    if not replies:
        return Item("link", "TIMESYNC", WARN, "no reply", "an answer to TIMESYNC")
    sent, received, theirs = min(replies, key=lambda r: r[1] - r[0])
    offset_s = theirs - (sent + received) / 2.0
    text = f"offset {offset_s:+.3f} s, round trip {(received - sent) * 1e3:.1f} ms"
    first, last = min(replies), max(replies)
    if last[0] - first[0] > 0:
        text += f", autopilot clock {(last[2] - first[2]) / (last[0] - first[0]):.2f}x ours"
    return Item("link", "TIMESYNC", INFO, text, "(informational: runs use the autopilot's clock)")


# --- printing --------------------------------------------------------------------------------
def print_report(report: CheckReport, console: Any = None) -> None:
    """The report as a rich table, one section per group, and its verdict."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    style = {OK: "green", WARN: "yellow", FAIL: "bold red", INFO: "cyan"}
    table = Table(title=f"ftc check {report.url} ({report.vehicle})")
    for column in ("item", "status", "measured", "needed", "fix"):
        table.add_column(column, overflow="fold")
    group = None
    for item in report.items:
        if item.group != group:
            if group is not None:
                table.add_section()
            table.add_row(f"[bold]{item.group}[/]")
            group = item.group
        table.add_row(item.name, f"[{style[item.status]}]{item.status}[/]", item.measured,
                      item.needed, item.fix)
    console.print(table)
    failures = report.failures()
    if failures:
        console.print("[bold red]cannot fly[/]: " + "; ".join(
            f"{i.name}: {i.fix or i.measured}" for i in failures))
    else:
        console.print(f"[green]ready[/] ({report.duration_s:.1f} s)")
