"""Measure how fast the RotorPy multirotor simulator steps a hover.

This is a reference point for our own simulator's plant benchmark: it
reports RotorPy's steps per wall-clock second so that our benchmark can
quote the ratio of our speed to theirs.

RotorPy is NOT a dependency of this project.  Run this script with the
Python of a separate virtual environment that has RotorPy installed, e.g.::

    python3 -m venv /tmp/venv/rotorpy
    /tmp/venv/rotorpy/bin/pip install rotorpy==3.0.0
    /tmp/venv/rotorpy/bin/python scripts/rotorpy_hover.py --duration 10

What is measured (each a separate "mode", timed on its own):

``plant``
    Only the vehicle model: ``Multirotor.step(state, control, t_step)``
    called in a loop with constant ``cmd_motor_speeds`` equal to the hover
    speed ``sqrt(m g / (n k_eta))`` computed from the vehicle's parameters,
    starting from the hover state (rotors already at that speed).  This is
    the fair comparison to a plant-only benchmark.

``plant_nudged``
    The same, but starting with a tiny velocity (``--nudge``, default
    1e-6 m/s along x; rotor drag damps it, so it stays a hover).  RotorPy
    calls a fresh ``solve_ivp`` every step, and at an *exact* equilibrium
    (state derivative identically zero) scipy's initial-step heuristic
    starts at h = 1e-6 s and grows 10x per RK step, so ``plant`` costs
    32 derivative evaluations per 2.5 ms step where any non-degenerate
    state costs 8.  ``plant_nudged`` is RotorPy's ordinary per-step cost.

``se3``
    The plant plus RotorPy's ``SE3Control.update`` and ``HoverTraj.update``
    each step, holding the start point (a closed-loop hover without sensors).

``simulate`` (only when asked for)
    RotorPy's own ``rotorpy.simulate.simulate`` loop with the default
    sensors, wind and estimator that ``rotorpy.environments.Environment``
    supplies (IMU, motion capture, NullEstimator, NoWind), including its
    logging of every step.

Each step advances ``1 / --rate`` seconds (400 Hz by default) for
``--duration`` simulated seconds.  Wall-clock time is taken with
``time.perf_counter`` around the stepping loop only (construction and a few
untimed warm-up steps are excluded).  RotorPy integrates every step with
``scipy.integrate.solve_ivp`` (RK45 unless ``integrator_kwargs`` say
otherwise); the script counts the derivative evaluations per step in a
separate, untimed pass.

One JSON line is printed at the end.  Its top-level ``rotorpy_steps_per_s``,
``final_position_m`` and friends belong to the first mode run (``plant`` by
default); every mode's full result is under ``"modes"``.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import sys
import time
from collections.abc import Callable
from importlib import metadata
from typing import Any

PARAM_SETS: dict[str, str] = {
    # name -> module in rotorpy.vehicles holding `quad_params`
    "hummingbird": "rotorpy.vehicles.hummingbird_params",  # Multirotor's default
    "crazyflie": "rotorpy.vehicles.crazyflie_params",
    "crazyfliebrushless": "rotorpy.vehicles.crazyfliebrushless_params",
}
MODES: tuple[str, ...] = ("plant", "plant_nudged", "se3", "simulate")

State = dict[str, Any]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Time RotorPy stepping a quadrotor hover; print one JSON line.",
    )
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated seconds per mode (default: 10)")
    parser.add_argument("--rate", type=float, default=400.0,
                        help="step rate in Hz; t_step = 1/rate (default: 400)")
    parser.add_argument("--params", choices=sorted(PARAM_SETS), default="hummingbird",
                        help="RotorPy parameter set (default: hummingbird, "
                             "the one Multirotor imports as its default)")
    parser.add_argument("--modes", nargs="+", choices=MODES,
                        default=["plant", "plant_nudged", "se3"],
                        help="what to time, in order; the first one fills the "
                             "top-level JSON fields (default: plant plant_nudged se3)")
    parser.add_argument("--nudge", type=float, default=1e-6,
                        help="initial x velocity in m/s for plant_nudged (default: 1e-6)")
    parser.add_argument("--no-aero", action="store_true",
                        help="construct Multirotor with aero=False "
                             "(RotorPy's default is aero=True)")
    parser.add_argument("--method", default=None,
                        help="solve_ivp method to pass via integrator_kwargs "
                             "(default: RotorPy's own default, RK45)")
    parser.add_argument("--warmup", type=int, default=10,
                        help="untimed steps before each timed run (default: 10)")
    parser.add_argument("--count-steps", type=int, default=400,
                        help="steps in the untimed pass that counts derivative "
                             "evaluations per step; 0 skips it (default: 400)")
    args = parser.parse_args(argv)
    if args.duration <= 0 or args.rate <= 0:
        parser.error("--duration and --rate must be positive")
    return args


def hover_rotor_speed(params: dict[str, Any], g: float) -> float:
    """Rotor speed (rad/s) at which n equal rotors carry the vehicle's weight."""
    return float((params["mass"] * g / (params["num_rotors"] * params["k_eta"])) ** 0.5)


def hover_state(np: Any, num_rotors: int, speed: float) -> State:
    """Level, at rest at the origin, rotors spinning at `speed`."""
    return {
        "x": np.zeros(3),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),  # [i, j, k, w]
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(num_rotors, speed),
    }


def count_derivative_calls(vehicle: Any, run: Callable[[int], State], steps: int) -> float:
    """Average calls of vehicle._s_dot_fn per step over `steps` untimed steps.

    Shadows the bound method with a counting wrapper on this instance only
    (RotorPy's step() looks it up through `self`), then removes it again.
    """
    calls = 0
    inner = vehicle._s_dot_fn

    def counting(t: float, s: Any, cmd: Any) -> Any:
        nonlocal calls
        calls += 1
        return inner(t, s, cmd)

    vehicle._s_dot_fn = counting
    try:
        run(steps)
    finally:
        del vehicle._s_dot_fn
    return calls / steps


def summarize(np: Any, steps: int, wall_s: float, final: State, start: State,
              evals_per_step: float | None) -> dict[str, Any]:
    drift = float(np.linalg.norm(np.asarray(final["x"]) - np.asarray(start["x"])))
    return {
        "steps_per_s": steps / wall_s,
        "wall_s": wall_s,
        "steps": steps,
        "final_position_m": [float(c) for c in final["x"]],
        "position_drift_m": drift,
        "final_speed_m_s": float(np.linalg.norm(final["v"])),
        "final_rotor_speeds_rad_s": [float(c) for c in final["rotor_speeds"]],
        "derivative_evals_per_step": evals_per_step,
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t_step = 1.0 / args.rate
    steps = round(args.duration * args.rate)

    t0 = time.perf_counter()
    try:
        import importlib

        import numpy as np
        import scipy
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.trajectories.hover_traj import HoverTraj
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError as exc:
        sys.exit(f"rotorpy_hover.py needs rotorpy installed in this Python "
                 f"({sys.executable}): {exc}")
    params: dict[str, Any] = importlib.import_module(PARAM_SETS[args.params]).quad_params
    import_s = time.perf_counter() - t0

    integrator_kwargs = None if args.method is None else {"method": args.method}

    def make_vehicle(initial: State) -> Any:
        return Multirotor(params, initial_state=copy.deepcopy(initial),
                          control_abstraction="cmd_motor_speeds",
                          aero=not args.no_aero, integrator_kwargs=integrator_kwargs)

    probe = make_vehicle(hover_state(np, params["num_rotors"], 0.0))
    omega = hover_rotor_speed(params, probe.g)
    start = hover_state(np, params["num_rotors"], omega)
    integrator = "scipy.integrate.solve_ivp(" + ", ".join(
        f"{k}={v!r}" for k, v in probe.integrator_kwargs.items()) + ")"

    modes: dict[str, dict[str, Any]] = {}
    for mode in args.modes:
        if mode in ("plant", "plant_nudged"):
            init = copy.deepcopy(start)
            if mode == "plant_nudged":
                init["v"][0] = args.nudge
            vehicle = make_vehicle(init)
            control = {"cmd_motor_speeds": np.full(params["num_rotors"], omega)}

            def plant_run(n: int, vehicle: Any = vehicle, control: Any = control,
                          init: State = init) -> State:
                s = copy.deepcopy(init)
                for _ in range(n):
                    s = vehicle.step(s, control, t_step)
                return s

            plant_run(args.warmup)
            t0 = time.perf_counter()
            final = plant_run(steps)
            wall = time.perf_counter() - t0
            evals = (count_derivative_calls(vehicle, plant_run, args.count_steps)
                     if args.count_steps > 0 else None)
            modes[mode] = summarize(np, steps, wall, final, init, evals)
            if mode == "plant_nudged":
                modes[mode]["initial_velocity_m_s"] = [float(c) for c in init["v"]]

        elif mode == "se3":
            vehicle = make_vehicle(start)
            controller = SE3Control(params)
            trajectory = HoverTraj(x0=start["x"].copy())

            def se3_run(n: int, vehicle: Any = vehicle, controller: Any = controller,
                        trajectory: Any = trajectory) -> State:
                s = copy.deepcopy(start)
                t = 0.0
                control = controller.update(t, s, trajectory.update(t))
                for i in range(1, n + 1):
                    s = vehicle.step(s, control, t_step)
                    t = i * t_step
                    control = controller.update(t, s, trajectory.update(t))
                return s

            se3_run(args.warmup)
            t0 = time.perf_counter()
            final = se3_run(steps)
            wall = time.perf_counter() - t0
            evals = (count_derivative_calls(vehicle, se3_run, args.count_steps)
                     if args.count_steps > 0 else None)
            modes[mode] = summarize(np, steps, wall, final, start, evals)

        else:  # simulate: RotorPy's own loop with Environment's default components
            from rotorpy.environments import Environment
            from rotorpy.simulate import simulate

            def make_env() -> Any:
                vehicle = make_vehicle(start)
                return Environment(vehicle=vehicle, controller=SE3Control(params),
                                   trajectory=HoverTraj(x0=start["x"].copy()),
                                   sim_rate=args.rate)

            def sim_run(env: Any, t_final: float) -> tuple[Any, Any, Any]:
                out = simulate(env.world, copy.deepcopy(start), env.vehicle, env.controller,
                               env.trajectory, env.wind_profile, env.imu, env.mocap,
                               env.estimator, t_final, t_step, env.safety_margin,
                               use_mocap=False, terminate=False)
                return out[0], out[1], out[8]  # time, state, exit status

            if args.warmup > 0:
                sim_run(make_env(), args.warmup * t_step)
            env = make_env()
            t0 = time.perf_counter()
            times, states, exit_status = sim_run(env, args.duration)
            wall = time.perf_counter() - t0
            final = {k: v[-1] for k, v in states.items()}
            result = summarize(np, len(times) - 1, wall, final, start, None)
            result["exit_status"] = str(getattr(exit_status, "value", exit_status))
            modes[mode] = result

    primary = modes[args.modes[0]]
    report: dict[str, Any] = {
        "rotorpy_steps_per_s": primary["steps_per_s"],
        "rotorpy_version": metadata.version("rotorpy"),
        "integrator": integrator,
        "duration_s": args.duration,
        "steps": primary["steps"],
        "final_position_m": primary["final_position_m"],
        "position_drift_m": primary["position_drift_m"],
        "mode": args.modes[0],
        "rate_hz": args.rate,
        "t_step_s": t_step,
        "params": args.params,
        "aero": not args.no_aero,
        "hover_rotor_speed_rad_s": omega,
        "import_s": import_s,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "modes": modes,
    }
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
