"""Our position laws flying the simulated ArduCopter in lockstep over MAVLink (issue 7).

Every flight is a short scenario written here (DJI S500, the wind experiments' vehicle) and flown
by :func:`sitl.scenario_run.run_scenario`: the companion takes off through MAVLink commands,
hands over to the law (SET_ATTITUDE_TARGET) at the end of the climb, flies the mission, lands.
Bounds are measured values with a margin, each stated where it is asserted. Errors: ``control``
= the voted estimate against the reference (what the law acts on), ``rms`` = the simulator's
truth against the reference (adds the GPS error, a 1–2 m Gauss–Markov process).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import sitl.scenario_run as scenario_run
from companion.app.core import CoreConfig
from companion.app.scenario import load_scenario
from companion.estimation.recovery import VirtualBranch
from sitl.lockstep import LockstepLink

HOVER = """
name = "test_hover"
vehicle = "dji_s500"
duration_s = {duration}
controller = "{controller}"
[takeoff]
altitude_m = {altitude}
settle_s = {settle}
[trajectory]
kind = "hold"
{extra}
"""


def scenario(tmp_path: Path, *, altitude: float = 2.0, duration: float = 8.0,
             controller: str = "obs_sta", settle: float = 3.0, extra: str = ""):
    path = tmp_path / "scenario.toml"
    path.write_text(HOVER.format(altitude=altitude, duration=duration, controller=controller,
                                 settle=settle, extra=extra))
    return load_scenario(path)


def fly(scenario, out: Path, seed: int = 1, **kwargs) -> dict:
    result = scenario_run.run_scenario(scenario, out, seed, **kwargs)
    assert result.summary["mission_start_s"] is not None, result.checks
    return result.summary


# ----------------------------------------------------------------------------- take-off, hover

@pytest.mark.parametrize("altitude", [1.0, 3.0])
def test_takeoff_and_hover(tmp_path: Path, altitude: float) -> None:
    # Calm air, 8 s of hold after 3 s of settling. Measured control RMS (seed 1): x 0.26 / 0.28,
    # y 0.09 / 0.10, z 0.012 / 0.012 m at 1 m / 3 m (x: the hand-over from ArduCopter's climb).
    # Asserted: x, y < 0.4 m, z < 0.05 m, max |z| error of the truth < 0.5 m, landed.
    summary = fly(scenario(tmp_path, altitude=altitude), tmp_path / "run")
    control = summary["metrics"]["control_rms_m"]
    assert control["x"] < 0.4 and control["y"] < 0.4 and control["z"] < 0.05, control
    assert summary["metrics"]["max_m"]["z"] < 0.5
    assert summary["landed"]


# ----------------------------------------------------------------------------- trajectories

def test_circle_is_tracked(tmp_path: Path) -> None:
    # wind_circle_0p2N cut to half a turn. Measured (seed 1): control RMS x 0.10, y 0.12 m over
    # the full two turns. Asserted on the half turn: < 0.35 m per axis, z < 0.1 m.
    circle = replace(load_scenario("wind_circle_0p2N"), duration_s=12.0, settle_s=3.0)
    summary = fly(circle, tmp_path / "run")
    control = summary["metrics"]["control_rms_m"]
    assert control["x"] < 0.35 and control["y"] < 0.35 and control["z"] < 0.1, control


def test_rectangle_reaches_its_setpoints(tmp_path: Path) -> None:
    # The first two corners of wind_rectangle, 9 s each; each corner is reached (voted position
    # within 0.4 m at the end of its hold). Measured (seed 1): 0.05–0.15 m.
    from companion.app.plots import read_series
    from companion.control.trajectory import Setpoints
    base = load_scenario("wind_rectangle")
    trajectory = Setpoints([[3.0, 0.0, -1.0], [3.0, 2.0, -1.0]], 9.0)
    summary = fly(replace(base, duration_s=18.0, settle_s=3.0, trajectory=trajectory),
                  tmp_path / "run")
    s = read_series(tmp_path / "run")
    t0 = summary["mission_start_s"]
    for k, (north, east) in enumerate([(3.0, 0.0), (3.0, 2.0)]):
        end = t0 + 9.0 * (k + 1) - 0.1
        i = int(abs(s["t"] - end).argmin())
        error = ((s["voted_x"][i] - north) ** 2 + (s["voted_y"][i] - east) ** 2) ** 0.5
        assert error < 0.4, (k, error)


# ----------------------------------------------------------------------------- steady wind

STEADY_WIND = "[wind]\nsteady_speed_m_s = 6.0\nsteady_from_deg = 270.0"


def test_observer_sta_beats_sta_without_observer_in_steady_wind(tmp_path: Path) -> None:
    # 6 m/s from the west: ≈ 0.9 N of drag towards the east (+y). Measured control RMS on y
    # (seeds 1, 2, 3): obs_sta 0.269 / 0.270 / 0.266, sta 0.508 / 0.446 / 0.488, pid 0.033 /
    # 0.031 / 0.028: ratio obs_sta / sta ≤ 0.61. Asserted: obs_sta below 0.75 × sta.
    base = scenario(tmp_path, duration=12.0, settle=5.0, extra=STEADY_WIND)
    rms = {c: fly(replace(base, controller=c), tmp_path / c)["metrics"]["control_rms_m"]["y"]
           for c in ("obs_sta", "sta")}
    assert rms["obs_sta"] < 0.75 * rms["sta"], rms


@pytest.mark.xfail(strict=True, reason="measured: in this loop the ArduPilot-style PID holds the "
                   "6 m/s wind tighter (control RMS y 0.03 m, seeds 1–3) than obs_sta (0.27 m); see "
                   "sitl/reproduce_wind.py and the issue 7 report")
def test_observer_sta_beats_pid_in_steady_wind(tmp_path: Path) -> None:
    base = scenario(tmp_path, duration=12.0, settle=5.0, extra=STEADY_WIND)
    rms = {c: fly(replace(base, controller=c), tmp_path / c)["metrics"]["control_rms_m"]["y"]
           for c in ("obs_sta", "pid")}
    assert rms["obs_sta"] < rms["pid"], rms


# ----------------------------------------------------------------------------- safety

class _CutLink(LockstepLink):
    """The lockstep link, but the vehicle's bytes stop reaching the companion from ``cut_s``
    (run time, s) on; every write of the companion is kept with its time."""

    cut_s = 0.0

    def __init__(self, vehicle, channel: int = 0) -> None:
        super().__init__(vehicle, channel)
        self.written: list[tuple[float, bytes]] = []

    def write(self, data: bytes) -> None:
        self.written.append((self.t, bytes(data)))
        super().write(data)

    def read(self) -> bytes:
        data = super().read()
        return b"" if self.t >= self.cut_s else data


#: what the flight core commands (the link's own HEARTBEAT and stream requests are not)
_SETPOINTS = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
_FLIGHT_COMMANDS = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                    mavlink.MAV_CMD_NAV_TAKEOFF)


def _messages(written: list[tuple[float, bytes]]) -> list[tuple[float, str]]:
    """(time, kind) of every message the companion wrote: the message type, or for a
    COMMAND_LONG ``"command <id>"``."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = []
    for t, data in written:
        for msg in parser.parse_buffer(data) or []:
            kind = msg.get_type()
            out.append((t, f"command {msg.command}" if kind == "COMMAND_LONG" else kind))
    return out


def _flight_commands(sent: list[tuple[float, str]]) -> list[tuple[float, str]]:
    commands = {f"command {c}" for c in _FLIGHT_COMMANDS}
    return [(t, k) for t, k in sent if k in _SETPOINTS or k in commands]


def test_link_loss_stops_setpoints_and_is_logged(tmp_path: Path, monkeypatch) -> None:
    links: list[_CutLink] = []

    class Link(_CutLink):
        def __init__(self, vehicle, channel: int = 0) -> None:
            super().__init__(vehicle, channel)
            links.append(self)

    # Cut 4 s into the mission (run time: take-off ends near 10 s; measured mission start 12.6 s).
    Link.cut_s = 16.0
    monkeypatch.setattr(scenario_run, "LockstepLink", Link)
    summary = scenario_run.run_scenario(scenario(tmp_path, altitude=1.0, duration=20.0),
                                        tmp_path / "run", 1).summary
    assert summary["mission_start_s"] < Link.cut_s
    lost = [e for e in summary["events"] if e["kind"] == "link_lost"]
    assert len(lost) == 1
    detected = lost[0]["t"]
    # the HEARTBEAT is 1 Hz and the timeout 3 s: detection 2–3 s after the cut (measured 2.0)
    assert Link.cut_s + 1.9 <= detected <= Link.cut_s + 3.1
    sent = _messages(links[0].written)
    setpoints = [t for t, kind in sent if kind == "SET_ATTITUDE_TARGET"]
    assert setpoints and min(setpoints) < Link.cut_s       # they flowed before
    assert not [m for m in _flight_commands(sent) if m[0] > detected], "commanded after link_lost"


def test_unusable_perception_stops_setpoints_and_commands_the_fallback(tmp_path: Path,
                                                                       monkeypatch) -> None:
    # Both Kalman branches are replaced by virtual branches 3 s into the mission (the recovery's
    # own action; dropping both is refused by the voter, which needs two): no trusted branch is
    # left, the core must stop its set-points and command LAND.
    # (Faults on both GPSs do not do it: measured, with gps1 +6 m and gps2 −6 m the FDI
    # replaces B1 by a virtual branch and keeps trusting B2.)
    links: list[_CutLink] = []

    class Link(_CutLink):
        cut_s = float("inf")

        def __init__(self, vehicle, channel: int = 0) -> None:
            super().__init__(vehicle, channel)
            links.append(self)

    def drop_both(session, _world) -> None:
        core = session.core
        if core.t0 is not None and session.t >= core.t0 + 3.0 and core.perception.trusted_branches:
            for branch, healthy in (("B1", "B2"), ("B2", "B1")):
                core.perception._execute(VirtualBranch(branch, "test", healthy))

    monkeypatch.setattr(scenario_run, "LockstepLink", Link)
    summary = fly(scenario(tmp_path, altitude=1.0, duration=10.0), tmp_path / "run",
                  core_config=CoreConfig(fallback_mode="LAND"), observer=drop_both)
    fallback = [e for e in summary["events"] if e["kind"] == "fallback"]
    assert len(fallback) == 1, summary["events"]
    t_fallback = fallback[0]["t"]
    assert summary["mission_start_s"] + 3.0 <= t_fallback < summary["mission_start_s"] + 3.1
    sent = _messages(links[0].written)
    assert not [t for t, kind in sent if kind == "SET_ATTITUDE_TARGET" and t > t_fallback]
    assert [t for t, kind in sent if kind == f"command {mavlink.MAV_CMD_DO_SET_MODE}"
            and t >= t_fallback], "no mode command after the fallback"
    assert summary["landed"]
