"""A run killed mid-flight (SIGKILL: no clean-up at all) keeps its record up to that instant:
every file of the run directory is flushed as it is written (DESIGN.md "Outputs of a run")."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

from pymavlink import mavutil


def test_killed_run_keeps_tlog_series_and_events(tmp_path) -> None:
    run = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "-m", "companion.app.cli", "scenario", "perception_lidar_offset",
         "--out", str(run)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60.0
        # wait until the flight is past the lidar fault (events written) and still going
        while time.monotonic() < deadline:
            events = run / "events.jsonl"
            if events.exists() and events.stat().st_size > 0:
                break
            assert process.poll() is None, process.stderr.read().decode()
            time.sleep(0.05)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(10.0)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == -signal.SIGKILL
    assert not (run / "summary.json").exists()          # it never got there
    lines = (run / "events.jsonl").read_text().splitlines()
    assert lines and all(json.loads(line)["kind"] for line in lines)
    with (run / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    complete = [r for r in rows if r["t"] and r["truth_z"] != ""]
    assert len(complete) > 1000                          # 50 Hz rows up to the kill
    assert float(complete[-1]["t"]) > float(json.loads(lines[0])["t"])
    log = mavutil.mavlink_connection(str(run / "flight.tlog"))
    count = 0
    while log.recv_match() is not None:
        count += 1
    # ≈ 200 messages/s in and out (IMUs 100 Hz, rangefinders 40, servo 25, setpoints 25...)
    assert count > 150 * float(complete[-1]["t"])
