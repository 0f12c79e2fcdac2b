"""The perception names the right sensor of a pair, in seeded lockstep flights of the
confusion campaign's kind (lab/confusion.py: a 20 s circle, hover or U-path in 2 m/s wind;
the judgement is the campaign's ``classify``).

Each case is a failure mode the seed-0 campaign of issue 13 found (its run in brackets):

* a slow lidar drift (run 91): the one-step DM sat on the vote between the branches and
  tipped toward the drifting one, naming the healthy lidar — now judged against a reference
  held from the moment the lidars disagree (level flight: GPS_RAW_INT has no climb rate);
* an accelerometer offset (run 149): it tilts its KF slowly, the DM followed the tilt and the
  healthy IMU was named — now the accelerometers take the residual path, their reference held
  and propagated by the DM's specific force;
* a gyro noise (runs 39, 44, 148, 160): zero-mean, averaged away by the residual's low-pass
  and missed — now the residual is tested as its RMS;
* an IMU dropout (run 1): the silent IMU froze its branch's attitude and the DM blamed the
  other KF (software) — now a sensor silent while its twin reports is identified (stale path).
"""

from __future__ import annotations

import pytest

from lab.confusion import fly_flight

WIND = {"steady_speed_m_s": 2.0, "steady_from_deg": 60.0, "turbulence_sigma_m_s": 0.5}


def _flight(target: str, kind: str, field: str, value: list[float], side: str, seed: int,
            base: str = "nofault_circle", start: float = 6.0, end: float | None = None) -> dict:
    """A confusion-campaign flight record (lab/confusion.py ``draw_flights``' format)."""
    return {"run": 0, "seed": seed, "base": base, "wind": WIND,
            "fault": {"target": target, "kind": kind, "field": field, "value": value,
                      "start": start, "end": end, "side": side, "residual": None,
                      "threshold": None, "multiple": None}}


CASES = {
    # lidar1 reads long by 0.3 m/s from 6 s (3× the 0.5 m threshold after 5 s)
    "lidar1-drift": (_flight("lidar1", "drift", "distance", [0.3], "companion", 11),
                     ("B1", "hardware", "lidar1")),
    # IMU1's accelerometer +1.5, −0.5 m/s² on body x, y (3.2× the 0.5 m/s² threshold)
    "accel1-offset": (_flight("imu1", "offset", "accel", [1.5, -0.5, 0.0], "companion", 13),
                      ("B1", "hardware", "imu1")),
    # IMU1's gyro noise σ 0.05 rad/s on x and y inside the vehicle (2.9× the 1 °/s threshold)
    "gyro1-noise": (_flight("imu1", "noise", "gyro", [0.05, 0.05, 0.0], "vehicle", 17,
                            base="nofault_upath"), ("B1", "hardware", "imu1")),
    # IMU2 silent for 1.5 s from 6 s
    "imu2-dropout": (_flight("imu2", "dropout", "gyro", [], "companion", 19, end=7.5),
                     ("B2", "hardware", "imu2")),
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_first_identification_names_the_faulty_sensor(name: str, tmp_path) -> None:
    """Pass: the first identification from the fault's start (to 5 s after its end) is the
    faulted sensor, its branch and the hardware class (``classify``'s ``right``), and the
    whole flight has no wrong identification."""
    flight, expected = CASES[name]
    record = fly_flight(flight, tmp_path / name)
    judged = record["judgement"]
    assert judged["outcome"] == "right", (judged, expected)
    assert judged["identified"] == " ".join(expected)
    assert record["metrics"]["wrong_identifications"] == 0, record["metrics"]
