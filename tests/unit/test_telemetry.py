"""Telemetry encoders (sitl/vehicle/telemetry.py): packing, units and signs, missing data, extremes."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.model.params import VehicleParams
from companion.samples import (BaroSample, EscSample, GpsSample, ImuSample, MagSample,
                               RangeSample)
from sitl.physics.state import MotorTruth, TruthState
from sitl.sensors import Origin
from sitl.vehicle.telemetry import EKF_FLAGS_HEALTHY, Snapshot, Telemetry

M = mavlink
HOME = Origin(49.4, 2.8, 40.0, 0.483, 64.5, 1.5)
LEVEL = (1.0, 0.0, 0.0, 0.0)


def _truth(position=(0.0, 0.0, -3.0), quaternion=LEVEL, velocity=(0.0, 0.0, 0.0)) -> TruthState:
    return TruthState(10.0, position, velocity, quaternion, (0.0, 0.0, 0.0), (0.0, 0.0, -9.80665),
                      False)


def _samples(n_motors: int = 4, rangefinders: tuple[int, ...] = (0, 1)) -> dict:
    s = [ImuSample(10.0, i, (0.0, 0.0, -9.80665), (0.01, -0.02, 0.0)) for i in (0, 1)]
    s += [MagSample(10.0, i, (0.2, 0.0, 0.4)) for i in (0, 1)]
    s += [GpsSample(9.9, i, 49.4, 2.8, 43.0, (1.0, 1.0, 0.0), 3, 14, 0.9) for i in (0, 1)]
    s += [RangeSample(10.0, i, 3.0, 0.2, 40.0) for i in rangefinders]
    s += [BaroSample(10.0, 0, 100800.0, 30.0)]
    s += [EscSample(10.0, i, 5000.0, 5.5, 15.2, 35.0) for i in range(n_motors)]
    return {(type(x).__name__, x.instance): x for x in s}


def _snap(**kw) -> Snapshot:
    base = dict(time_boot_s=10.0, truth=_truth(), motors=MotorTruth((), (), (), (), ()),
                samples=_samples(), pwm_servo=(1500.0,) * 4 + (0.0,) * 12, armed=True,
                custom_mode=4, home=HOME, battery_voltage_v=15.2, battery_current_a=20.0,
                ekf_ok=True)
    base.update(kw)
    return Snapshot(**base)


def _wire(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    decoded = mavlink.MAVLink(None).parse_char(msg.pack(mavlink.MAVLink(None, srcSystem=1,
                                                                        srcComponent=1)))
    assert decoded is not None and decoded.get_type() == msg.get_type()
    return decoded


def _one(telemetry: Telemetry, msg_id: int, snap: Snapshot) -> mavlink.MAVLink_message:
    msgs = telemetry.messages(msg_id, snap)
    assert len(msgs) == 1
    return _wire(msgs[0])


def _numbers(msg: mavlink.MAVLink_message) -> list[float]:
    values: list[float] = []
    for name, value in msg.to_dict().items():
        if name == "q" and msg.get_type() == "HOME_POSITION":
            continue  # ArduPilot sends NaN there (its "unknown"), on purpose
        values += value if isinstance(value, list) else [value] if isinstance(value, (int, float)) else []
    return values


def test_every_message_packs_and_decodes(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    for msg_id in sorted(telemetry.message_ids):
        msgs = telemetry.messages(msg_id, _snap())
        if msg_id in (M.MAVLINK_MSG_ID_SCALED_IMU3, M.MAVLINK_MSG_ID_VIBRATION):
            assert msgs == []  # no third IMU/compass; nothing observed yet
            continue
        assert msgs, M.mavlink_map[msg_id].msgname
        for msg in msgs:
            assert all(math.isfinite(v) for v in _numbers(_wire(msg)))


def test_imu_at_rest_reads_minus_one_g_in_mg(tarot: VehicleParams) -> None:
    raw = _one(Telemetry(tarot), M.MAVLINK_MSG_ID_RAW_IMU, _snap())
    assert (raw.xacc, raw.yacc, raw.zacc) == (0, 0, -1000)
    assert (raw.xgyro, raw.ygyro) == (10, -20)          # mrad/s
    assert (raw.xmag, raw.zmag) == (200, 400)           # mGauss
    assert raw.time_usec == 10_000_000 and raw.id == 0
    imu2 = _one(Telemetry(tarot), M.MAVLINK_MSG_ID_SCALED_IMU2, _snap())
    assert imu2.zacc == -1000 and imu2.time_boot_ms == 10_000


def test_yaw_90_degrees_gives_heading_9000(tarot: VehicleParams) -> None:
    half = math.radians(90.0) / 2
    snap = _snap(truth=_truth(quaternion=(math.cos(half), 0.0, 0.0, math.sin(half))))
    telemetry = Telemetry(tarot)
    assert _one(telemetry, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, snap).hdg == 9000
    assert _one(telemetry, M.MAVLINK_MSG_ID_ATTITUDE, snap).yaw == pytest.approx(math.pi / 2)
    west = _snap(truth=_truth(quaternion=(math.cos(-half), 0.0, 0.0, math.sin(-half))))
    assert _one(telemetry, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, west).hdg == 27000


def test_ten_metres_north_raises_latitude_and_altitudes_are_mm(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    here = _one(telemetry, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, _snap())
    north = _one(telemetry, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                 _snap(truth=_truth(position=(10.0, 0.0, -3.0), velocity=(1.0, -2.0, 0.5))))
    assert (north.lat - here.lat) * 1e-7 == pytest.approx(10.0 / 111_320, rel=0.01)
    assert north.lon == here.lon
    assert here.relative_alt == 3000 and here.alt == pytest.approx(43_000, abs=2)
    assert (north.vx, north.vy, north.vz) == (100, -200, 50)   # cm/s, NED (+down)
    local = _one(telemetry, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, _snap())
    assert local.z == pytest.approx(-3.0)
    home = _one(telemetry, M.MAVLINK_MSG_ID_HOME_POSITION, _snap())
    assert (home.latitude, home.longitude, home.altitude) == (494_000_000, 28_000_000, 40_000)


def test_gps_and_baro_units(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    gps = _one(telemetry, M.MAVLINK_MSG_ID_GPS_RAW_INT, _snap())
    assert (gps.eph, gps.vel, gps.cog, gps.fix_type, gps.satellites_visible) == (90, 141, 4500, 3, 14)
    assert gps.alt == 43_000 and gps.time_usec == 9_900_000
    assert _one(telemetry, M.MAVLINK_MSG_ID_GPS2_RAW, _snap()).dgps_numch == 0
    baro = _one(telemetry, M.MAVLINK_MSG_ID_SCALED_PRESSURE, _snap())
    assert baro.press_abs == pytest.approx(1008.0) and baro.temperature == 3000


def test_distance_sensor_only_for_rangefinders_with_data(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    both = [_wire(m) for m in telemetry.messages(M.MAVLINK_MSG_ID_DISTANCE_SENSOR, _snap())]
    assert [(m.id, m.current_distance, m.min_distance, m.max_distance) for m in both] == [
        (0, 300, 20, 4000), (1, 300, 20, 4000)]
    assert all(m.orientation == 25 and m.type == M.MAV_DISTANCE_SENSOR_LASER
               and m.covariance == 0 for m in both)
    only_second = _snap(samples=_samples(rangefinders=(1,)))
    assert [m.id for m in telemetry.messages(M.MAVLINK_MSG_ID_DISTANCE_SENSOR, only_second)] == [1]
    stale = _snap(time_boot_s=11.0)
    assert telemetry.messages(M.MAVLINK_MSG_ID_DISTANCE_SENSOR, stale) == []


def test_esc_5_to_8_only_for_the_x8(tarot: VehicleParams, x8: VehicleParams) -> None:
    quad = Telemetry(tarot).messages(M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4, _snap())
    assert [m.get_type() for m in quad] == ["ESC_TELEMETRY_1_TO_4"]
    octo_snap = _snap(samples=_samples(n_motors=8))
    octo = Telemetry(x8).messages(M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4, octo_snap)
    assert [m.get_type() for m in octo] == ["ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8"]
    esc = _wire(quad[0])
    assert esc.voltage == [1520] * 4 and esc.current == [550] * 4 and esc.rpm == [5000] * 4
    assert esc.temperature == [35] * 4


def test_observe_integrates_esc_charge_and_vibration(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    telemetry.observe(EscSample(0.1 * k, 0, 0.0, 36.0, 15.2, 35.0) for k in range(11))
    esc = _wire(telemetry.messages(M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4,
                                   _snap(time_boot_s=1.0, samples={
                                       ("EscSample", 0): EscSample(1.0, 0, 0.0, 36.0, 15.2, 35.0)}))[0])
    assert esc.totalcurrent[0] == 10 and esc.count[0] == 11   # 36 A for 1 s = 10 mAh
    shaking = (ImuSample(k / 400, 0, (0.0, 0.0, -9.8 + (0.5 if k % 2 else -0.5)), (0.0,) * 3)
               for k in range(2000))
    telemetry.observe(shaking)
    vib = _one(telemetry, M.MAVLINK_MSG_ID_VIBRATION, _snap())
    assert vib.vibration_z == pytest.approx(0.5, rel=0.05) and vib.vibration_x == 0.0


def test_status_messages(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    sys = _one(telemetry, M.MAVLINK_MSG_ID_SYS_STATUS, _snap(battery_remaining_pct=97))
    assert (sys.onboard_control_sensors_present, sys.onboard_control_sensors_enabled,
            sys.onboard_control_sensors_health) == (1399979311, 1398930735, 1467088175)
    assert (sys.voltage_battery, sys.current_battery, sys.battery_remaining) == (15200, 2000, 97)
    no_gps = dict(_samples())
    del no_gps[("GpsSample", 0)]
    sick = _one(telemetry, M.MAVLINK_MSG_ID_SYS_STATUS, _snap(samples=no_gps, ekf_ok=False))
    assert not sick.onboard_control_sensors_health & (M.MAV_SYS_STATUS_SENSOR_GPS
                                                      | M.MAV_SYS_STATUS_AHRS)
    assert _one(telemetry, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, _snap()).flags == EKF_FLAGS_HEALTHY == 895
    assert _one(telemetry, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, _snap(ekf_ok=False)).flags == 167
    t1 = _one(telemetry, M.MAVLINK_MSG_ID_SYSTEM_TIME, _snap())
    t2 = _one(telemetry, M.MAVLINK_MSG_ID_SYSTEM_TIME, _snap(time_boot_s=11.0))
    assert t2.time_unix_usec - t1.time_unix_usec == 1_000_000 and t1.time_boot_ms == 10_000
    servo = _one(telemetry, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, _snap())
    assert (servo.port, servo.servo1_raw, servo.servo4_raw, servo.servo5_raw) == (0, 1500, 1500, 0)
    sim = _one(telemetry, M.MAVLINK_MSG_ID_SIMSTATE, _snap())
    assert sim.zacc == pytest.approx(-9.80665) and sim.lat == 494_000_000


def test_missing_data_gives_no_message(tarot: VehicleParams) -> None:
    telemetry = Telemetry(tarot)
    empty = _snap(samples={})
    for msg_id in (M.MAVLINK_MSG_ID_RAW_IMU, M.MAVLINK_MSG_ID_SCALED_IMU2, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                   M.MAVLINK_MSG_ID_GPS2_RAW, M.MAVLINK_MSG_ID_SCALED_PRESSURE,
                   M.MAVLINK_MSG_ID_DISTANCE_SENSOR, M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4,
                   M.MAVLINK_MSG_ID_HEARTBEAT):
        assert telemetry.messages(msg_id, empty) == []


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30, -1e30])
def test_extreme_and_nan_inputs_pack_without_nan(tarot: VehicleParams, bad: float) -> None:
    v3 = (bad, bad, bad)
    samples = {
        ("ImuSample", 0): ImuSample(10.0, 0, v3, v3), ("ImuSample", 1): ImuSample(10.0, 1, v3, v3),
        ("MagSample", 0): MagSample(10.0, 0, v3),
        ("GpsSample", 0): GpsSample(10.0, 0, bad, bad, bad, v3, 3, 14, bad),
        ("GpsSample", 1): GpsSample(10.0, 1, bad, bad, bad, v3, 3, 14, bad),
        ("RangeSample", 0): RangeSample(10.0, 0, bad, 0.2, 40.0),
        ("BaroSample", 0): BaroSample(10.0, 0, bad, bad),
        ("EscSample", 0): EscSample(10.0, 0, bad, bad, bad, bad),
    }
    truth = replace(_truth(), position_ned=v3, velocity_ned=v3, quaternion=(bad,) * 4,
                    rates_body=v3, specific_force_body=v3)
    snap = _snap(samples=samples, truth=truth, pwm_servo=(bad,) * 16, battery_voltage_v=bad,
                 battery_current_a=bad, home=Origin(49.4, 2.8, 40.0, 0.48, 64.5, 1.5))
    telemetry = Telemetry(tarot)
    telemetry.observe(samples.values())
    for msg_id in sorted(telemetry.message_ids):
        for msg in telemetry.messages(msg_id, snap):
            assert all(math.isfinite(v) for v in _numbers(_wire(msg)))
