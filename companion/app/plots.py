"""PNG plots of a run directory in the style of the thesis's figures (matplotlib, Agg).

This module owns :func:`plot_perception_run`, which reads a run's ``timeseries.csv`` and writes
the perception figures (thesis Fig 6.12–6.27): the horizontal path of each branch, the voter
and the truth; x, y, z of each branch against time with the fault window; the agreement
indicators s12, s13, s23; the residuals between the redundant sensors.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

_BRANCH_STYLE = {"B1": ("tab:red", "KF1"), "B2": ("tab:blue", "KF2"), "DM": ("tab:green", "DM"),
                 "voted": ("k", "voter"), "truth": ("tab:gray", "truth")}


def read_series(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Columns of ``timeseries.csv`` as float arrays (empty cells → NaN; ``phase`` as text)."""
    with (Path(run_dir) / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    columns: dict[str, np.ndarray] = {}
    for name in rows[0] if rows else ():
        values = [r[name] for r in rows]
        if name == "phase":
            columns[name] = np.array(values)
        else:
            columns[name] = np.array([float(v) if v != "" else np.nan for v in values])
    return columns


def _shade(ax, windows: list[tuple[float, float]]) -> None:
    for start, end in windows:
        ax.axvspan(start, end, color="tab:orange", alpha=0.15, lw=0)


def plot_perception_run(run_dir: str | Path, title: str,
                        fault_windows: list[tuple[float, float]] = ()) -> list[Path]:
    """Write ``path.png``, ``position.png``, ``agreement.png``, ``residuals.png`` into
    ``run_dir``; ``fault_windows``: (start, end) run times shaded on the time plots."""
    run_dir = Path(run_dir)
    s = read_series(run_dir)
    if "t" not in s:
        return []
    t = s["t"]
    written = []

    fig, ax = plt.subplots(figsize=(6, 5))
    for key in ("truth", "B1", "B2", "DM", "voted"):
        color, label = _BRANCH_STYLE[key]
        ax.plot(s[f"{key}_y"], s[f"{key}_x"], color=color, label=label, lw=1)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title}: horizontal path")
    ax.axis("equal")
    ax.legend(fontsize=8)
    written.append(_save(fig, run_dir / "path.png"))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, axis in zip(axes, ("x", "y", "z")):
        for key in ("truth", "B1", "B2", "DM", "voted"):
            color, label = _BRANCH_STYLE[key]
            ax.plot(t, s[f"{key}_{axis}"], color=color, label=label, lw=1)
        _shade(ax, list(fault_windows))
        ax.set_ylabel(f"{axis} NED (m)")
    axes[0].legend(fontsize=8, ncol=5)
    axes[0].set_title(f"{title}: position estimates")
    axes[-1].set_xlabel("time (s)")
    written.append(_save(fig, run_dir / "position.png"))

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, quantity in zip(axes, ("horizontal", "z")):
        for name, color in (("s12", "tab:purple"), ("s13", "tab:red"), ("s23", "tab:blue")):
            ax.plot(t, s[f"{name}_{quantity}"], color=color, label=name, lw=1)
        _shade(ax, list(fault_windows))
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(f"agreement {quantity}")
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title(f"{title}: agreement indicators")
    axes[-1].set_xlabel("time (s)")
    written.append(_save(fig, run_dir / "agreement.png"))

    kinds = [k for k in ("gps", "lidar", "mag", "accel", "gyro") if f"res_{k}" in s]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 1.6 * len(kinds) + 1), sharex=True,
                             squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds):
        ax.plot(t, s[f"res_{kind}"], lw=1)
        _shade(ax, list(fault_windows))
        ax.set_ylabel(kind)
    axes[0, 0].set_title(f"{title}: residuals between redundant sensors (SI)")
    axes[-1, 0].set_xlabel("time (s)")
    written.append(_save(fig, run_dir / "residuals.png"))
    return written


def plot_tracking(run_dir: str | Path, title: str) -> list[Path]:
    """Write ``tracking.png`` (the truth — or the vote, live — against the reference, per axis)
    and, when the series has the wind observer's estimate, ``wind.png`` (thesis Fig 4.2/4.4)."""
    run_dir = Path(run_dir)
    s = read_series(run_dir)
    if "t" not in s or np.all(np.isnan(s["ref_x"])):
        return []
    source = "truth" if not np.all(np.isnan(s["truth_x"])) else "voted"
    t = s["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, axis in zip(axes, ("x", "y", "z")):
        ax.plot(t, s[f"ref_{axis}"], "k--", lw=1, label="reference")
        ax.plot(t, s[f"{source}_{axis}"], color="tab:blue", lw=1, label=source)
        ax.set_ylabel(f"{axis} NED (m)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{title}: tracking")
    axes[-1].set_xlabel("time (s)")
    written = [_save(fig, run_dir / "tracking.png")]
    if "wind_est_fx" in s and not np.all(np.isnan(s["wind_est_fx"])):
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for ax, axis in zip(axes, ("x", "y")):
            ax.plot(t, s[f"wind_est_f{axis}"], color="tab:purple", lw=1, label="observer")
            ax.plot(t, s[f"wind_f{axis}"], "k--", lw=1, label="direct force (simulator)")
            ax.set_ylabel(f"F{axis} (N)")
        axes[0].legend(fontsize=8)
        axes[0].set_title(f"{title}: wind-force estimate")
        axes[-1].set_xlabel("time (s)")
        written.append(_save(fig, run_dir / "wind.png"))
    return written


_CONTROLLER_COLORS = {"obs_sta": "tab:blue", "adaptive_sta": "tab:red", "sta": "tab:green",
                      "pid": "tab:orange", "ardupilot": "tab:gray", "ardupilot_ff": "tab:purple"}


def true_disturbance_n(s: dict[str, np.ndarray], axis: str) -> np.ndarray:
    """The horizontal force the wind observer should see (N, NED ``axis``): the direct external
    force plus the drag of the air on the vehicle, where the series has the drag."""
    drag = s.get(f"drag_f{axis}")
    return s[f"wind_f{axis}"] + (0.0 if drag is None else np.nan_to_num(drag))


def plot_wind_comparison(runs: dict[str, Path], out_dir: str | Path, title: str) -> list[Path]:
    """Thesis Fig 4.1–4.4 for one scenario flown by several controllers (``runs``: controller →
    run directory): ``path.png``, each controller's true horizontal path against the reference,
    and ``wind_estimate.png``, the observer's force estimate of every run that has one against
    the true disturbance (:func:`true_disturbance_n`), over the mission."""
    out_dir = Path(out_dir)
    series = {name: read_series(run) for name, run in runs.items()}
    written = []
    fig, ax = plt.subplots(figsize=(6, 5))
    reference = None
    for name, s in series.items():
        mission = s["phase"] == "mission"
        ax.plot(s["truth_y"][mission], s["truth_x"][mission], lw=1, label=name,
                color=_CONTROLLER_COLORS.get(name))
        reference = reference or (s["ref_y"][mission], s["ref_x"][mission])
    if reference is not None:
        ax.plot(*reference, "k--", lw=1, label="reference")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title}: horizontal path")
    ax.axis("equal")
    ax.legend(fontsize=8)
    written.append(_save(fig, out_dir / "path.png"))
    estimated = {n: s for n, s in series.items()
                 if "wind_est_fx" in s and not np.all(np.isnan(s["wind_est_fx"]))}
    if estimated:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for ax, axis in zip(axes, ("x", "y")):
            for name, s in estimated.items():
                mission = s["phase"] == "mission"
                t = s["t"][mission] - s["t"][mission][0]
                ax.plot(t, s[f"wind_est_f{axis}"][mission], lw=1, label=f"{name} estimate",
                        color=_CONTROLLER_COLORS.get(name))
            s = next(iter(estimated.values()))
            mission = s["phase"] == "mission"
            ax.plot(s["t"][mission] - s["t"][mission][0], true_disturbance_n(s, axis)[mission],
                    "k--", lw=1, label="true (force + drag)")
            ax.set_ylabel(f"F{axis} (N)")
        axes[0].legend(fontsize=8)
        axes[0].set_title(f"{title}: wind-force estimate")
        axes[-1].set_xlabel("mission time (s)")
        written.append(_save(fig, out_dir / "wind_estimate.png"))
    return written


def plot_sweep(panels: dict[str, dict[str, dict[float, float]]], path: str | Path,
               title: str) -> Path:
    """One panel per metric (its name as the y label) of each controller's value against the
    wind speed (m/s): ``panels[metric][controller] = {speed: value}``; empty curves skipped."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.6 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, (metric, curves) in zip(axes[:, 0], panels.items()):
        for name, curve in curves.items():
            if curve:
                ax.plot(list(curve), list(curve.values()), "o-", lw=1, label=name,
                        color=_CONTROLLER_COLORS.get(name))
        ax.set_ylabel(metric)
        ax.legend(fontsize=8)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("steady wind speed (m/s)")
    return _save(fig, Path(path))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
