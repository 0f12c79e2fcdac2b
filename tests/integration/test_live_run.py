"""``ftc run`` live against ``ftc sitl`` on a real-time TCP link (DESIGN.md "Three ways"):
the same core, the vehicle fault injected through a SIM_* PARAM_SET, the run directory."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest

from companion.app.live import VehicleFaultInjector, run_live
from companion.app.scenario import load_scenario
from companion.model.params import load_named_vehicle
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.server import Endpoint, SitlServer
from sitl.vehicle.vehicle import SimVehicle
from sitl.world import World

SCENARIO = """
name = "live_lidar"
vehicle = "tarot650"
duration_s = 3.0
[takeoff]
altitude_m = 1.5
settle_s = 1.0
[trajectory]
kind = "hold"
[[vehicle_faults]]
target = "lidar1"
kind = "offset"
value = -0.8
start = 1.0
[expect]
[[expect.events]]
kind = "identified"
branch = "B1"
fault = "hardware"
sensor = "lidar1"
within_s = 1.0
"""


@pytest.fixture()
def scenario(tmp_path: Path):
    path = tmp_path / "live_lidar.toml"
    path.write_text(SCENARIO)
    return load_scenario(path)


def test_vehicle_faults_become_sim_parameters(scenario) -> None:
    injector = VehicleFaultInjector(scenario.vehicle_faults,
                                    load_named_vehicle("tarot650").servo_map, (49.4, 8.6, 100.0))
    assert injector.commands(0.5) == []                      # before its start: neutral
    (command,) = injector.commands(1.5)
    assert (command.name, command.value) == ("SIM_FTC_RF1_OFS", -0.8)
    assert injector.commands(2.0) == []                      # unchanged: nothing re-sent
    (restore,) = injector.commands(None)
    assert (restore.name, restore.value) == ("SIM_FTC_RF1_OFS", 0.0)


def test_vehicle_faults_need_permission(scenario, tmp_path) -> None:
    with pytest.raises(PermissionError, match="allow-vehicle-faults"):
        run_live("tcp:127.0.0.1:9", scenario, tmp_path / "run")


def test_live_flight_against_ftc_sitl(scenario, tmp_path) -> None:
    vehicle = load_named_vehicle("tarot650")
    sim = SimVehicle(World(vehicle, load_sensor_config(default_sensor_config_path()), seed=2))
    server = SitlServer(sim, Endpoint.parse("tcp:127.0.0.1:0", ("tcp",)), [], 1.0)
    with server:
        host, port = server.address
        thread = threading.Thread(target=server.run, args=(60.0,), daemon=True)
        thread.start()
        try:
            result = run_live(f"tcp:{host}:{port}", scenario, tmp_path / "run",
                              allow_vehicle_faults=True, max_duration_s=45.0)
            restored = time.monotonic() + 5.0    # the restoring PARAM_SET is on its way
            while sim.params.get("SIM_FTC_RF1_OFS") != 0.0 and time.monotonic() < restored:
                time.sleep(0.05)
        finally:
            server.stop()
            thread.join(5.0)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary == result.summary
    assert result.passed, result.checks
    assert summary["landed"] and summary["mission_start_s"] is not None
    assert sim.params.get("SIM_FTC_RF1_OFS") == 0.0          # restored after the run
    assert (tmp_path / "run" / "flight.tlog").stat().st_size > 10_000
