"""Fail octa-quad motors on real ArduCopter SITL running ftc_mixer.lua, with no companion.

Laptop only (README "Octorotor FTC on ArduPilot": the partial-failure, yaw-free and heap
measurements). Starts ``arducopter --model octa-quad`` (``$ARDUPILOT_SITL``, default
``../shared/ardupilot/bin/arducopter``) in a scratch directory with ``ftc ardupilot-script``'s
script (``--no-yaw-free``: without its yaw-free entries) and parameter file (``--scr-debug``:
and SCR_DEBUG_OPTS 2, ArduPilot's per-run "Time: … Mem: …" report of the scripting heap),
takes off in GUIDED to 4 m, hovers 8 s, sets SIM_ENGINE_MUL ``--mul`` and adds SERVO
``--servo`` (repeatable: one every ``--every`` autopilot s) to SIM_ENGINE_FAIL, optionally
PARAM_SETs FTC_MIX to the failed SERVOs' mask ``--switch-after`` autopilot seconds after each
(what the companion would do; ``--land-at-switch``: and LAND with the last one, as the
companion does for a yaw-free entry), hovers 20 s after the last failure, lands, and prints one
JSON line: the horizontal |SIMSTATE − hover point| max / RMS (m) from the first failure to the
LAND, the altitude range (GLOBAL_POSITION_INT, m), SIMSTATE's largest |roll|, |pitch| (°) and
|yaw rate| (°/s) after the last failure, SITL's ground contacts, the script's STATUSTEXTs and
the largest scripting heap reported (bytes, with ``--scr-debug``). ``--param NAME=VALUE``
adds a default parameter (e.g. LOG_BITMASK=180223: PIDR/PIDP/RATE at 400 Hz in the dataflash
log; MOT_THST_EXPO=0.65: the octa-quad motors' thrust curve); ``--keep DIR`` copies the
autopilot's working directory, with its ``logs/*.BIN``, to DIR before it is removed.

    python scripts/ardupilot_octa_mixer_probe.py --mul 0.5 [--switch-after 1] [--servo 5]
    python scripts/ardupilot_octa_mixer_probe.py --mul 0 --servo 1 --servo 7 --servo 3 \
        --switch-after 0 --land-at-switch
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

from companion.control.ardupilot_mixer import PARM_PATH, SCRIPT_PATH, vehicle_table, write_files
from companion.model.params import config_dir, load_named_vehicle

ROOT = Path(__file__).resolve().parents[1]
M_PER_DEG = 111_320.0          # metres per degree of latitude (WGS-84 mean)
SPEEDUP = 2.0
#: AP_Scripting's report with SCR_DEBUG_OPTS 2: run time (µs), heap used (bytes), change
HEAP = re.compile(r"Time: \d+ Mem: (\d+)")


class Probe:
    """One MAVLink connection to the autopilot, read on the autopilot's clock."""

    def __init__(self, url: str) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=245)
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        self.boot_s = 0.0
        self.state: dict[str, float] = {}
        self.texts: list[tuple[float, str]] = []
        self.track: list[tuple[float, float, float, float]] = []   # boot s, lat, lng, alt
        self.attitude: list[tuple[float, float, float]] = []   # boot s, tilt °, |yaw rate| °/s

    def pump(self, autopilot_s: float) -> None:
        """Read messages for ``autopilot_s`` of the autopilot's time."""
        end = self.boot_s + autopilot_s
        wall_end = time.monotonic() + autopilot_s / SPEEDUP + 30.0
        while self.boot_s < end and time.monotonic() < wall_end:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "STATUSTEXT":
                self.texts.append((round(self.boot_s, 2), m.text))
            elif kind == "SIMSTATE":
                self.state["lat"], self.state["lng"] = m.lat / 1e7, m.lng / 1e7
                self.attitude.append((self.boot_s, math.degrees(max(abs(m.roll), abs(m.pitch))),
                                      math.degrees(abs(m.zgyro))))
            elif kind == "GLOBAL_POSITION_INT":
                self.boot_s, self.state["alt"] = m.time_boot_ms / 1000.0, m.relative_alt / 1000.0
            elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.state["armed"] = float(bool(m.base_mode & 128))
            if {"lat", "alt"} <= self.state.keys():
                self.track.append((self.boot_s, self.state["lat"], self.state["lng"],
                                   self.state["alt"]))

    def streams(self) -> None:
        for msg_id in (mavutil.mavlink.MAVLINK_MSG_ID_SIMSTATE,
                       mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            self.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                            0, msg_id, 20_000, 0, 0, 0, 0, 0)

    def param(self, name: str, value: float) -> None:
        self.conn.mav.param_set_send(1, 1, name.encode(), float(value),
                                     mavutil.mavlink.MAV_PARAM_TYPE_REAL32)


def fly(binary: str, instance: int, mul: float, servos: list[int], every_s: float,
        switch_after: float | None, land_at_switch: bool = False, yaw_free: bool = True,
        scr_debug: bool = False, params: dict[str, float] | None = None,
        keep: Path | None = None) -> dict:
    vehicle = load_named_vehicle("modulo_x8")
    table = vehicle_table(vehicle)
    assert table is not None
    work = Path(tempfile.mkdtemp(prefix="ftc-octa-probe-"))
    write_files(vehicle, table, work, yaw_free=yaw_free)
    if scr_debug:
        with (work / PARM_PATH).open("a") as parm:
            parm.write("SCR_DEBUG_OPTS 2\n")
    with (work / PARM_PATH).open("a") as parm:
        parm.writelines(f"{name} {value:g}\n" for name, value in (params or {}).items())
    shared = Path(binary).resolve().parent.parent / "default_params"
    (work / "octa.parm").write_text("FRAME_CLASS 4\nFRAME_TYPE 1\n")
    defaults = [shared / "copter.parm", config_dir() / "ardupilot" / "ftc_sensors.parm",
                shared / "copter-octaquad.parm", work / "octa.parm", work / PARM_PATH]
    assert (work / SCRIPT_PATH).is_file()
    proc = subprocess.Popen([binary, "--model", "octa-quad", "--speedup", f"{SPEEDUP:g}", "-w",
                             f"-I{instance}", "--defaults", ",".join(map(str, defaults))],
                            cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        time.sleep(1.5)
        probe = Probe(f"tcp:127.0.0.1:{5760 + 10 * instance}")
        probe.pump(2.0)
        probe.streams()
        while not any("is using GPS" in t for _, t in probe.texts) and probe.boot_s < 120:
            probe.pump(1.0)
        probe.pump(4.0)
        probe.conn.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
        for _ in range(30):
            probe.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                             0, 1, 0, 0, 0, 0, 0, 0)
            probe.pump(2.0)
            if probe.state.get("armed"):
                break
        probe.conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                                         0, 0, 0, 0, 0, 0, 4.0)
        while probe.state.get("alt", 0.0) < 3.8 and probe.boot_s < 300:
            probe.pump(0.5)
        probe.pump(8.0)
        lat0, lng0, failed_at = probe.state["lat"], probe.state["lng"], probe.boot_s
        probe.param("SIM_ENGINE_MUL", mul)
        probe.pump(0.2)
        mask = 0
        for k, servo in enumerate(servos):
            last = k == len(servos) - 1
            mask |= 1 << (servo - 1)
            last_at = probe.boot_s
            probe.param("SIM_ENGINE_FAIL", mask)
            if switch_after is not None:
                probe.pump(switch_after)
                probe.param("FTC_MIX", mask)
                if last and land_at_switch:
                    probe.conn.mav.set_mode_send(
                        1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
            probe.pump((20.0 if last else every_s) - (switch_after or 0.0))
        land_at = probe.boot_s
        probe.conn.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
        probe.pump(20.0)
    finally:
        os.killpg(proc.pid, 9)
        proc.wait(10)
        if keep is not None:
            shutil.copytree(work, keep, dirs_exist_ok=True)
        shutil.rmtree(work, ignore_errors=True)
    scale = math.cos(math.radians(lat0))
    window = [r for r in probe.track if failed_at <= r[0] <= land_at]
    errors = [math.hypot((r[1] - lat0) * M_PER_DEG, (r[2] - lng0) * M_PER_DEG * scale)
              for r in window]
    after = [a for a in probe.attitude if a[0] >= last_at]
    heap = [int(h.group(1)) for _, x in probe.texts if (h := HEAP.search(x))]
    return {"mul": mul, "servos": servos, "failed_at_boot_s": round(failed_at, 2),
            "switch_after_s": switch_after,
            "land_at_switch": land_at_switch, "yaw_free": yaw_free,
            "max_m": round(max(errors), 3),
            "rms_m": round(math.sqrt(sum(e * e for e in errors) / len(errors)), 3),
            "alt_m": [round(min(r[3] for r in window), 2), round(max(r[3] for r in window), 2)],
            "max_tilt_deg_after_last": round(max((a[1] for a in after), default=math.nan), 1),
            "max_yaw_rate_deg_s_after_last": round(max((a[2] for a in after),
                                                       default=math.nan), 1),
            "hits": [t for t in probe.texts if "Hit ground" in t[1]],
            "max_heap_bytes": max(heap, default=None),
            "texts": [t for t in probe.texts if t[0] >= failed_at - 1.0
                      and not HEAP.search(t[1])]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mul", type=float, default=0.5, help="SIM_ENGINE_MUL (0 = dead)")
    parser.add_argument("--servo", type=int, action="append", choices=range(1, 9),
                        help="SERVOn to fail (repeat: one after the other; default 5)")
    parser.add_argument("--every", type=float, default=6.0, metavar="S",
                        help="autopilot s between two failures")
    parser.add_argument("--switch-after", type=float, default=None, metavar="S",
                        help="PARAM_SET FTC_MIX to the failed SERVOs' mask this long after each")
    parser.add_argument("--land-at-switch", action="store_true",
                        help="LAND with the last FTC_MIX (the companion's yaw-free response)")
    parser.add_argument("--no-yaw-free", action="store_true",
                        help="the script without its yaw-free entries")
    parser.add_argument("--scr-debug", action="store_true",
                        help="SCR_DEBUG_OPTS 2: report the scripting heap")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="an extra default parameter (repeatable), e.g. LOG_BITMASK=180223")
    parser.add_argument("--keep", type=Path, metavar="DIR",
                        help="copy the autopilot's working directory (logs/*.BIN) to DIR")
    parser.add_argument("--instance", type=int, default=27, help="arducopter -I N")
    args = parser.parse_args(argv)
    params = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        try:
            params[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            parser.error(f"--param {item!r}: expected NAME=VALUE with a numeric VALUE")
    binary = os.environ.get("ARDUPILOT_SITL", str(ROOT.parent / "shared/ardupilot/bin/arducopter"))
    print(json.dumps(fly(binary, args.instance, args.mul, args.servo or [5], args.every,
                         args.switch_after, args.land_at_switch, not args.no_yaw_free,
                         args.scr_debug, params, args.keep)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
