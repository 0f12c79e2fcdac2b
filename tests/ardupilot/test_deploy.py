"""The flight controller's side of a deployment on real ArduCopter 4.7 SITL: the parameter files
of ``configs/ardupilot/`` load into the binary under the names and values they are written
with, and ``ftc check`` (companion/app/check.py) passes on the vehicle they configure — and
names the rangefinder and its parameter when one is missing.

One ``--model x`` instance for the module (a quad X: the Tarot 650's FRAME_CLASS 1 /
FRAME_TYPE 1), started with ``--defaults copter.parm, ftc_sensors.parm, companion.parm,
quad_x.parm`` and handed to the tests once EKF3 has a position: ArduPilot sends
LOCAL_POSITION_NED, one of the companion's streams, only from then on (≈ 22 s of wall time
after start at ``--speedup 2``, measured). It is killed at the module's end, before the next
module's instance starts."""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.app.cli import main
from companion.control.controller_config import load_named_control_config
from companion.model.params import config_dir
from tests.ardupilot.conftest import SPEEDUP, ArduCopter, SimParams

ARDUPILOT_CONFIGS = config_dir() / "ardupilot"
#: the files an integrator loads (companion.parm, quad_x.parm) and the SITL sensor set
PARM_FILES = (ARDUPILOT_CONFIGS / "ftc_sensors.parm", ARDUPILOT_CONFIGS / "companion.parm",
              ARDUPILOT_CONFIGS / "quad_x.parm")
EKF_TIMEOUT_S = 60.0          # wall s for EKF3's first position (≈ 22 s measured)


def parm_values(path: Path) -> dict[str, float]:
    """``NAME VALUE`` lines of an ArduPilot .parm file (``#`` comments, blank lines skipped)."""
    values: dict[str, float] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if fields:
            assert len(fields) == 2, f"{path.name}:{number}: not NAME VALUE: {line!r}"
            values[fields[0]] = float(fields[1])
    return values


@pytest.fixture(scope="module")
def deployed() -> Iterator[tuple[ArduCopter, SimParams]]:
    """The module's quad X with the deployment's parameter files, EKF3 positioned, and a
    SERIAL1 connection to it (module docstring)."""
    copter = ArduCopter("x", speedup=SPEEDUP, extra_defaults=PARM_FILES[1:])
    try:
        sim = SimParams(copter.serial1_url, lambda: copter.alive)
        try:
            sim.keep = {"LOCAL_POSITION_NED"}
            sim.conn.mav.command_long_send(
                1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200_000, 0, 0, 0, 0, 0)
            assert sim.wait(lambda: bool(sim.messages), EKF_TIMEOUT_S), "EKF3 never positioned"
            yield copter, sim
        finally:
            sim.close()
    finally:
        copter.kill()


def read_back(sim: SimParams, names: list[str], timeout_s: float = 5.0) -> dict[str, float]:
    """PARAM_REQUEST_READ of each name (re-sent each second while unanswered); name → the
    value ArduPilot answers with, for the names it answered within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    got: dict[str, float] = {}
    while time.monotonic() < deadline and len(got) < len(names):
        for name in names:
            if name not in got:
                sim.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        resend = time.monotonic() + 1.0
        while time.monotonic() < min(resend, deadline) and len(got) < len(names):
            with sim._lock:
                got.update({n: sim.echoes[n][-1][1] for n in names if sim.echoes.get(n)})
            time.sleep(0.02)
    return got


def check(*argv: str, capsys) -> tuple[int, dict[str, dict]]:
    """``ftc check ARGV --json`` in-process: (exit code, items by name)."""
    code = main(["check", *argv, "--json"])
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    return code, {item["name"]: item for item in report["items"]}


def test_parameter_files_load_with_their_values(deployed) -> None:
    """Every parameter of ftc_sensors.parm, companion.parm and quad_x.parm, read back by name
    (PARAM_REQUEST_READ) from the binary they were loaded into with ``--defaults``. Pass: every
    name answered (ArduPilot 4.7 has it: a misspelt name is never answered and fails here),
    each with the value written (float32: relative 1e-6)."""
    _, sim = deployed
    written = {name: value for path in PARM_FILES for name, value in parm_values(path).items()}
    got = read_back(sim, list(written))
    missing = sorted(set(written) - set(got))
    wrong = {n: (written[n], got[n]) for n in got
             if not math.isclose(got[n], written[n], rel_tol=1e-6, abs_tol=1e-9)}
    assert not missing, f"not parameters of ArduCopter 4.7: {missing}"
    assert not wrong, f"written → read back: {wrong}"


def test_check_passes_on_the_configured_quad(deployed, capsys) -> None:
    """``ftc check --vehicle tarot650`` on SERIAL0. Pass: exit 0; every stream the companion
    requests ok (ESC_TELEMETRY, which SITL sends only now and then, may warn), both GPS with a
    3D fix, firmware 4.7.0, FRAME_CLASS/TYPE 1/1, GUID_OPTIONS 8 (from companion.parm), SIM_*
    answered (a simulator), TIMESYNC's autopilot clock at the --speedup (± 0.15)."""
    copter, _ = deployed
    code, items = check("--connect", copter.url, "--vehicle", "tarot650", capsys=capsys)
    failed = {n: i for n, i in items.items() if i["status"] == "fail"}
    assert code == 0 and not failed, failed
    for name, item in items.items():
        if item["group"] == "streams" and not name.startswith("ESC_TELEMETRY"):
            assert item["status"] == "ok", item
    for gps in ("gps1", "gps2"):
        fix = re.search(r"fix \S+ \((\d+)\)", items[gps]["measured"])
        assert fix is not None and int(fix[1]) >= 3, items[gps]          # 3 = 3D
    assert items["firmware"]["measured"].startswith("4.7.0")
    assert (items["FRAME_CLASS"]["measured"], items["FRAME_TYPE"]["measured"]) == ("1", "1")
    assert (items["GUID_OPTIONS"]["status"], items["GUID_OPTIONS"]["measured"]) == ("ok", "8")
    assert "a simulator" in items["SIM_*"]["measured"]
    rate = float(items["TIMESYNC"]["measured"].split("autopilot clock ")[1].split("x")[0])
    assert abs(rate - SPEEDUP) <= 0.15, items["TIMESYNC"]


def test_check_names_a_missing_rangefinder(deployed, capsys) -> None:
    """RNGFND2_TYPE set to 0 (no second rangefinder; ArduPilot stops its DISTANCE_SENSOR at
    once, ``allow user to disable a rangefinder at runtime``), restored afterwards. Pass: exit
    1, the one failure is ``lidar2`` with no samples and a fix naming ``RNGFND2_TYPE = 0``;
    ``lidar1`` ok."""
    copter, sim = deployed
    sim.set("RNGFND2_TYPE", 0)
    try:
        code, items = check("--connect", copter.url, "--vehicle", "tarot650", capsys=capsys)
    finally:
        sim.set("RNGFND2_TYPE", parm_values(PARM_FILES[0])["RNGFND2_TYPE"])
    failed = [n for n, i in items.items() if i["status"] == "fail"]
    assert code == 1
    assert failed == ["lidar2"], items
    assert items["lidar2"]["measured"] == "no samples"
    assert "RNGFND2_TYPE = 0" in items["lidar2"]["fix"], items["lidar2"]
    assert items["lidar1"]["status"] == "ok", items["lidar1"]


def test_tune_reads_the_rule_off_the_real_autopilot(deployed, capsys) -> None:
    """``ftc tune --connect SERIAL0 --name ardupilot_sitl_quad`` (issue 18). Pass: exit 0;
    LOCAL_POSITION_NED's period on the autopilot's clock 0.04 s (± 10 %: the 25 Hz ``ftc run``
    asks for); PSC_VELXY_P 2 and PSC_VELXY_I 1 read, so τ = 2 s; the printed sample period and
    τ are the ones configs/control/default.toml flies ardupilot_sitl_quad with."""
    copter, _ = deployed
    code = main(["tune", "--connect", copter.url, "--name", "ardupilot_sitl_quad", "--json"])
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    print("MEASURED", json.dumps({"test": "ftc_tune", **{k: result[k] for k in (
        "nav_period_s", "sample_period_s", "alpha", "lag_s", "tau_s", "missing")}}))
    configured = load_named_control_config()
    rule = configured.observer.airframes["ardupilot_sitl_quad"]
    assert code == 0 and not result["missing"], result
    assert result["nav_period_s"] == pytest.approx(0.04, rel=0.1)
    assert result["psc"] == {"PSC_VELXY_P": 2.0, "PSC_VELXY_I": 1.0}
    assert result["tau_s"] == pytest.approx(configured.ardupilot_ff.tau_s, abs=1e-6)
    assert result["sample_period_s"] == pytest.approx(rule.sample_period_s, rel=0.05)
