"""sitl/vehicle/params.py: the parameter table and ArduPilot's PARAM protocol over it."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import ConfigError
from sitl.vehicle.params import NO_INDEX, PARAM_TYPES, ParamStore
from tests.mavlink_wire import over_the_wire, param_set

def param_read(name: str = "", index: int = -1) -> mavlink.MAVLink_message:
    return over_the_wire(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), index))


@pytest.fixture
def store() -> ParamStore:
    return ParamStore.load()


def test_table_is_ordered_typed_and_named_like_mavlink(store: ParamStore) -> None:
    names = store.names()
    assert len(names) == len(set(names)) == len(store) > 80
    for index, name in enumerate(names):
        info = store.info(name)
        assert info.index == index and 0 < len(name) <= 16
        assert info.type_name in PARAM_TYPES
    # Instanced declarations expand in instance order at their place in the file.
    assert names[names.index("RNGFND1_TYPE") + 1] == "RNGFND2_TYPE"
    assert {"MAV1_RAW_SENS", "MAV2_RAW_SENS", "MAV3_EXTRA3", "SIM_FTC_RF2_FAIL"} <= set(names)


def test_defaults_are_arducopter_4_7s(store: ParamStore) -> None:
    expected = {
        "SYSID_THISMAV": 1, "FRAME_TYPE": 1, "GUID_TIMEOUT": 3.0, "GUID_OPTIONS": 0,
        "ANGLE_MAX": 4500, "WPNAV_SPEED": 1000, "WPNAV_SPEED_UP": 250, "WPNAV_SPEED_DN": 150,
        "LAND_SPEED": 50, "PILOT_SPEED_UP": 250, "FS_GCS_ENABLE": 0, "FS_GCS_TIMEOUT": 5.0,
        "ARMING_CHECK": 1, "RNGFND1_TYPE": 0, "RNGFND1_ORIENT": 25, "RNGFND2_MAX": 7.0,
        "GPS2_TYPE": 0, "SIM_GPS2_ENABLE": 0, "SIM_ENGINE_MUL": 1.0, "SIM_WIND_DIR": 180.0,
        "SIM_ESC_TELEM": 1, "MAV1_RAW_SENS": 0, "MAV1_EXTRA1": 0,
    }
    for name, value in expected.items():
        assert store.get(name) == pytest.approx(value), name
    assert store.get("RNGFND1_MIN") == pytest.approx(0.2)  # stored as float32


def test_types_match_the_recorded_arducopter_param_values(store: ParamStore) -> None:
    # PARAM_VALUE types in the real ArduCopter 4.7.0-dev SITL recordings (fixtures README).
    recorded = {"SIM_GPS1_GLTCH_X": mavlink.MAV_PARAM_TYPE_REAL32,
                "SIM_GPS1_GLTCH_Z": mavlink.MAV_PARAM_TYPE_REAL32,
                "SIM_ENGINE_FAIL": mavlink.MAV_PARAM_TYPE_INT32,
                "SIM_ENGINE_MUL": mavlink.MAV_PARAM_TYPE_REAL32}
    for name, mav_type in recorded.items():
        assert store.info(name).mav_type == mav_type


def test_request_list_sends_every_parameter_with_its_index(store: ParamStore) -> None:
    request = over_the_wire(mavlink.MAVLink_param_request_list_message(1, 1))
    replies = store.handle(request)
    assert replies is not None and len(replies) == len(store)
    for index, reply in enumerate(replies):
        decoded = over_the_wire(reply, 1, 1)
        assert decoded.get_type() == "PARAM_VALUE"
        assert decoded.param_id == store.names()[index]
        assert (decoded.param_index, decoded.param_count) == (index, len(store))
        assert decoded.param_type == store.info(decoded.param_id).mav_type


def test_request_read_by_name_echoes_index_minus_one_and_by_index_the_index(
        store: ParamStore) -> None:
    (by_name,) = store.handle(param_read("GUID_TIMEOUT"))
    assert (by_name.param_index, by_name.param_value) == (NO_INDEX, 3.0)
    (by_index,) = store.handle(param_read(index=2))
    assert (by_index.param_id, by_index.param_index) == ("FRAME_TYPE", 2)
    assert store.handle(param_read("NO_SUCH_PARAM")) == []
    assert store.handle(param_read(index=len(store))) == []


def test_param_set_stores_echoes_and_tells_listeners(store: ParamStore) -> None:
    changes: list[tuple[str, float]] = []
    store.add_listener(lambda name, value: changes.append((name, value)))
    (echo,) = store.handle(param_set("SIM_GPS1_GLTCH_X", 4.4916e-05))
    decoded = over_the_wire(echo, 1, 1)
    assert decoded.param_id == "SIM_GPS1_GLTCH_X" and decoded.param_index == NO_INDEX
    assert decoded.param_value == pytest.approx(4.4916e-05)
    assert changes == [("SIM_GPS1_GLTCH_X", store.get("SIM_GPS1_GLTCH_X"))]
    # Same value again: ArduPilot still echoes it, nothing changed for the listeners.
    assert len(store.handle(param_set("SIM_GPS1_GLTCH_X", 4.4916e-05))) == 1
    assert len(changes) == 1


def test_unknown_name_and_non_finite_values_are_dropped_silently(store: ParamStore) -> None:
    changes: list[str] = []
    store.add_listener(lambda name, value: changes.append(name))
    assert store.handle(param_set("SIM_NOT_A_PARAM", 1.0)) == []
    assert store.handle(param_set("SIM_WIND_SPD", math.nan)) == []
    assert store.handle(param_set("SIM_WIND_SPD", math.inf)) == []
    assert store.get("SIM_WIND_SPD") == 0.0 and changes == []


@pytest.mark.parametrize(("sent", "stored"), [
    (2.7, 2.0), (2.995, 3.0), (-1.995, -2.0), (-0.4, 0.0), (300.0, 127.0), (-300.0, -128.0),
])
def test_integer_parameters_follow_ap_param_set_float(store: ParamStore, sent: float,
                                                      stored: float) -> None:
    # AP_Param::set_float: ±0.01 then saturate to the type (INT8 here) and truncate.
    store.handle(param_set("FRAME_CLASS", sent))
    assert store.get("FRAME_CLASS") == stored


def test_out_of_range_values_are_stored_as_sent_like_arducopter(store: ParamStore) -> None:
    (echo,) = store.handle(param_set("ANGLE_MAX", 9000))  # @Range 1000 8000
    assert echo.param_value == 9000 and store.get("ANGLE_MAX") == 9000
    store.handle(param_set("SIM_ENGINE_FAIL", 16))
    assert store.get("SIM_ENGINE_FAIL") == 16


def test_messages_for_another_system_or_not_params_are_not_ours(store: ParamStore) -> None:
    assert store.handle(param_set("SIM_WIND_SPD", 5.0, target_system=7)) == []
    assert store.get("SIM_WIND_SPD") == 0.0
    assert store.handle(param_set("SIM_WIND_SPD", 5.0, target_system=0)) != []  # broadcast
    heartbeat = over_the_wire(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert store.handle(heartbeat) is None


def test_overrides_replace_defaults_within_range(store: ParamStore) -> None:
    octa = ParamStore.load(overrides={"FRAME_CLASS": 4, "FRAME_TYPE": 1})
    assert octa.get("FRAME_CLASS") == 4
    with pytest.raises(ConfigError, match="FRAME_CLASS.*out of range"):
        ParamStore.load(overrides={"FRAME_CLASS": 40})
    with pytest.raises(ConfigError, match="unknown parameter"):
        ParamStore.load(overrides={"FRAME_CLAS": 4})


@pytest.mark.parametrize(("text", "key", "message"), [
    ('[params.A]\ntype = "INT8"\ndefault = 200\n', "params.A.default", "out of range"),
    ('[params.A]\ntype = "INT8"\ndefault = 5\nrange = [0, 3]\n', "params.A.default",
     "out of range"),
    ('[params.A]\ntype = "INT64"\ndefault = 5\n', "params.A.type", "not allowed"),
    ('[params.A]\ntype = "INT8"\ndefault = 1.5\n', "params.A.default", "not an integer"),
    ('[params.A]\ntype = "REAL32"\ndefault = 1\nunit = "m"\n', "params.A.unit", "unknown key"),
    ('[params.A]\ntype = "REAL32"\ndefault = 1\nrange = [2, 1]\n', "params.A.range", "empty"),
    ('[params.THIS_NAME_IS_TOO_LONG]\ntype = "INT8"\ndefault = 1\n',
     "params.THIS_NAME_IS_TOO_LONG", "1 to 16 characters"),
    ('[params."A{n}"]\ninstances = [1, 1]\ntype = "INT8"\ndefault = 1\n', "params.A{n}",
     "declared twice"),
    ('[params."A{n}"]\ntype = "INT8"\ndefault = 1\n', "params.A{n}.instances", "missing"),
])
def test_bad_tables_name_file_key_and_range(write_toml, text: str, key: str,
                                            message: str) -> None:
    path = write_toml(text)
    with pytest.raises(ConfigError, match=message) as excinfo:
        ParamStore.load(path)
    assert excinfo.value.source == str(path) and excinfo.value.key == key
