"""``ftc replay FILE.tlog``: the perception pipeline and motor FDI over a recorded flight, offline.

The log goes through the live path — :class:`~companion.link.tlog.TlogReplay` as the transport
of an :class:`~companion.link.ArduPilotLink` (decoding, validation, watchdog), then
:class:`~companion.estimation.perception.Perception` — with the log's own clock (seconds since
its first message). The pipeline starts on the first GPS1 fix once the link has the home origin
(HOME_POSITION / GPS_GLOBAL_ORIGIN). The magnetic declination is taken from the recording's
truth (SIMSTATE yaw against the first level compass heading) when the log has it — real
ArduPilot SITL logs do — else 0. Motor FDI (:class:`~companion.estimation.motor_fdi.MotorFdi`,
``configs/fdi/motor.toml``) runs from the log's first sample on; it needs SERVO_OUTPUT_RAW
(and ESC telemetry or an IMU), so a log without motor commands raises no motor event.
Its events (kind ``motor_failure``) are stamped with the log time of the sample that
completed them, and its effectiveness estimates weight the perception's dynamic model
(:meth:`Perception.set_motor_effectiveness`), as in the companion's core.

Before anything is written the log is checked (:func:`check_log`): a file that is mostly not
MAVLink (as many stretches of other bytes as messages, or no message at all), fewer than
:data:`~companion.link.tlog.MIN_LOG_MESSAGES` messages, an autopilot HEARTBEAT of another frame
than the vehicle's (MAV_TYPE_OCTOROTOR replayed as a quad) or another number of active outputs
in SERVO_OUTPUT_RAW than the vehicle has motors raises :class:`~companion.link.tlog.LogError`
(``ftc replay`` exits 2). Messages stamped backwards are dropped and counted (metric
``log_backwards``); ``duration_s`` is on the log's monotonic clock.

Written to the run directory (DESIGN.md "Outputs of a run"): ``events.jsonl`` (one line per
event, flushed as it happens) and ``summary.json`` with the metrics. Injection instants are
the log's PARAM_VALUE echoes of non-zero SIM_* fault parameters; latencies are measured from
the first, and are null when the log has none; a ``motor_failure`` counts as a detection.
Wrong identifications (:func:`companion.app.summary.wrong_identifications`) are judged against
the faults those echoes set (:func:`fault_windows`: from the echo of a faulting value to the
echo of the neutral one): a glitch of GPS n, a bias of IMU n's accelerometer or gyro, a bit of
SIM_ACC_FAIL_MSK / SIM_GYR_FAIL_MSK, our rangefinder offsets and failures, a motor of
SIM_ENGINE_FAIL (through the vehicle's SERVO map).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from pymavlink import mavutil


from companion.estimation.filter_config import (FilterConfig, load_named_filter_config,
                                                load_named_link_filter_config)
from companion.estimation.motor_fdi import MotorFdi
from companion.estimation.motor_fdi_config import load_named_motor_fdi_config
from companion.estimation.perception import Perception
from companion.estimation.perception_config import load_named_perception_config
from companion.link import ArduPilotLink
from companion.link.decode import TruthFix, truth_ne
from companion.link.tlog import MIN_LOG_MESSAGES, LogError, ParamEcho, TlogReplay, inspect_log
from companion.model.frames import quat_from_euler, rotate_body_to_ned, wrap_pi
from companion.app.summary import (DETECTIONS, FaultWindow, false_alarms, latency,
                                   wrong_identifications)
from companion.faults.vocabulary import motor_target
from companion.events import Event
from companion.model.params import VehicleParams, load_named_vehicle
from companion.samples import GpsSample, MagSample

#: the autopilot's HEARTBEAT type of a multirotor with this many motors (ArduCopter reports an
#: octa-quad as an octorotor)
_MAV_TYPES = {4: mavutil.mavlink.MAV_TYPE_QUADROTOR, 6: mavutil.mavlink.MAV_TYPE_HEXAROTOR,
              8: mavutil.mavlink.MAV_TYPE_OCTOROTOR}

#: SIM_* parameters whose non-zero value is a fault injection (ArduCopter SITL names)
_FAULT_PARAMS = ("SIM_GPS1_GLTCH", "SIM_GPS2_GLTCH", "SIM_ENGINE_FAIL", "SIM_ACC", "SIM_GYR",
                 "SIM_FTC_")


@dataclass
class ReplayResult:
    summary: dict
    run_dir: Path


def _injection_start(replay: TlogReplay) -> float | None:
    starts = [p.t for p in replay.params
              if p.name.startswith(_FAULT_PARAMS) and p.value != 0.0]
    return min(starts) if starts else None


#: SIM_* parameters that fault one numbered target while non-zero: pattern → target prefix
_TARGET_PARAMS = ((re.compile(r"SIM_GPS(\d)_GLTCH_[XYZ]$"), "gps"),
                  (re.compile(r"SIM_(?:ACC|GYR)(\d)_BIAS_[XYZ]$"), "imu"),
                  (re.compile(r"SIM_FTC_RF(\d)_(?:OFS|FAIL)$"), "lidar"))


def _faulted_targets(name: str, value: float, vehicle: VehicleParams) -> set[str]:
    """The targets SIM_* parameter ``name`` faults at ``value`` (the module docstring's list;
    other parameters fault none)."""
    if value == 0.0:
        return set()
    for pattern, prefix in _TARGET_PARAMS:
        match = pattern.match(name)
        if match:
            return {f"{prefix}{match.group(1)}"}
    bits = [bit for bit in range(32) if int(value) >> bit & 1]
    if name in ("SIM_ACC_FAIL_MSK", "SIM_GYR_FAIL_MSK"):
        return {f"imu{bit + 1}" for bit in bits}
    if name == "SIM_ENGINE_FAIL":
        channels = vehicle.servo_map.channels
        return {motor_target(channels.index(bit + 1)) for bit in bits if bit + 1 in channels}
    return set()


def fault_windows(params: Sequence[ParamEcho], vehicle: VehicleParams) -> tuple[FaultWindow, ...]:
    """The faults a log's SIM_* echoes set, on the log's clock: each (parameter, target) from
    the echo that faults the target to the echo that no longer does (inf: to the end)."""
    open_since: dict[tuple[str, str], float] = {}
    windows = []
    for echo in sorted(params, key=lambda p: p.t):
        faulted = _faulted_targets(echo.name, echo.value, vehicle)
        for key in [k for k in open_since if k[0] == echo.name and k[1] not in faulted]:
            windows.append(FaultWindow(key[1], open_since.pop(key), echo.t))
        for target in faulted:
            open_since.setdefault((echo.name, target), echo.t)
    windows += [FaultWindow(target, start, math.inf)
                for (_, target), start in open_since.items()]
    return tuple(windows)


def _declination(truth: TruthFix | None, mag: MagSample) -> float:
    """Declination (rad) = true yaw − magnetic heading of the level-compensated field."""
    if truth is None:
        return 0.0
    level = rotate_body_to_ned(quat_from_euler(truth.roll, truth.pitch, 0.0), mag.field)
    return wrap_pi(truth.yaw - math.atan2(-level[1], level[0]))


def _mav_type_name(mav_type: int) -> str:
    entry = mavutil.mavlink.enums["MAV_TYPE"].get(mav_type)
    return entry.name if entry is not None else f"MAV_TYPE {mav_type}"


def check_log(log: Path, vehicle_name: str, vehicle: VehicleParams) -> None:
    """Raise :class:`LogError` when ``log`` cannot be a replay of ``vehicle`` (module
    docstring); a log without an autopilot HEARTBEAT or SERVO_OUTPUT_RAW is not checked on
    what it lacks."""
    header = inspect_log(log)
    if header.bad_data >= header.messages:
        raise LogError(f"{log}: not a MAVLink log ({header.messages} MAVLink messages among "
                       f"{header.bad_data} stretches of other bytes, {log.stat().st_size} "
                       "bytes in all)")
    if header.messages < MIN_LOG_MESSAGES:
        raise LogError(f"{log}: only {header.messages} MAVLink messages, a replay needs at "
                       f"least {MIN_LOG_MESSAGES}")
    expected = _MAV_TYPES.get(vehicle.n_motors)
    if header.mav_type is not None and header.mav_type != expected:
        raise LogError(f"{log}: recorded by a {_mav_type_name(header.mav_type)} (HEARTBEAT), "
                       f"but --vehicle {vehicle_name} is a {_mav_type_name(expected)} with "
                       f"{vehicle.n_motors} motors")
    if header.active_outputs is not None and header.active_outputs != vehicle.n_motors:
        raise LogError(f"{log}: SERVO_OUTPUT_RAW drives {header.active_outputs} outputs, but "
                       f"--vehicle {vehicle_name} has {vehicle.n_motors} motors")


def replay(log: Path, out_dir: Path, vehicle_name: str,
           link_filters: str | None = None) -> ReplayResult:
    """Run the pipeline over ``log``; write ``out_dir``; return the summary. ``link_filters``:
    what the log's sensor stamps mean (``configs/filters/NAME.toml``, e.g. ``"ardupilot"`` for
    ArduPilot's; None: stamped at the measurement, as our simulator's). Raises
    FileNotFoundError for a missing log and :class:`LogError` for one that cannot be
    replayed as ``vehicle_name``'s, before writing anything."""
    vehicle = load_named_vehicle(vehicle_name)
    filters = (load_named_filter_config() if link_filters is None
               else load_named_link_filter_config(link_filters))
    check_log(log, vehicle_name, vehicle)
    source = TlogReplay(log)
    link = ArduPilotLink(source, servo_map=vehicle.servo_map)
    motor_fdi = MotorFdi(vehicle, load_named_motor_fdi_config())
    out_dir.mkdir(parents=True, exist_ok=True)
    events_file = (out_dir / "events.jsonl").open("w")
    events: list[dict] = []

    def emit(event: Event) -> None:
        record = event.to_dict()
        events.append(record)
        events_file.write(json.dumps(record) + "\n")
        events_file.flush()

    perception: Perception | None = None
    first_mag: MagSample | None = None
    errors: list[float] = []
    t = 0.0
    autopilot_t = 0.0           # the samples' clock: the autopilot's boot time, s
    offset = 0.0                # log time − autopilot time, fixed when the pipeline starts
    try:
        while (step_t := source.advance()) is not None:
            t = step_t
            samples = link.poll(t)
            autopilot_t = max([autopilot_t, *(s.t for s in samples)])
            for motor_event in motor_fdi.step(samples):
                emit(_on_log_clock(motor_event.event(), t - autopilot_t))
            first_mag = first_mag or next((s for s in samples if isinstance(s, MagSample)
                                           and s.instance == 0), None)
            if perception is None:
                perception = _start(vehicle, filters, link, samples, source, first_mag)
                if perception is None:
                    continue
                offset = t - autopilot_t
            perception.set_motor_effectiveness(motor_fdi.effectiveness)
            for output in perception.step(samples, autopilot_t):
                for event in output.events:
                    emit(_on_log_clock(event, offset))
                if source.truth and link.origin is not None:
                    errors.append(_horizontal_error(output.pose, source.truth[-1], link.origin))
    finally:
        events_file.close()
        source.close()
    summary = _summary(log, vehicle_name, t, source, events, errors, link, motor_fdi,
                       fault_windows(source.params, vehicle))
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return ReplayResult(summary, out_dir)


def _on_log_clock(event: Event, offset: float) -> Event:
    """An event re-stamped from the autopilot's clock to the log's (s since its first message)."""
    return replace(event, t=round(event.t + offset, 4))


def _start(vehicle, filters: FilterConfig, link: ArduPilotLink, samples, source: TlogReplay,
           mag: MagSample | None) -> Perception | None:
    origin = link.origin
    gps = next((s for s in samples if isinstance(s, GpsSample) and s.instance == 0), None)
    if origin is None or gps is None or mag is None:
        return None
    truth = source.truth[-1] if source.truth else None
    n, e, d = origin.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
    yaw = truth.yaw if truth is not None else 0.0
    return Perception(vehicle, load_named_perception_config(), filters, origin,
                      _declination(truth, mag), pose=(n, e, d, 0.0, 0.0, yaw))


def _horizontal_error(pose: np.ndarray, truth: TruthFix, origin) -> float:
    n, e = truth_ne(truth, origin)
    return float(math.hypot(pose[0] - n, pose[1] - e))


def _summary(log: Path, vehicle: str, duration: float, source: TlogReplay,
             events: list[dict], errors: list[float], link: ArduPilotLink,
             motor_fdi: MotorFdi, faults: Sequence[FaultWindow]) -> dict:
    start = _injection_start(source)
    return {
        "scenario": log.stem, "seed": None, "vehicle": vehicle, "duration_s": round(duration, 3),
        "events": events,
        "metrics": {
            "detection_latency_s": latency(events, DETECTIONS, start),
            "identification_latency_s": latency(events, ("identified",), start),
            "false_alarms": false_alarms(events, start),
            "wrong_identifications": wrong_identifications(events, faults),
            "voter_error_rms_m": (round(float(np.sqrt(np.mean(np.square(errors)))), 3)
                                  if errors else None),
            "voter_error_max_m": round(max(errors), 3) if errors else None,
            "rejected_samples": link.rejected,
            "bad_frames": source.bad_data + link.stats.bad_frames,
            "log_backwards": source.backwards,
            "motor_fdi_ignored": dict(motor_fdi.ignored),
        },
    }
