"""The recovery layer's actions on ArduPilot (companion/app/autopilot_recovery.py), on synthetic
inputs: which PARAM_SETs a GPS identification sends and when they are refused, how position
targets are corrected, when it is all taken back, and when the corrected targets cannot be
trusted. The real autopilot's response is tests/ardupilot/test_recovery.py's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.app.autopilot_recovery import (AutopilotRecovery, AutopilotRecoveryConfig,
                                              load_named_recovery_config, load_recovery_config)
from companion.config import ConfigError
from companion.control.mixing import MixingTable
from companion.estimation.perception import PerceptionOutput
from companion.events import Event
from companion.link.commands import ParamRead, ParamSet
from companion.link.validate import Watchdog
from companion.model.params import load_named_vehicle
from companion.samples import NavSample

KNOWN = {"GPS_AUTO_SWITCH": 1.0, "GPS_PRIMARY": 0.0, "INS_USE": 1.0, "INS_USE2": 1.0,
         "EK3_SRC1_POSZ": 1.0}
IDENTIFIED = Event(1.0, "identified", branch="B1", fault="hardware", sensor="gps1")


def _output(t: float, voted_ne, dm_ne=None, events=()) -> PerceptionOutput:
    pose = np.array([*voted_ne, -3.0, 0.0, 0.0, 0.0])
    dm = np.array([*(dm_ne if dm_ne is not None else voted_ne), -3.0, 0.0, 0.0, 0.0])
    return PerceptionOutput(t, pose, {"B1": pose, "B2": pose, "DM": dm}, {}, {}, False,
                            list(events))


def _nav(t: float, north: float, east: float) -> NavSample:
    return NavSample(t, 0, (north, east, -3.0), (0.0, 0.0, 0.0))


def _fly_until_identified(recovery: AutopilotRecovery, params, nav_offset=(0.1, -0.05),
                          watchdog: Watchdog | None = None):
    """1 s of agreement (nav = voted + nav_offset, fed to ``watchdog`` as nav1 at 25 Hz), then
    GPS1 identified at t = 1.0."""
    commands, events = [], []
    for k in range(51):
        t = k * 0.02
        if watchdog is not None:
            watchdog.feed("nav1", t, 0.04)
        c, e = recovery.step(t, [_nav(t, 2.0 + nav_offset[0], 1.0 + nav_offset[1])],
                             [_output(t, (2.0, 1.0), events=[IDENTIFIED] if k == 50 else [])],
                             params, watchdog=watchdog)
        commands += c
        events += e
    return commands, events


def test_gps1_identified_moves_ardupilot_to_gps2_and_corrects_targets() -> None:
    """``correct_targets = "always"``. Pass: the identification's step sends PARAM_SET
    GPS_AUTO_SWITCH=0 and GPS_PRIMARY=1 (as integers), with two ``recovered`` events naming
    gps1/B1 and the actions; the target is the reference while nav − voted is the baseline,
    and shifted by exactly nav's later move (3 m north → target + 3 m north, altitude
    untouched)."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(correct_targets="always"),
                                 steers_targets=True)
    commands, events = _fly_until_identified(recovery, KNOWN)
    sets = [c for c in commands if isinstance(c, ParamSet)]
    assert sets == [ParamSet("GPS_AUTO_SWITCH", 0.0, True), ParamSet("GPS_PRIMARY", 1.0, True)]
    assert [(e.kind, e.sensor, e.branch, e.extra["action"]) for e in events] == [
        ("recovered", "gps1", "B1", "switch_receiver"),
        ("recovered", "gps1", "B1", "correct_targets")]
    assert events[0].extra["notice"] == "GPS1 fault, on GPS2"
    assert recovery.target((5.0, 0.0, -3.0)) == pytest.approx((5.0, 0.0, -3.0), abs=1e-9)
    recovery.step(1.02, [_nav(1.02, 5.1, 0.95)], [_output(1.02, (2.0, 1.0))], KNOWN)
    assert recovery.target((5.0, 0.0, -3.0)) == pytest.approx((8.0, 0.0, -3.0), abs=1e-9)
    assert recovery.undo() == [ParamSet("GPS_AUTO_SWITCH", 1.0, True),
                               ParamSet("GPS_PRIMARY", 0.0, True)]


def test_unreported_gps_parameters_refuse_the_switch_never_sent_blind() -> None:
    """An autopilot that never answers for GPS_PRIMARY: PARAM_REQUEST_READs (at most
    max_attempts), then at the identification a ``refused`` event naming GPS_PRIMARY and no
    PARAM_SET at all; the target correction (default: when not switched) goes ahead instead."""
    config = AutopilotRecoveryConfig(max_attempts=3)
    recovery = AutopilotRecovery(config, steers_targets=True)
    commands, events = _fly_until_identified(recovery, {"GPS_AUTO_SWITCH": 1.0})
    reads = [c for c in commands if c == ParamRead("GPS_PRIMARY")]
    assert len(reads) == 2                                # at 0 s and 1 s (retry_s 1 s)
    assert not [c for c in commands if isinstance(c, ParamSet)]
    refused = [e for e in events if e.kind == "refused"]
    assert len(refused) == 1 and "GPS_PRIMARY" in refused[0].detail
    assert [e.extra["action"] for e in events if e.kind == "recovered"] == ["correct_targets"]


def test_no_echo_is_retried_then_refused() -> None:
    """PARAM_SETs whose echo never comes: re-sent every retry_s, then after max_attempts a
    ``refused`` event per parameter and nothing more sent."""
    config = AutopilotRecoveryConfig(max_attempts=2)
    recovery = AutopilotRecovery(config, steers_targets=False)
    commands, _ = _fly_until_identified(recovery, KNOWN)
    sent, refused = len([c for c in commands if isinstance(c, ParamSet)]), []
    for k in range(1, 200):
        t = 1.0 + k * 0.02
        c, e = recovery.step(t, [], [_output(t, (2.0, 1.0), dm_ne=(9.0, 9.0))], KNOWN)
        sent += len([x for x in c if isinstance(x, ParamSet)])
        refused += [x for x in e if x.kind == "refused"]
    assert sent == 4                                  # 2 parameters × 2 attempts
    assert sorted(x.detail.split("=")[0] for x in refused) == [
        "PARAM_SET GPS_AUTO_SWITCH", "PARAM_SET GPS_PRIMARY"]


def test_attitude_controllers_get_no_target_correction() -> None:
    """``steers_targets`` False (our laws fly SET_ATTITUDE_TARGET): only the receiver switch."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=False)
    _, events = _fly_until_identified(recovery, KNOWN)
    assert [e.extra["action"] for e in events] == ["switch_receiver"]
    assert recovery.target((1.0, 2.0, -3.0)) == (1.0, 2.0, -3.0)


def test_perception_restoring_the_receiver_takes_everything_back() -> None:
    """Perception's ``restored`` event for gps1 (it agrees with its twin and the DM again):
    PARAM_SET back to the values read at the start, two ``restored`` events, targets
    uncorrected, nothing left to undo; a ``restored`` event of another sensor changes nothing."""
    config = AutopilotRecoveryConfig(correct_targets="always")
    recovery = AutopilotRecovery(config, steers_targets=True)
    _fly_until_identified(recovery, KNOWN)
    echoed = {**KNOWN, "GPS_AUTO_SWITCH": 0.0, "GPS_PRIMARY": 1.0}
    recovery.step(1.1, [_nav(1.1, 5.0, 1.0)], [_output(1.1, (2.0, 1.0))], echoed)
    _, events = recovery.step(1.2, [], [_output(1.2, (2.0, 1.0), events=[
        Event(1.2, "restored", "B2", "hardware", "lidar2")])], echoed)
    assert events == [] and recovery.episode is not None
    commands, events = recovery.step(1.3, [], [_output(1.3, (2.0, 1.0), events=[
        Event(1.3, "restored", "B1", "hardware", "gps1")])], echoed)
    assert [(e.kind, e.extra["action"]) for e in events] == [
        ("restored", "switch_receiver"), ("restored", "correct_targets")]
    assert events[0].extra["notice"] == "GPS1 healthy, back on GPS1"
    assert [c for c in commands if isinstance(c, ParamSet)] == [
        ParamSet("GPS_AUTO_SWITCH", 1.0, True), ParamSet("GPS_PRIMARY", 0.0, True)]
    assert recovery.episode is None and recovery.undo() == []
    assert recovery.target((1.0, 2.0, -3.0)) == (1.0, 2.0, -3.0)


def test_stale_or_huge_correction_is_blind() -> None:
    """While correcting: LOCAL_POSITION_NED stale on the link's watchdog (nav1: 0.5 s at
    25 Hz), or a correction above max_correction_m, is a reason to fall back; before any fault
    nothing is."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(max_correction_m=5.0,
                                                         correct_targets="always"),
                                 steers_targets=True)
    assert recovery.blind(10.0) is None
    _fly_until_identified(recovery, KNOWN, watchdog=Watchdog())
    assert recovery.blind(1.0) is None
    assert "LOCAL_POSITION_NED" in recovery.blind(1.0 + 0.51)
    recovery.step(1.6, [_nav(1.6, 9.0, 1.0)], [_output(1.6, (2.0, 1.0))], KNOWN)
    assert "6.9 m off" in recovery.blind(1.6)      # 7 m less the baseline 0.1 m


def test_default_config_and_bad_keys(tmp_path: Path) -> None:
    """configs/recovery/default.toml loads: switch on, correction when not switched; a
    misspelt key, an out-of-range value and an unknown choice are ConfigErrors naming the file
    and the key."""
    config = load_named_recovery_config()
    assert config.switch_receiver and config.correct_targets == "when_not_switched"
    text = (Path(__file__).resolve().parents[2] / "configs" / "recovery"
            / "default.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("baseline_s = 2.0", "baseline = 2.0"))
    with pytest.raises(ConfigError, match="bad.toml.*baseline"):
        load_recovery_config(bad)
    bad.write_text(text.replace("max_correction_m = 10.0", "max_correction_m = 0.1"))
    with pytest.raises(ConfigError, match="max_correction_m"):
        load_recovery_config(bad)
    bad.write_text(text.replace('correct_targets = "when_not_switched"', 'correct_targets = true'))
    with pytest.raises(ConfigError, match="correct_targets"):
        load_recovery_config(bad)
    assert config.switch_mixer and (config.confirm_s, config.confirm_timeout_s) == (0.2, 3.0)
    bad.write_text(text.replace("confirm_timeout_s = 3.0", "confirm_timeout_s = 0.0"))
    with pytest.raises(ConfigError, match=r"bad.toml.*mixer.confirm_timeout_s.*0.1"):
        load_recovery_config(bad)


def test_default_switches_and_does_not_correct() -> None:
    """Default config, GPS parameters known: the switch only — one ``recovered`` event, targets
    as the reference even when ArduPilot's estimate moves."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=True)
    _, events = _fly_until_identified(recovery, KNOWN)
    assert [e.extra["action"] for e in events] == ["switch_receiver"]
    recovery.step(1.02, [_nav(1.02, 5.1, 0.95)], [_output(1.02, (2.0, 1.0))], KNOWN)
    assert recovery.target((5.0, 0.0, -3.0)) == (5.0, 0.0, -3.0)


def _identify(recovery: AutopilotRecovery, t: float, sensor: str, params, branch="B1"):
    return recovery.step(t, [], [_output(t, (0.0, 0.0), events=[
        Event(t, "identified", branch=branch, fault="hardware", sensor=sensor)])], params)


def test_faulty_imu_is_excluded_once_and_set_back_at_the_end() -> None:
    """imu1 identified: PARAM_SET INS_USE=0 and a ``recovered`` event (notice "IMU1 fault, EKF
    on IMU2"); a second identification of imu1 sends nothing more; :meth:`undo` sets INS_USE
    back to the value read (1). Without INS_USE2 reported, imu2's identification is refused."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=True)
    params = {k: v for k, v in KNOWN.items() if k != "INS_USE2"}
    recovery.step(0.0, [], [], params)
    commands, events = _identify(recovery, 1.0, "imu1", params)
    assert ParamSet("INS_USE", 0.0, True) in commands
    assert [(e.kind, e.extra["action"], e.extra["notice"]) for e in events] == [
        ("recovered", "exclude_imu", "IMU1 fault, EKF on IMU2")]
    commands, events = _identify(recovery, 1.5, "imu1", {**params, "INS_USE": 0.0})
    assert not [c for c in commands if isinstance(c, ParamSet)] and not events
    _, events = _identify(recovery, 2.0, "imu2", params, branch="B2")
    assert [(e.kind, e.sensor) for e in events] == [("refused", "imu2")]
    assert "INS_USE2" in events[0].detail
    assert recovery.undo() == [ParamSet("INS_USE", 1.0, True)]


def test_rangefinder_fault_acts_only_when_ekf3_uses_it() -> None:
    """EK3_SRC1_POSZ 1 (barometer, ArduCopter's default): a lidar1 fault sends nothing. 2
    (rangefinder): EK3_SRC1_POSZ=1 and a ``recovered`` event; lidar2 (not EKF3's) nothing."""
    baro = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=True)
    baro.step(0.0, [], [], KNOWN)
    assert _identify(baro, 1.0, "lidar1", KNOWN) == ([], [])
    ranged = {**KNOWN, "EK3_SRC1_POSZ": 2.0}
    lidar = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=True)
    lidar.step(0.0, [], [], ranged)
    assert _identify(lidar, 1.0, "lidar2", ranged, branch="B2") == ([], [])
    commands, events = _identify(lidar, 1.1, "lidar1", ranged)
    assert commands == [ParamSet("EK3_SRC1_POSZ", 1.0, True)]
    assert [(e.kind, e.extra["action"]) for e in events] == [("recovered", "height_source")]
    assert lidar.undo() == [ParamSet("EK3_SRC1_POSZ", 2.0, True)]


# --- the mixer (ftc_mixer.lua's FTC_MIX / FTC_MIX_LD) ------------------------------------------

X8 = load_named_vehicle("modulo_x8")
TABLE = MixingTable.load()
SCRIPT = {**KNOWN, "FTC_MIX": 0.0, "FTC_MIX_LD": 0.0}   # an autopilot running the script


def _mixer_run(params: dict, entries, until_s: float = 4.0, loads_after_s: float | None = 0.05,
               config: AutopilotRecoveryConfig = AutopilotRecoveryConfig()):
    """Step a recovery for the X8 at 50 Hz; ``entries`` = {t: entry} handed to ``mixer``. The
    fake autopilot echoes each PARAM_SET at once and — if ``loads_after_s`` is not None — its
    script sets FTC_MIX_LD that long after FTC_MIX changed; FTC_MIX_LD is only *reported* when
    read (ParamRead), as ArduPilot does. (commands with their times, events)."""
    recovery = AutopilotRecovery(config, steers_targets=True, vehicle=X8)
    reported = dict(params)
    script_loaded, changed_at = params.get("FTC_MIX_LD"), None
    sent, events = [], []
    for k in range(round(until_s / 0.02) + 1):
        t = k * 0.02
        for at, entry in entries.items():
            if abs(t - at) < 1e-9:
                events += recovery.mixer(t, entry)
        if changed_at is not None and loads_after_s is not None and t >= changed_at + loads_after_s:
            script_loaded = reported["FTC_MIX"]
        commands, new = recovery.step(t, [], [], reported)
        events += new
        for c in commands:
            sent.append((t, c))
            if isinstance(c, ParamSet) and c.name in reported:
                reported[c.name] = c.value
                if c.name == "FTC_MIX":
                    changed_at = t
            elif isinstance(c, ParamRead) and c.name == "FTC_MIX_LD" and script_loaded is not None:
                reported["FTC_MIX_LD"] = script_loaded
    return recovery, sent, events


def test_a_motor_entry_is_sent_to_the_script_and_confirmed_by_its_echo() -> None:
    """Our motor 8 (SERVO5), then 8 and 1 (SERVO5 + SERVO1). Pass: PARAM_SET FTC_MIX=0x10, then
    FTC_MIX_LD read every confirm_s until it shows 0x10 → one ``recovered`` event (fault motor,
    action switch_mixer, motors [8], SERVO [5], mask 16), not before the script loaded it;
    then 0x11 the same way; the undo puts FTC_MIX back to the 0 read at the start."""
    recovery, sent, events = _mixer_run(SCRIPT, {1.0: TABLE.lookup(frozenset({8})),
                                                 2.0: TABLE.lookup(frozenset({1, 8}))})
    sets = [(t, c) for t, c in sent if isinstance(c, ParamSet)]
    assert [c for _, c in sets] == [ParamSet("FTC_MIX", 16.0, True), ParamSet("FTC_MIX", 17.0, True)]
    mixed = [e for e in events if e.extra.get("action") == "switch_mixer"]
    assert [(e.kind, e.fault, e.extra["motors"], e.extra["servos"], e.extra["mask"])
            for e in mixed] == [("recovered", "motor", [8], [5], 16),
                                ("recovered", "motor", [1, 8], [1, 5], 17)]
    assert sets[0][0] + 0.05 <= mixed[0].t <= sets[0][0] + 0.05 + 0.2 + 0.02 + 1e-9
    reads = [t for t, c in sent if c == ParamRead("FTC_MIX_LD") and 1.0 <= t < mixed[0].t + 1e-9]
    assert len(reads) >= 1 and all(b - a >= 0.2 - 1e-9 for a, b in zip(reads, reads[1:]))
    assert "[8]" in mixed[0].detail and mixed[0].extra["notice"] == "MIX off 8 loaded"
    assert recovery.undo() == [ParamSet("FTC_MIX", 0.0, True)]


def test_no_script_means_nothing_is_sent_and_the_request_is_refused() -> None:
    """An autopilot without ftc_mixer.lua (FTC_MIX_LD never answered). Pass: at most
    max_attempts PARAM_REQUEST_READs of it, then at the request one ``refused`` event naming
    FTC_MIX_LD and no PARAM_SET at all; nothing to undo."""
    recovery, sent, events = _mixer_run(KNOWN, {6.0: TABLE.lookup(frozenset({8}))},
                                        until_s=7.0)
    assert not [c for _, c in sent if isinstance(c, ParamSet)]
    assert len([c for _, c in sent if c == ParamRead("FTC_MIX_LD")]) == 5
    assert [(e.kind, e.extra["action"]) for e in events] == [("refused", "switch_mixer")]
    assert "FTC_MIX_LD" in events[0].detail and recovery.undo() == []


def test_a_script_that_does_not_load_is_refused_after_the_timeout() -> None:
    """The script never sets FTC_MIX_LD. Pass: one PARAM_SET, FTC_MIX_LD read every confirm_s,
    then one ``refused`` event confirm_timeout_s after the request, no ``recovered``."""
    _, sent, events = _mixer_run(SCRIPT, {1.0: TABLE.lookup(frozenset({8}))},
                                 until_s=5.0, loads_after_s=None)
    assert len([c for _, c in sent if isinstance(c, ParamSet)]) == 1
    assert [(e.kind, e.extra["action"]) for e in events] == [("refused", "switch_mixer")]
    assert events[0].t == pytest.approx(1.0 + 3.0, abs=0.03) and "did not load" in events[0].detail


def test_the_same_entry_is_sent_once_and_none_keeps_the_matrix() -> None:
    """Pass: the motor guard handing the same entry every step sends one PARAM_SET; None (no
    failure yet) sends nothing."""
    entry = TABLE.lookup(frozenset({8}))
    _, sent, _ = _mixer_run(SCRIPT, {0.5: None, 1.0: entry, 1.5: entry, 2.0: entry})
    assert [c for _, c in sent if isinstance(c, ParamSet)] == [ParamSet("FTC_MIX", 16.0, True)]


def test_no_mixer_parameters_are_read_without_a_table() -> None:
    """Pass: on a quad (no mixing table) and with switch_mixer off, FTC_MIX / FTC_MIX_LD are never
    read and a request does nothing (the lockstep golden flights' commands stay as they were)."""
    for recovery in (AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=True,
                                       vehicle=load_named_vehicle("tarot650")),
                     AutopilotRecovery(AutopilotRecoveryConfig(switch_mixer=False),
                                       steers_targets=True, vehicle=X8)):
        commands, _ = recovery.step(0.0, [], [], {})
        assert not [c for c in commands if isinstance(c, ParamRead) and c.name.startswith("FTC")]
        assert recovery.mixer(1.0, TABLE.lookup(frozenset({8}))) == []


def test_an_unechoed_mixer_request_is_refused_once() -> None:
    """An autopilot that reports FTC_MIX / FTC_MIX_LD but never echoes the PARAM_SET. Pass:
    max_attempts PARAM_SETs of FTC_MIX, then exactly one ``refused`` event (no echo), no
    FTC_MIX_LD confirmation reads, no ``recovered``."""
    recovery = AutopilotRecovery(AutopilotRecoveryConfig(), steers_targets=True, vehicle=X8)
    commands, events = [], []
    for k in range(8 * 50):
        t = k * 0.02
        if k == 50:
            events += recovery.mixer(t, TABLE.lookup(frozenset({8})))
        c, e = recovery.step(t, [], [], SCRIPT)
        commands += c
        events += e
    assert commands.count(ParamSet("FTC_MIX", 16.0, True)) == 5
    assert [(e.kind, e.extra["action"]) for e in events] == [("refused", "switch_mixer")]
    assert "no PARAM_VALUE echo" in events[0].detail
    assert ParamRead("FTC_MIX_LD") not in commands[commands.index(ParamSet("FTC_MIX", 16.0, True)):]
