"""``ftc demo`` and ``ftc report``: the README's second command works on this machine, fast,
and leaves a complete run directory with its report."""

from __future__ import annotations

import json
import time

from rich.console import Console

from companion.app.cli import main
from companion.app.dashboard import Snapshot, render


def test_demo_flies_detects_and_reports_in_under_a_minute(tmp_path, capsys) -> None:
    started = time.monotonic()
    code = main(["demo", "--out", str(tmp_path / "demo")])
    wall = time.monotonic() - started
    assert code == 0, capsys.readouterr().out[-2000:]
    assert wall < 60.0
    run = tmp_path / "demo"
    summary = json.loads((run / "summary.json").read_text())
    identified = {(e["branch"], e["fault"], e["sensor"]) for e in summary["events"]
                  if e["kind"] == "identified"}
    assert identified == {("B1", "hardware", "gps1"), ("B1", "hardware", "lidar1")}
    assert summary["landed"] and summary["metrics"]["false_alarms"] == 0
    for name in ("flight.tlog", "timeseries.csv", "events.jsonl", "report.md", "path.png",
                 "agreement.png", "tracking.png", "wind.png"):
        assert (run / name).stat().st_size > 0, name
    out = capsys.readouterr().out
    assert "identified" in out and "report.md" in out      # the dashboard and the pointer

    (run / "report.md").unlink()
    assert main(["report", str(run)]) == 0
    assert "## Events" in (run / "report.md").read_text()
    assert main(["report", str(tmp_path)]) == 2               # not a run directory


def test_dashboard_renders_every_part() -> None:
    snapshot = Snapshot(
        t=12.5, phase="mission", link="lockstep · 10 msgs", controller="obs_sta",
        branches={"B1": (1, 2, -3, 0, 0, 0.1), "voted": (1, 2, -3, 0, 0, 0.1)},
        agreements={"z": (1.0, 0.0, 0.5)}, residuals={"gps": (3.0, 2.0)},
        streams={"gps1": "stale"},
        events=[{"t": 12.0, "kind": "identified", "branch": "B1", "fault": "hardware",
                 "sensor": "gps1", "detail": "residual gps 7 m"}],
        setpoint="ref +1 +2 -3", wind_estimate_n=(0.5, -0.2))
    console = Console(width=140, record=True)
    console.print(render(snapshot))
    text = console.export_text()
    for part in ("mission", "obs_sta", "identified", "gps1:stale", "+0.50 -0.20 N", "B1"):
        assert part in text, part
