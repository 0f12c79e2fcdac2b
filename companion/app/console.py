"""``ftc console --connect URL``: the live dashboard and the operator's fault-injection console.

This module owns the console's loop. :class:`ConsoleSession` is its body, on the caller's clock
(so a test runs it in lockstep): the companion's core in monitor mode (perception and FDI on
the link's data, nothing commanded — :mod:`companion.app.core`) inside the usual
:class:`~companion.app.session.FlightSession`, the :class:`VehicleProbe` that tells a simulator
from an aircraft, and the operator's lines executed by
:class:`~companion.app.console_commands.Executor`, whose actions it carries out (PARAM_SET /
SET_MODE on the link, faults in the core). :func:`run_console` is the live loop around it: the
dashboard (:mod:`companion.app.dashboard`) redrawn with rich ``Live``, the command lines from
stdin (readline completion and history on a terminal; a script otherwise, its end = ``quit``)
or from a loopback TCP socket (``--commands tcp:127.0.0.1:PORT``, one client at a time, replies
sent back) — never from a network address (:func:`loopback_endpoint`).

The run directory is the usual one (``flight.tlog``, ``timeseries.csv``, ``events.jsonl`` of the
contract's event kinds, ``summary.json`` with latencies from the first injection) plus
``console.jsonl``: one line per operator command (``{"t", "kind": "command", "source",
"command", "ok", "reply"}``) and per fault ended by its duration (``"kind": "ended"``).
Operator commands are not ``events.jsonl`` entries: the contract's event kinds are a closed set.
On ``quit``, end of input or Ctrl-C every SIM_* fault parameter is restored (the wind is left
as set: it is a setting, not a fault).
"""

from __future__ import annotations

import ipaddress
import json
import math
import queue
import socket
import sys
import termios
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.text import Text

from companion.app.console_commands import (PROBE_PARAM, Action, AddFault, ConsoleError,
                                            Executor, Inject, Outcome, RemoveFault,
                                            VehicleView, complete, parse)
from companion.app.core import Companion, CompanionConfigs, Phase
from companion.app.dashboard import render, snapshot_of
from companion.app.live import streams_for
from companion.app.run_dir import RunDirectory
from companion.app.scenario import Checks, Scenario
from companion.app.session import FlightSession
from companion.control.trajectory import Hold
from companion.faults import Fault
from companion.link import ArduPilotLink
from companion.link.commands import COPTER_MODES, ParamRead
from companion.model.params import VehicleParams, load_named_vehicle

Reply = Callable[[str], None]
DEFAULT_HISTORY = Path.home() / ".ftc_console_history"
PROMPT = "ftc> "
_MODE_NAMES = {number: name for name, number in COPTER_MODES.items()}


def loopback_endpoint(url: str) -> tuple[str, int]:
    """(host, port) of ``tcp:HOST:PORT`` when HOST is a loopback address; ValueError saying
    why otherwise — the console's command input must never listen on a network address."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] != "tcp" or not parts[2].isdigit():
        raise ValueError(f"--commands {url!r}: expected tcp:127.0.0.1:PORT")
    host, port = parts[1], int(parts[2])
    if not 1 <= port <= 65535:
        raise ValueError(f"--commands {url!r}: port {port} is out of range, allowed 1..65535")
    try:
        addresses = {info[4][0] for info in socket.getaddrinfo(host, port, socket.AF_INET)}
    except socket.gaierror:
        raise ValueError(f"--commands {url!r}: unknown host {host!r}") from None
    if not all(ipaddress.ip_address(a).is_loopback for a in addresses):
        raise ValueError(f"--commands {url!r}: the console's command input listens on loopback "
                         "only (127.0.0.1 or localhost), never on a network address — anyone "
                         "who reaches it could inject faults into the vehicle; use "
                         f"tcp:127.0.0.1:{port} (and an SSH tunnel from elsewhere)")
    return sorted(addresses)[0], port


def console_scenario(vehicle: str) -> Scenario:
    """The core's scenario in monitor mode: no trajectory of its own, no faults, no checks."""
    return Scenario(name="console", description="ftc console: the operator flies and injects",
                    source=Path("<console>"), vehicle=vehicle, duration_s=math.inf,
                    controller="ardupilot", perception="default", takeoff_altitude_m=0.0,
                    settle_s=0.0, trajectory=Hold((0.0, 0.0, 0.0), 0.0), companion_faults=(),
                    vehicle_faults=(), wind=None, checks=Checks())


class VehicleProbe:
    """Tells a simulator from an aircraft: PARAM_REQUEST_READ of :data:`PROBE_PARAM` every
    ``period_s`` once the autopilot is heard, ``attempts`` times; :attr:`simulator` is True
    once it is answered, False when every attempt went unanswered, None until then."""

    def __init__(self, attempts: int = 3, period_s: float = 1.0) -> None:
        self.attempts = attempts
        self.period_s = period_s
        self.simulator: bool | None = None
        self._sent = 0
        self._last = -math.inf

    def step(self, link: ArduPilotLink, t: float) -> None:
        if self.simulator is not None or link.autopilot is None:
            return
        if PROBE_PARAM in link.params:
            self.simulator = True
        elif t - self._last >= self.period_s:
            if self._sent == self.attempts:
                self.simulator = False
                return
            link.send_command(ParamRead(PROBE_PARAM))
            self._sent += 1
            self._last = t


class ConsoleSession:
    """The console over ``link`` for ``vehicle``, recorded in ``run`` (module docstring).
    Lines come in through :meth:`submit` (thread-safe) and are executed by :meth:`tick`;
    ``notify`` gets what happens without being asked (faults ended by their duration)."""

    def __init__(self, link: ArduPilotLink, vehicle: VehicleParams, run: RunDirectory, *,
                 allow_vehicle_faults: bool = False, notify: Reply = lambda text: None,
                 link_filters: str | None = None) -> None:
        self.link = link
        self.run = run
        scenario = console_scenario(vehicle.name)
        self.core = Companion(vehicle, scenario,
                              CompanionConfigs.for_scenario(scenario, link_filters), monitor=True)
        self.session = FlightSession(link, self.core, run)
        self.executor = Executor(vehicle, allow_vehicle_faults)
        self.probe = VehicleProbe()
        self.notify = notify
        self.quit = False
        self.first_fault_t: float | None = None
        self.log: deque[str] = deque(maxlen=6)        # the latest lines, for the dashboard
        self._inbox: queue.SimpleQueue[tuple[str, str, Reply]] = queue.SimpleQueue()
        self._pending: deque[tuple[str, str, Reply]] = deque()
        self._hold_until = -math.inf
        self._scheduled: dict[int, Fault] = {}       # injection number → the core's fault
        self._record = (run.path / "console.jsonl").open("w")

    def submit(self, line: str, reply: Reply, source: str = "stdin") -> None:
        """Queue one operator line; ``reply`` gets its answer (from the :meth:`tick` thread)."""
        self._inbox.put((line, source, reply))

    def view(self) -> VehicleView:
        origin, autopilot = self.link.origin, self.link.autopilot
        return VehicleView(
            simulator=self.probe.simulator,
            origin=origin,
            companion_ready=self.core.phase is Phase.MONITOR, phase=self.core.phase.value,
            mode="" if autopilot is None else _MODE_NAMES.get(autopilot.custom_mode,
                                                              str(autopilot.custom_mode)),
            armed=autopilot is not None and autopilot.armed)

    def tick(self, t: float) -> None:
        """One pass at console time ``t`` (s): link and core, the probe, the operator's lines
        due, the faults whose duration ended."""
        self.session.tick(t)
        self.probe.step(self.link, t)
        while True:
            try:
                self._pending.append(self._inbox.get_nowait())
            except queue.Empty:
                break
        while self._pending and t >= self._hold_until and not self.quit:
            self._execute(*self._pending.popleft(), t)
        ended = self.executor.tick(t)
        if ended is not None:
            self._apply(ended.actions, t)
            self._write(t, "ended", None, None, ended)
            self.notify(ended.message)

    def close(self, t: float) -> dict:
        """Restore every SIM_* fault parameter, write summary.json; returns it. The caller
        closes the link and the run directory."""
        self._apply(self.executor.finish(), t)
        self._record.close()
        autopilot = self.link.autopilot
        summary, _ = self.session.summary(
            seed=None, duration_s=t, landed=autopilot is not None and not autopilot.armed,
            first_fault_t=self.first_fault_t,
            extra={"console": {"simulator": self.probe.simulator,
                               "injections": self.executor.injected}})
        return summary

    def _execute(self, line: str, source: str, reply: Reply, t: float) -> None:
        if not line.strip():
            return
        try:
            command = parse(line)
        except ConsoleError as exc:
            outcome = Outcome(False, str(exc))
        else:
            outcome = self.executor.execute(command, t, self.view())
            if outcome.ok and isinstance(command, Inject) and self.first_fault_t is None:
                self.first_fault_t = t
        self._apply(outcome.actions, t)
        self._hold_until = t + outcome.wait_s
        self.quit = self.quit or outcome.quit
        self._write(t, "command", source, line.strip(), outcome)
        reply(outcome.message if outcome.ok else f"error: {outcome.message}")

    def _apply(self, actions: list[Action], t: float) -> None:
        for action in actions:
            if isinstance(action, AddFault):
                self._scheduled[action.injection.number] = self.core.add_fault(
                    action.injection.fault, t)
            elif isinstance(action, RemoveFault):
                self.core.remove_fault(self._scheduled.pop(action.injection.number))
            else:
                self.link.send_command(action)

    def _write(self, t: float, kind: str, source: str | None, command: str | None,
               outcome: Outcome) -> None:
        entry = {"t": round(t, 4), "kind": kind, "source": source, "command": command,
                 "ok": outcome.ok, "reply": outcome.message}
        self._record.write(json.dumps(entry) + "\n")
        self._record.flush()
        first = outcome.message.splitlines()[0] if outcome.message else ""
        self.log.append(f"{t:7.2f}  {command or kind}  → {'' if outcome.ok else 'error: '}"
                        f"{first}")


# --- command sources --------------------------------------------------------------------------
Submit = Callable[[str, Reply, str], None]


@dataclass
class StdinCommands:
    """Lines from stdin: through readline on a terminal (completion with
    :func:`~companion.app.console_commands.complete`, history in ``history_file``), plain lines
    from a script otherwise. The end of input submits ``quit``."""

    submit: Submit
    reply: Reply
    history_file: Path
    tty: bool

    def start(self) -> None:
        if self.tty:
            self._set_up_readline()
        threading.Thread(target=self._run, name="console-stdin", daemon=True).start()

    def _set_up_readline(self) -> None:
        import readline

        def completer(text: str, state: int) -> str | None:
            words = complete(readline.get_line_buffer()[:readline.get_endidx()])
            return f"{words[state]} " if state < len(words) else None

        readline.set_completer(completer)
        readline.set_completer_delims(" \t")
        readline.parse_and_bind("bind ^I rl_complete" if "libedit" in (readline.__doc__ or "")
                                else "tab: complete")
        self.history_file.touch(exist_ok=True)
        readline.read_history_file(self.history_file)

    def _run(self) -> None:
        while True:
            try:
                line = input(PROMPT) if self.tty else sys.stdin.readline()
            except (EOFError, OSError):
                break
            if not self.tty and not line:
                break
            if self.tty and line.strip():
                import readline

                readline.append_history_file(1, self.history_file)
            self.submit(line, self.reply, "stdin")
        self.submit("quit", self.reply, "stdin")


class SocketCommands:
    """Lines from TCP clients of a loopback listener (one client at a time); each line's
    reply is sent back to its client, its lines ending with an empty line."""

    def __init__(self, submit: Submit, address: tuple[str, int]) -> None:
        self.submit = submit
        self._listener = socket.create_server(address)
        self.address: tuple[str, int] = self._listener.getsockname()[:2]

    def start(self) -> None:
        threading.Thread(target=self._run, name="console-socket", daemon=True).start()

    def close(self) -> None:
        self._listener.close()

    def _run(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return                         # closed
            with client, client.makefile("r", encoding="utf-8") as lines:
                def reply(text: str, client: socket.socket = client) -> None:
                    try:
                        client.sendall((text + "\n\n").encode())
                    except OSError:
                        pass                   # the client left; the record has the reply
                for line in lines:
                    self.submit(line, reply, "tcp")


# --- the live loop ----------------------------------------------------------------------------
class _TerminalState:
    """The terminal's settings at the start, put back at the end: readline, blocked in the
    stdin thread when the console ends, would leave it in its own mode."""

    def __init__(self, tty: bool) -> None:
        self._saved = termios.tcgetattr(sys.stdin.fileno()) if tty else None

    def restore(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._saved)
            print(file=sys.stderr)


def _screen(session: ConsoleSession, url: str) -> Group:
    view = session.view()
    kind = {True: "simulator", False: "real aircraft", None: "probing"}[view.simulator]
    label = f"{url} · {view.mode or '?'} {'armed' if view.armed else 'disarmed'} · {kind}"
    log = Text("\n".join(session.log) or "type `help`", overflow="ellipsis", no_wrap=True)
    return Group(render(snapshot_of(session.session, label)), Panel(log, title="console"),
                 Text(""))


def run_console(url: str, out_dir: str | Path, *, vehicle_name: str = "tarot650",
                allow_vehicle_faults: bool = False, commands: str | None = None,
                history_file: Path | None = None, console: Console | None = None,
                refresh_hz: float = 4.0, period_s: float = 0.0025,
                ready: Callable[[tuple[str, int] | None], None] | None = None,
                link_filters: str | None = None) -> dict:
    """The console against ``url`` until ``quit``, end of stdin or Ctrl-C (module docstring);
    ``commands``: ``tcp:127.0.0.1:PORT`` instead of stdin (ValueError, before connecting,
    for anything but a loopback address); ``history_file``: readline's (default
    :data:`DEFAULT_HISTORY`); ``ready`` is called with the command socket's
    address (None for stdin) once commands are taken; ``link_filters``: what the link's sensor
    stamps mean (:meth:`CompanionConfigs.for_scenario`). Returns summary.json."""
    address = None if commands is None else loopback_endpoint(commands)
    vehicle = load_named_vehicle(vehicle_name)
    console = console or Console()
    run = RunDirectory(out_dir, epoch_unix_s=time.time())
    link = ArduPilotLink(url, servo_map=vehicle.servo_map, recorder=run.tlog)
    link.request_streams(streams_for(vehicle.n_motors))
    tty = address is None and sys.stdin.isatty() and console.is_terminal
    session = ConsoleSession(link, vehicle, run, allow_vehicle_faults=allow_vehicle_faults,
                             link_filters=link_filters,
                             notify=console.print)
    source: StdinCommands | SocketCommands = (
        StdinCommands(session.submit, console.print, history_file or DEFAULT_HISTORY, tty)
        if address is None
        else SocketCommands(session.submit, address))
    terminal = _TerminalState(tty)
    start = time.monotonic()
    t = 0.0
    try:
        with Live(console=console, auto_refresh=False, redirect_stdout=False,
                  redirect_stderr=False) as live:
            source.start()
            if ready is not None:
                ready(None if isinstance(source, StdinCommands) else source.address)
            next_draw = 0.0
            while not session.quit:
                t = time.monotonic() - start
                session.tick(t)
                if t >= next_draw:
                    next_draw = t + 1.0 / refresh_hz
                    live.update(_screen(session, url), refresh=True)
                    if tty:    # the line being typed, back under the redrawn dashboard
                        import readline

                        console.file.write(PROMPT + readline.get_line_buffer())
                        console.file.flush()
                time.sleep(period_s)
    except KeyboardInterrupt:
        pass
    finally:
        terminal.restore()
        if isinstance(source, SocketCommands):
            source.close()
        try:
            summary = session.close(t)
        finally:
            run.close()
            link.close()
    return summary
