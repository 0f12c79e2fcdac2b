"""The real-ArduPilot tier's harness: ``arducopter`` processes, a second MAVLink connection.

Skipped as a whole unless ``ARDUPILOT_SITL`` names an ``arducopter`` binary (``.ci/run`` sets
it when ``../shared/ardupilot/bin/arducopter`` is beside the project).

* :class:`ArduCopter` starts the binary from a temporary directory with ``-w -I N`` and the
  defaults ``default_params/copter.parm`` + ``configs/ardupilot/ftc_sensors.parm`` (octa-quad:
  + ``copter-octaquad.parm``, FRAME_CLASS 4 / FRAME_TYPE 1, ``--model octa-quad``; ``scripts``:
  a directory of Lua scripts copied to its ``./scripts``), waits for
  its TCP port and kills its process group at the end whatever happened. ``N`` is distinct per
  process and per xdist worker (ports 5760 + 10·N, SERIAL1 5762 + 10·N) and skips instances
  whose ports are taken (other engineers' ``-I0``).
* :class:`SimParams`: a second connection (SERIAL1) that sets ``SIM_*`` (any) parameters and
  records the monotonic time of ArduPilot's PARAM_VALUE echo; it also reads HEARTBEAT,
  switches modes and force-disarms (the "pilot" of the issue-17 tests).
* ``quad``: one quad instance per session and worker (EKF3 needs 20–40 s for a position after
  start, a re-arm after landing needs none), handed to each test on the ground and disarmed,
  restarted if a test killed it; every SIM_* fault of ``FAULT_FREE`` a test set is cleared
  after it. ``octa_quad``: the same for one ``--model octa-quad`` per module.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.model.params import config_dir

BINARY = os.environ.get("ARDUPILOT_SITL")
#: ArduPilot SITL's --speedup for the tier (the live run's clock follows the autopilot's)
SPEEDUP = float(os.environ.get("ARDUPILOT_SPEEDUP", "4"))
#: the octa-quad's in test_octa_mixer.py and test_octa_perception.py: at 4x on two loaded
#: cores its Lua mixer answered a request 9.3 autopilot s late and the motor detector named a
#: second failure 4.1 s late or never (README "Speed-up")
OCTA_SPEEDUP = float(os.environ.get("ARDUPILOT_OCTA_SPEEDUP", str(min(SPEEDUP, 2.0))))
#: the wind test's quad (``wind_quad``): at 4x on two loaded cores the companion falls behind
#: the autopilot's clock in bursts, and the wind observer (stepped every control period)
#: strayed past its bound in 1 of 2 runs (README "Speed-up")
WIND_SPEEDUP = float(os.environ.get("ARDUPILOT_WIND_SPEEDUP", str(min(SPEEDUP, 2.0))))
HAVE_BINARY = bool(BINARY) and Path(BINARY).is_file() and os.access(BINARY, os.X_OK)
SHARED = Path(BINARY).resolve().parent.parent if HAVE_BINARY else None
HERE = Path(__file__).resolve().parent

#: what ArduPilot's sensor stamps mean, for every live run of the tier (configs/filters/
#: ardupilot.toml: GPS fixes stamped on reception, SIM_GPSn_LAG_MS = 0.1 s after the
#: measurement): what `ftc run` and `ftc console` fly with by default
LINK_FILTERS = "ardupilot"
_instance_counter = itertools.count()
#: where each arducopter runs (its eeprom.bin, logs/, terrain/): memory (tmpfs) where the
#: machine has it. On the disk, beside the main suite's writes, arducopter froze for 1–4 wall
#: seconds in CI (its time_usec advanced 0.02–0.12 s meanwhile, then caught up in a burst):
#: the companion saw every stream stale at once and fell back, and TIMESYNC measured its clock
#: at 1.49× instead of 2×.
SCRATCH = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


#: wall seconds the live runs' AutopilotClock waits for a frozen autopilot clock before the
#: wall takes over (companion/link/clock.py STALL_S: 0.5 s). ArduPilot SITL's physics runs
#: inside arducopter, so when the host does not schedule arducopter the simulated vehicle is
#: frozen too — nothing is flying blind — but at 0.5 s the companion reads the host's stall as
#: a frozen autopilot and falls back on "stale" inputs. Seen in CI beside the main suite: the
#: autopilot's time_usec advanced 0.12 s over 1.75 wall s mid-flight (octa-quad, twice in one
#: run). Frozen-autopilot detection itself is tested against our simulated vehicle
#: (tests/integration/test_hostile_vehicle.py) with the default.
SITL_STALL_S = 3.0


@pytest.fixture(autouse=True)
def _host_stalls_freeze_the_simulation(monkeypatch) -> None:
    """Every live run in the tier uses SITL_STALL_S (see there)."""
    import companion.app.live as live
    from companion.link.clock import AutopilotClock

    monkeypatch.setattr(live, "AutopilotClock",
                        functools.partial(AutopilotClock, stall_s=SITL_STALL_S))


def pytest_collection_modifyitems(config, items) -> None:
    skip = pytest.mark.skip(reason="ARDUPILOT_SITL does not name an arducopter binary")
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.ardupilot)
            if not HAVE_BINARY:
                item.add_marker(skip)


def _ports_free(n: int) -> bool:
    for port in (5760 + 10 * n, 5762 + 10 * n, 5763 + 10 * n):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("0.0.0.0", port))      # arducopter binds every interface
            except OSError:
                return False
    return True


def _next_instance() -> int:
    """A -I N no other test of this run uses (30 per xdist worker), whose ports are free."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    base = 10 + 30 * int(worker[2:] or 0)
    for _ in range(30):
        n = base + next(_instance_counter) % 30
        if _ports_free(n):
            return n
    raise RuntimeError("no free ArduPilot SITL instance number")


def _listening(port: int) -> bool:
    """Whether a TCP socket listens on ``port`` (from /proc/net/tcp: no probe connection)."""
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] == "0A" and int(fields[1].rsplit(":", 1)[1], 16) == port:
                return True
    return False


def mavlink(url: str, timeout_s: float = 30.0):
    """A pymavlink connection to ``url`` (as system 255 / a GCS) once it accepts; HEARTBEAT sent
    so ArduPilot streams to it."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            conn = mavutil.mavlink_connection(url, source_system=245, source_component=190,
                                              autoreconnect=False)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                            0, 0, 0)
    return conn


class ArduCopter:
    """One ``arducopter`` process (module docstring)."""

    def __init__(self, model: str = "quad", speedup: float = 1.0,
                 extra_defaults: tuple[Path, ...] = (),
                 before_boot: Callable[[int], None] | None = None,
                 scripts: Path | None = None) -> None:
        assert HAVE_BINARY and SHARED is not None
        self.model, self.speedup = model, speedup
        self.instance = _next_instance()
        if before_boot is not None:            # e.g. the JSON physics backend of instance N
            before_boot(self.instance)
        self.port = 5760 + 10 * self.instance
        self.url = f"tcp:127.0.0.1:{self.port}"
        self.serial1_url = f"tcp:127.0.0.1:{self.port + 2}"
        self.workdir = Path(tempfile.mkdtemp(prefix=f"arducopter-I{self.instance}-",
                                             dir=SCRATCH))
        defaults = [SHARED / "default_params" / "copter.parm",
                    config_dir() / "ardupilot" / "ftc_sensors.parm"]
        if model == "octa-quad":
            octa = self.workdir / "octaquad.parm"
            octa.write_text("FRAME_CLASS 4\nFRAME_TYPE 1\n")
            defaults += [SHARED / "default_params" / "copter-octaquad.parm", octa]
        defaults += list(extra_defaults)
        if scripts is not None:            # Lua scripts run from ./scripts (SCR_ENABLE 1)
            shutil.copytree(scripts, self.workdir / "scripts")
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            [str(BINARY), "--model", model, "--speedup", f"{speedup:g}", "-w",
             f"-I{self.instance}", "--defaults", ",".join(str(p) for p in defaults)],
            cwd=self.workdir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)
        try:
            self._wait_port(30.0)
        except BaseException:
            self.kill()
            raise

    def _wait_port(self, timeout_s: float) -> None:
        """Wait for SERIAL0 to listen, then boot the autopilot: SITL waits for a client on
        SERIAL0 before it starts; this one waits for a HEARTBEAT, closes, and SERIAL0 listens
        again for the companion (a client that closes before SITL accepted it would make SITL
        drop the next one). SERIAL1 then answers too."""
        deadline = time.monotonic() + timeout_s
        while not _listening(self.port):
            if self.proc.poll() is not None:
                raise RuntimeError(f"arducopter exited with {self.proc.returncode} at start")
            if time.monotonic() > deadline:
                raise TimeoutError(f"arducopter -I{self.instance}: no TCP port after "
                                   f"{timeout_s} s")
            time.sleep(0.1)
        boot = mavlink(self.url, timeout_s)
        try:
            if boot.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s) is None:
                raise TimeoutError(f"arducopter -I{self.instance}: no HEARTBEAT")
        finally:
            boot.close()
        while not _listening(self.port):                 # SITL saw the close and re-listens
            if time.monotonic() > deadline:
                raise TimeoutError(f"arducopter -I{self.instance}: SERIAL0 not listening")
            time.sleep(0.05)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL the process group (idempotent), remove the scratch directory."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass
        shutil.rmtree(self.workdir, ignore_errors=True)


class SimParams:
    """A second MAVLink connection (SERIAL1): SIM_* parameters, modes, disarm, HEARTBEAT.

    A background thread reads everything; :attr:`boot_s` follows the autopilot's clock (ATTITUDE
    at 50 Hz), :attr:`echoes` keeps ``name → [(boot s, value)]`` of every PARAM_VALUE,
    :attr:`heartbeat` the last HEARTBEAT from the autopilot."""

    def __init__(self, url: str, alive: Callable[[], bool] = lambda: True) -> None:
        self.conn = mavlink(url)
        self.alive = alive
        self.boot_s = -math.inf          # the autopilot's latest time_boot_ms seen here (s)
        self.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                        mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000,
                                        0, 0, 0, 0, 0)
        self.echoes: dict[str, list[tuple[float, float]]] = {}
        self.sent_at: dict[str, float] = {}   # name → boot s of its latest set()'s first send
        self.heartbeat = None
        self.messages: list[tuple[float, object]] = []   # (boot s, message) of kinds in keep
        self.keep: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set() and self.alive():
            try:     # not blocking: pymavlink prints "EOF on TCP socket" on every read of a
                msg = self.conn.recv_match(blocking=False)   # dead autopilot's socket
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if now - last_hb > 1.0:
                try:
                    self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                                 mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                except OSError:
                    return
                last_hb = now
            if msg is None:
                time.sleep(0.002)
                continue
            kind = msg.get_type()
            if kind == "ATTITUDE":
                self.boot_s = max(self.boot_s, msg.time_boot_ms / 1000.0)
            with self._lock:
                if kind == "PARAM_VALUE":
                    self.echoes.setdefault(msg.param_id, []).append((self.boot_s,
                                                                     msg.param_value))
                elif kind == "HEARTBEAT" and msg.get_srcSystem() == 1 \
                        and msg.get_srcComponent() == 1:
                    self.heartbeat = msg
                if kind in self.keep:
                    self.messages.append((self.boot_s, msg))

    def set(self, name: str, value: float, timeout_s: float = 5.0) -> float:
        """PARAM_SET ``name`` = ``value`` (re-sent each second); the autopilot's time (boot s,
        ±1 ATTITUDE period) of the PARAM_VALUE echo that shows it. :attr:`sent_at` keeps the
        autopilot's time when it was first sent: ArduPilot applies a parameter before it
        queues the echo, so the value may act from then (the echo can come ~0.2 s later on a
        loaded machine)."""
        sent_at = self.sent_at[name] = self.boot_s
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                self.conn.mav.param_set_send(1, 1, name.encode(), float(value),
                                             mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
                next_send = time.monotonic() + 1.0
            with self._lock:
                for t, v in self.echoes.get(name, []):
                    if t >= sent_at and abs(v - value) <= 1e-6 * max(1.0, abs(value)):
                        return t
            time.sleep(0.01)
        raise TimeoutError(f"no PARAM_VALUE echo of {name} = {value}")

    def force_disarm(self) -> None:
        self.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                        0, 21196, 0, 0, 0, 0, 0)

    def armed(self) -> bool | None:
        hb = self.heartbeat
        return None if hb is None else bool(hb.base_mode
                                            & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def custom_mode(self) -> int | None:
        hb = self.heartbeat
        return None if hb is None else hb.custom_mode

    def wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.05)
        return predicate()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()


COPTER = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "LAND": 9}


def set_mode(sim: SimParams, name: str) -> None:
    sim.conn.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER[name])


class Mission:
    """A ``status`` callback for ``run_live`` that maps run time (the autopilot's clock, from
    the run's start) to the autopilot's boot time seen on ``sim``, records when each phase
    began (run time) and runs actions a given time into a phase."""

    def __init__(self, sim: SimParams) -> None:
        self.sim = sim
        self.offset: float | None = None     # boot s − run s
        self.phases: dict[str, float] = {}

    def status(self, line: str) -> None:
        t, _, phase = line.split()
        if self.offset is None and math.isfinite(self.sim.boot_s):
            self.offset = self.sim.boot_s - float(t)
        self.phases.setdefault(phase, float(t))

    def run_time(self, boot_s: float) -> float:
        assert self.offset is not None
        return boot_s - self.offset

    def now(self) -> float:
        return self.run_time(self.sim.boot_s)

    def at_phase(self, phase: str, delay_s: float, action: Callable[[], None],
                 timeout_s: float = 120.0) -> threading.Thread:
        """Run ``action`` ``delay_s`` (autopilot seconds) after ``phase`` began, in a thread."""
        def go() -> None:
            deadline = time.monotonic() + timeout_s
            while phase not in self.phases and time.monotonic() < deadline:
                time.sleep(0.01)
            if phase not in self.phases:
                return
            while self.now() < self.phases[phase] + delay_s and time.monotonic() < deadline:
                time.sleep(0.005)
            action()
        thread = threading.Thread(target=go, daemon=True)
        thread.start()
        return thread


#: SIM_WIND_T 1 = "no limit": ArduPilot SITL's default (0, "sqrt") scales SIM_WIND_SPD by
#: sqrt(altitude / SIM_WIND_T_ALT) below SIM_WIND_T_ALT (60 m), so "5 m/s" blows 1.1 m/s at 3 m
#: (SITL_State.cpp ``_simulator_servos``, WIND_TYPE_SQRT). The wind tests set it to 1.
WIND_NO_LIMIT = 1.0


def wind_ramp(t0_s: float, t1_s: float, speed0: float, speed1: float,
              step_s: float = 0.25) -> list[tuple[float, str, float]]:
    """A ramp of SIM_WIND_SPD from ``speed0`` at ``t0_s`` to ``speed1`` at ``t1_s`` (m/s,
    seconds into a phase) as steps ``step_s`` apart, for :func:`param_schedule`. SITL low-passes
    each change itself (``wind_speed_active = 0.95·active + 0.05·SIM_WIND_SPD`` per physics
    step, a time constant of ≈ 20 physics steps), so a ramp is made of steps."""
    n = max(1, math.ceil((t1_s - t0_s) / step_s))
    return [(t0_s + (t1_s - t0_s) * k / n, "SIM_WIND_SPD", speed0 + (speed1 - speed0) * k / n)
            for k in range(n + 1)]


def param_schedule(mission: Mission, phase: str,
                   steps: list[tuple[float, str, float]]) -> threading.Thread:
    """Set parameters in flight, ``steps`` = (seconds into ``phase``, name, value) in time
    order, from one thread (SimParams.set each: the autopilot applies it before it echoes);
    SIM_WIND_SPD / SIM_WIND_DIR / SIM_WIND_TURB steps and ramps (:func:`wind_ramp`). The echo
    times are in ``mission.sim.echoes``."""
    def go() -> None:
        for delay_s, name, value in steps:
            done = threading.Event()
            mission.at_phase(phase, delay_s, done.set)
            done.wait(120.0)
            try:
                mission.sim.set(name, value, timeout_s=3.0)
            except (TimeoutError, OSError):
                return
    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    return thread


def take_off(sim, altitude_m: float, timeout_s: float = 30.0) -> None:
    """GUIDED, arm (retried until EKF3 has a position), MAV_CMD_NAV_TAKEOFF, up to 90 %.

    ``sim.keep`` must hold GLOBAL_POSITION_INT (the height), STATUSTEXT and COMMAND_ACK (what
    a failure message quotes)."""
    deadline = time.monotonic() + timeout_s
    while not (sim.armed() and sim.custom_mode() == 4):
        assert time.monotonic() < deadline, "would not arm in GUIDED: " + " | ".join(
            map(str, said(sim)[-10:]))
        set_mode(sim, "GUIDED")            # refused until EKF3 has a position
        sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                       1, 0, 0, 0, 0, 0, 0)
        sim.wait(lambda: bool(sim.armed()) and sim.custom_mode() == 4, 1.0)

    def height() -> float:
        with sim._lock:
            pos = [m for _, m in sim.messages if m.get_type() == "GLOBAL_POSITION_INT"]
        return pos[-1].relative_alt / 1000.0 if pos else 0.0
    while height() < 0.2:                 # re-sent until it climbs (armed: auto-disarm in 10 s)
        assert time.monotonic() < deadline and sim.armed(), (
            f"no climb, mode {sim.custom_mode()}, height {height():.2f} m: "
            + " | ".join(map(str, said(sim)[-25:])))
        sim.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                                       0, 0, 0, 0, 0, 0, altitude_m)
        sim.wait(lambda: height() >= 0.2, 1.0)
    assert sim.wait(lambda: height() >= 0.9 * altitude_m, 10.0), f"height {height()} m"


def said(sim) -> list[tuple]:
    """SERIAL1's STATUSTEXT and COMMAND_ACK so far (for failure messages)."""
    with sim._lock:
        return [(round(t, 2), m.get_type(), getattr(m, "text", None) or
                 (getattr(m, "command", None), getattr(m, "result", None)))
                for t, m in sim.messages if m.get_type() in ("STATUSTEXT", "COMMAND_ACK")]


def land_and_disarm(sim: SimParams, timeout_s: float = 40.0) -> bool:
    """Bring the vehicle down (LAND, re-sent every 5 s while it is armed and not in LAND) and
    wait for it to disarm."""
    deadline = time.monotonic() + timeout_s
    while sim.armed():
        if time.monotonic() >= deadline:
            return False
        if sim.custom_mode() != COPTER["LAND"]:
            set_mode(sim, "LAND")
        sim.wait(lambda: sim.armed() is False, min(5.0, deadline - time.monotonic()))
    return True


@pytest.fixture(scope="session")
def quad_holder() -> Iterator[list[ArduCopter]]:
    """The session's quad (one per xdist worker), started on first use, restarted when a test
    killed it (the lost-link test)."""
    yield from _killed_at_the_end()


def _killed_at_the_end() -> Iterator[list[ArduCopter]]:
    """A holder of autopilots, every one of them killed when the holder's scope ends."""
    holder: list[ArduCopter] = []
    try:
        yield holder
    finally:
        for copter in holder:
            copter.kill()


#: every SIM_* fault a test of this tier sets and its fault-free value, and every parameter the
#: recovery layer changes (GPS selection, IMU use, EKF3 height source, mixer) with ArduCopter's
#: default (reset after each test that touched them: a test that fails half-way must not leave
#: the next one on GPS2)
FAULT_FREE = {"SIM_GPS1_GLTCH_X": 0.0, "SIM_GPS1_GLTCH_Y": 0.0, "SIM_GPS2_GLTCH_X": 0.0,
              "SIM_GPS2_GLTCH_Y": 0.0, "SIM_GYR_FAIL_MSK": 0.0, "SIM_ENGINE_FAIL": 0.0,
              "SIM_ENGINE_MUL": 1.0, "SIM_WIND_SPD": 0.0, "SIM_WIND_TURB": 0.0,
              "SIM_WIND_DIR": 180.0, "SIM_WIND_T": 0.0,
              "GPS_AUTO_SWITCH": 1.0, "GPS_PRIMARY": 0.0, "INS_USE": 1.0, "INS_USE2": 1.0,
              "FTC_MIX": 0.0, "EK3_SRC1_POSZ": 1.0, "SIM_SONAR_POS_Z": 0.0}


def _on_the_ground(holder: list[ArduCopter], model: str, speedup: float | None = None,
                   **launch) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The holder's vehicle (started with ``launch``, :class:`ArduCopter`'s keywords, at
    ``speedup``, by default :data:`SPEEDUP`, or restarted if dead) on the ground, disarmed,
    with a SERIAL1 connection; afterwards every fault in FAULT_FREE that a test set is cleared
    and the vehicle landed."""
    def start() -> None:
        holder.append(ArduCopter(model, speedup=SPEEDUP if speedup is None else speedup,
                                 **launch))

    if not holder or not holder[-1].alive:
        start()
    copter = holder[-1]
    sim = SimParams(copter.serial1_url, lambda: copter.alive)
    try:
        assert sim.wait(lambda: sim.heartbeat is not None, 30), "no HEARTBEAT on SERIAL1"
        if not land_and_disarm(sim):
            # one stuck autopilot (seen once in CI: armed for minutes after a LAND, cause not
            # found) must not fail every later test: this one gets a fresh autopilot
            hb = sim.heartbeat
            print(f"HARNESS: vehicle would not land and disarm (mode {hb.custom_mode}, "
                  f"base_mode {hb.base_mode}): restarting the autopilot")
            sim.close()
            copter.kill()
            start()
            copter = holder[-1]
            sim = SimParams(copter.serial1_url, lambda: copter.alive)
            assert sim.wait(lambda: sim.heartbeat is not None, 30), "no HEARTBEAT on SERIAL1"
        yield copter, sim
    finally:
        if copter.alive:
            with sim._lock:
                touched = [n for n in FAULT_FREE if n in sim.echoes]
            for name in touched:
                try:
                    sim.set(name, FAULT_FREE[name], timeout_s=3.0)
                except (TimeoutError, OSError):
                    pass
            land_and_disarm(sim)
        sim.close()


@pytest.fixture
def quad(quad_holder: list[ArduCopter]) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The session's quad on the ground, disarmed, with a SERIAL1 connection to it."""
    yield from _on_the_ground(quad_holder, "quad")


@pytest.fixture(scope="module")
def wind_quad_holder(quad_holder: list[ArduCopter]) -> Iterator[list[ArduCopter]]:
    """A quad at :data:`WIND_SPEEDUP` for the module; the session's quad is killed first so
    that the two never run at once (a later test restarts it)."""
    for copter in quad_holder:
        copter.kill()
    yield from _killed_at_the_end()


@pytest.fixture
def wind_quad(wind_quad_holder: list[ArduCopter]) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The module's :data:`WIND_SPEEDUP` quad on the ground, disarmed, with SERIAL1."""
    yield from _on_the_ground(wind_quad_holder, "quad", speedup=WIND_SPEEDUP)


@pytest.fixture(scope="module")
def octa_holder() -> Iterator[list[ArduCopter]]:
    """The module's octa-quad (``--model octa-quad``, FRAME_CLASS 4 / FRAME_TYPE 1), killed at
    the module's end so that it never idles beside the next module's quad."""
    yield from _killed_at_the_end()


@pytest.fixture
def octa_quad(octa_holder: list[ArduCopter]) -> Iterator[tuple[ArduCopter, SimParams]]:
    """The module's octa-quad on the ground, disarmed, with a SERIAL1 connection to it."""
    yield from _on_the_ground(octa_holder, "octa-quad")
