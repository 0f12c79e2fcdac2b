"""``ftc replay`` over the real ArduPilot SITL recordings vendored in tests/fixtures:
every log completes through the live link path, the voted position
stays with SIMSTATE's truth, the fault-free logs raise no alarm, and the GPS1 glitch is
identified as a hardware fault of GPS1 on B1."""

from __future__ import annotations

import json

import pytest

from companion.app.cli import main
from tests import FIXTURES

LOGS = {"ardupilot_quad_dual_sensors_upath": "tarot650", "ardupilot_quad_gps1_glitch": "tarot650",
        "ardupilot_quad_wind": "tarot650", "ardupilot_octaquad_motor_fail": "modulo_x8"}


@pytest.fixture(scope="module")
def summaries(tmp_path_factory) -> dict[str, dict]:
    out = {}
    for name, vehicle in LOGS.items():
        run_dir = tmp_path_factory.mktemp(name)
        assert main(["replay", str(FIXTURES / f"{name}.tlog"), "--out", str(run_dir),
                     "--vehicle", vehicle]) == 0
        out[name] = json.loads((run_dir / "summary.json").read_text())
        lines = (run_dir / "events.jsonl").read_text().splitlines()
        assert [json.loads(line) for line in lines] == out[name]["events"]
    return out


@pytest.mark.parametrize("name", LOGS)
def test_every_fixture_replays_with_the_truth(summaries, name: str) -> None:
    metrics = summaries[name]["metrics"]
    assert metrics["voter_error_rms_m"] < 1.0 and metrics["false_alarms"] == 0
    rejected = metrics["rejected_samples"]
    # Expected rejections: GPS_RAW_INT streamed at 10 Hz repeats each 5 Hz fix ("duplicate"),
    # no fix before the first one ("no_fix"), a lidar on the ground reads below its 0.2 m
    # minimum ("range"). No storm of anything else: no NaN, no time going backwards, and
    # out-of-range values from other sensors only at start-up.
    assert all(r.get("nan", 0) == 0 and r.get("backwards", 0) == 0 for r in rejected.values()), rejected
    others = sum(r.get("range", 0) for stream, r in rejected.items() if not stream.startswith("lidar"))
    assert others < 20, rejected


@pytest.mark.parametrize("name", ["ardupilot_quad_dual_sensors_upath", "ardupilot_quad_wind"])
def test_fault_free_fixtures_raise_nothing(summaries, name: str) -> None:
    assert summaries[name]["events"] == []


def test_gps1_glitch_is_identified_as_gps1_hardware_on_b1(summaries) -> None:
    summary = summaries["ardupilot_quad_gps1_glitch"]
    identified = [e for e in summary["events"] if e["kind"] == "identified"]
    assert [(e["branch"], e["fault"], e["sensor"]) for e in identified] == [("B1", "hardware", "gps1")]
    # Within 0.5 s of the SIM_GPS1_GLTCH echo (measured 0.228 s; the first jumped GPS1 sample
    # arrives ≈ 0.2 s after it). ArduPilot's EKF switched lanes at 0.17 s but never named the
    # receiver, and said "GPS Glitch or Compass error" after 1.37 s.
    assert summary["metrics"]["identification_latency_s"] < 0.5
    assert summary["metrics"]["voter_error_max_m"] < 0.5     # the jump never reached the vote


def test_told_ardupilots_receiver_lag_the_vote_is_closer_to_the_truth(summaries,
                                                                       tmp_path) -> None:
    """``ftc replay --link-filters ardupilot`` on the real-ArduPilot U-path log (GPS fixes
    stamped on reception, SIM_GPS1_LAG_MS 0.1 s after the measurement): the voted position's
    RMS error against SIMSTATE is at least 15 % below the default replay's, which takes the
    stamps as the measurement times (measured 0.024 against 0.031 m), and it raises no event."""
    name = "ardupilot_quad_dual_sensors_upath"
    assert main(["replay", str(FIXTURES / f"{name}.tlog"), "--vehicle", LOGS[name],
                 "--out", str(tmp_path), "--link-filters", "ardupilot"]) == 0
    told = json.loads((tmp_path / "summary.json").read_text())
    assert told["events"] == []
    rms = (told["metrics"]["voter_error_rms_m"], summaries[name]["metrics"]["voter_error_rms_m"])
    assert rms[0] <= 0.85 * rms[1], rms
