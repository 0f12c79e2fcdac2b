"""Benchmark: simulator plant steps per second (plant + sensors, one vehicle, 400 Hz).

Run as ``ftc bench plant`` or ``python scripts/bench_plant.py`` (the same code).

Runs a hover of ``--duration`` simulated seconds through :class:`sitl.world.World` with the
default sensor suite (two IMUs at their rate, two GPS, two magnetometers, two lidars, the
barometer and ESC telemetry) and measures wall-clock time on this process's core. When a Python
with RotorPy installed is given (``--rotorpy-python``, default ``$FTC_ROTORPY_PYTHON``), the same
simulated duration of a RotorPy hover is run in that interpreter by ``scripts/rotorpy_hover.py``
and the ratio of our speed to theirs is reported (RotorPy's plant alone, started a hair off
equilibrium, against our plant *with* all sensors). RotorPy is not a dependency: install it in a
scratch venv (``python -m venv /tmp/rotorpy && /tmp/rotorpy/bin/pip install rotorpy==3.0.0``).

The last line printed is JSON (DESIGN.md "Contracts")::

    {"plant_steps_per_s": ..., "plant_cpu_steps_per_s": ..., "rotorpy_steps_per_s": ... | null,
     "ratio": ... | null, ...}

``ratio`` is of the wall-clock speeds (RotorPy's script times its loop on the wall clock).
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

from companion.model.params import load_named_vehicle
from sitl.sensors.suite import default_sensor_config_path, load_sensor_config
from sitl.world import World

RATE_HZ = 400.0


def hover_world(vehicle_name: str, seed: int = 0) -> tuple[World, tuple[float, ...]]:
    """A world hovering ``vehicle_name`` at 10 m with its hover PWM, and that PWM."""
    vehicle = load_named_vehicle(vehicle_name)
    pwm = vehicle.hover_pwm_us()
    world = World(vehicle, load_sensor_config(default_sensor_config_path()), seed=seed, rate_hz=RATE_HZ,
                  position_ned=(0.0, 0.0, -10.0), pwm_us=pwm)
    return world, pwm


def plant_steps_per_s(vehicle_name: str, duration_s: float, repeats: int) -> tuple[float, float]:
    """Best of ``repeats`` runs of ``duration_s`` simulated seconds: world steps per wall second
    (what RotorPy's side measures too) and per CPU second of this process (what does not
    depend on the other processes of a shared machine)."""
    steps = round(duration_s * RATE_HZ)
    best_wall = best_cpu = 0.0
    for _ in range(repeats):
        world, pwm = hover_world(vehicle_name)
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            world.step(pwm)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        best_wall = max(best_wall, steps / wall)
        best_cpu = max(best_cpu, steps / cpu)
    return best_wall, best_cpu


def rotorpy_steps_per_s(python: str | None, duration_s: float) -> dict | None:
    """Run scripts/rotorpy_hover.py under ``python`` and return its JSON line, or None."""
    if not python or not Path(python).exists():
        return None
    script = Path(__file__).resolve().parents[1] / "scripts" / "rotorpy_hover.py"
    # plant_nudged first: RotorPy's ordinary per-step cost (an exact equilibrium makes scipy's
    # step-size start-up 4x costlier; rotorpy_hover.py's docstring explains).
    out = subprocess.run([python, str(script), "--duration", str(duration_s),
                          "--modes", "plant_nudged", "plant"],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def run(vehicle: str, duration_s: float, repeats: int, rotorpy_python: str | None) -> int:
    """Run the benchmark; prints the result and ends with its JSON line. Returns exit code 0."""

    ours, ours_cpu = plant_steps_per_s(vehicle, duration_s, repeats)
    print(f"ftc-companion world ({vehicle}, {RATE_HZ:.0f} Hz, all sensors): {ours:,.0f} steps/s "
          f"= {ours / RATE_HZ:.1f}x real time ({ours_cpu:,.0f} steps per CPU second)")
    theirs = rotorpy_steps_per_s(rotorpy_python, duration_s)
    result = {"plant_steps_per_s": round(ours, 1), "plant_cpu_steps_per_s": round(ours_cpu, 1),
              "vehicle": vehicle, "rate_hz": RATE_HZ,
              "rotorpy_steps_per_s": None, "ratio": None}
    if theirs is not None:
        result["rotorpy_steps_per_s"] = theirs["rotorpy_steps_per_s"]
        result["rotorpy_version"] = theirs.get("rotorpy_version")
        result["ratio"] = round(ours / theirs["rotorpy_steps_per_s"], 2)
        print(f"RotorPy {theirs.get('rotorpy_version')}: {theirs['rotorpy_steps_per_s']:,.0f} steps/s")
    print(json.dumps(result))
    return 0
