"""Writing a run: ``results/<scenario>/<run_id>/`` with the resolved config, meta.json, one
timeseries Parquet file per controller, metrics.csv and the plots.

A run is written into a hidden temporary directory beside its final place and renamed into place
only when everything is written, so an error or Ctrl-C leaves nothing behind and an earlier run is
never overwritten (run ids are unique; a clash gets a suffix). matplotlib is imported lazily (Agg).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from hmpc_cli import yamlio
from hmpc_cli.metrics import METRIC_COLUMNS, accumulated_errors, step_ratios
from hmpc_cli.runner import Rollout

PACKAGES = ("hmpc_cli", "pin", "pybullet", "clarabel", "daqp", "numpy", "scipy", "pydantic", "pandas", "matplotlib", "pyarrow")


class RunDirectory:
    """Context manager: a temporary run directory, renamed into place on success, removed on failure."""

    def __init__(self, results_root: Path, scenario: str, now: dt.datetime | None = None) -> None:
        self.parent = Path(results_root) / scenario
        self.stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
        self.run_id = self.stamp
        self.final: Path = self.parent / self.stamp
        self.tmp: Path = self.parent / f".partial-{self.stamp}-{os.getpid()}"
        self._created: list[Path] = []  # folders this run made, innermost first

    def __enter__(self) -> RunDirectory:
        missing = [p for p in (self.parent, *self.parent.parents) if not p.exists()]
        self.parent.mkdir(parents=True, exist_ok=True)
        self._created = missing
        self.tmp.mkdir()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            for folder in self._created:  # leave no empty results tree behind either
                try:
                    folder.rmdir()
                except OSError:
                    break
            return
        suffix = 1
        while self.final.exists():  # never replace an earlier run
            suffix += 1
            self.run_id = f"{self.stamp}_{suffix}"
            self.final = self.parent / self.run_id
        self.tmp.rename(self.final)


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
        if out.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def write_meta(path: Path, **fields) -> None:
    meta = {
        "command": sys.argv,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": package_versions(),
        **fields,
    }
    path.write_text(json.dumps(meta, indent=2, default=str) + "\n")


def write_config(path: Path, plain: dict) -> None:
    path.write_text(yamlio.dumps(plain))


def timeseries_frame(r: Rollout):
    import pandas as pd

    n = r.q.shape[1]
    cols: dict[str, np.ndarray | list] = {"t_s": r.t}
    for i, ax in enumerate("xyz"):
        cols[f"position_desired_{ax}_m"] = r.position_desired[:, i]
        cols[f"position_{ax}_m"] = r.position[:, i]
    for i, ax in enumerate("xyzw"):
        cols[f"quaternion_desired_{ax}"] = r.quaternion_desired[:, i]
        cols[f"quaternion_{ax}"] = r.quaternion[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"position_error_{ax}_m"] = r.position_error[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"orientation_error_{ax}_rad"] = r.orientation_error[:, i]
    cols["position_error_norm_m"] = np.linalg.norm(r.position_error, axis=1)
    cols["orientation_error_norm_rad"] = np.linalg.norm(r.orientation_error, axis=1)
    for name, arr, unit in (
        ("q", r.q, "rad"),
        ("dq", r.dq, "rad_s"),
        ("q_command", r.q_command, "rad"),
        ("dq_command", r.dq_command, "rad_s"),
        ("tau_demanded", r.tau_demanded, "nm"),
        ("tau_applied", r.tau_applied, "nm"),
    ):
        for j in range(n):
            cols[f"{name}_{j + 1}_{unit}"] = arr[:, j]
    for j in range(n):
        cols[f"q_nominal_{j + 1}_rad"] = r.q_nominal[:, j]
    cols["compute_time_ms"] = r.compute_time_s * 1e3
    for phase, seconds in r.timings_s.items():
        cols[f"{phase}_time_ms"] = seconds * 1e3
    cols["solver_iterations"] = r.iterations
    cols["solver_status"] = r.status
    cols["nominal_fallback"] = r.nominal_fallback
    cols["nominal_rollout"] = r.nominal_rollout
    return pd.DataFrame(cols)


def write_timeseries(path: Path, r: Rollout) -> None:
    """The time series as Parquet, for plots and analysis (``pandas.read_parquet`` reads it): the
    signals as float32 (7 significant digits: 30 nm on a metre, 1e-6 N m on 10 N m) with the byte-
    stream-split encoding and zstd, ``t_s`` as float64; the metrics are computed from the float64
    rollout, not from this file. The main job's three 30 s series: 43 MB of float64 zstd, 28 MB
    with the byte-stream split, ~12 MB as float32 (2026-12-16)."""
    frame = timeseries_frame(r)
    signals = [c for c in frame.columns if frame[c].dtype == np.float64 and c != "t_s"]
    frame[signals] = frame[signals].astype(np.float32)
    floats = [c for c in frame.columns if frame[c].dtype.kind == "f"]
    others = [c for c in frame.columns if c not in floats]
    frame.to_parquet(
        path, index=False, compression="zstd", use_byte_stream_split=floats, use_dictionary=others or False
    )


def write_metrics(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    pd.DataFrame(rows, columns=METRIC_COLUMNS).to_csv(path, index=False, float_format="%.9g")


# -- plots ----------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_plots(directory: Path, rollouts: list[Rollout]) -> list[Path]:
    plt = _pyplot()
    paths = [
        _plot_tracking(plt, directory / "tracking.png", rollouts),
        _plot_accumulated(plt, directory / "accumulated_errors.png", rollouts),
        _plot_joints(plt, directory / "joints.png", rollouts),
        _plot_torques(plt, directory / "torques.png", rollouts),
        _plot_compute_time(plt, directory / "compute_time.png", rollouts),
    ]
    plt.close("all")
    return paths


def _plot_tracking(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Paper Fig. 3: end-effector position and orientation, desired vs actual."""
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True)
    ref = rollouts[0]
    rows = ((0, "position", "xyz", " [m]"), (1, "quaternion", "xyzw", ""))
    for row, quantity, components, unit in rows:
        desired = getattr(ref, f"{quantity}_desired")
        for i, ax in enumerate(components):
            a = axes[row, i]
            a.plot(ref.t, desired[:, i], "k--", lw=1.2, label="desired")
            for r in rollouts:
                a.plot(r.t, getattr(r, quantity)[:, i], lw=1, label=r.controller)
            a.set_title(f"{quantity} {ax}{unit}")
    axes[0, 3].axis("off")
    for a in axes[1]:
        a.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle("End-effector pose: desired vs actual")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _plot_accumulated(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Paper Fig. 4a: accumulated task error norms over time."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for r in rollouts:
        pos, ori = accumulated_errors(r)
        axes[0].plot(r.t, pos, label=r.controller)
        axes[1].plot(r.t, ori, label=r.controller)
    axes[0].set_title("accumulated position error Σ‖e‖ [m]")
    axes[1].set_title("accumulated orientation error Σ‖e‖ [rad]")
    for a in axes:
        a.set_xlabel("t [s]")
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _plot_joints(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Paper Fig. 6: joint positions and velocities with their limits (commands dashed)."""
    n = rollouts[0].q.shape[1]
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 6.5), sharex=True)
    lim = rollouts[0].limits
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j in range(n):
        for c, r in enumerate(rollouts):
            color = colors[c % len(colors)]
            axes[0, j].plot(r.t, r.q[:, j], color=color, lw=1, label=r.controller)
            axes[1, j].plot(r.t, r.dq[:, j], color=color, lw=1, label=r.controller)
            if r.mode == "position":
                axes[1, j].plot(r.t, r.dq_command[:, j], color=color, lw=0.6, ls=":", label=f"{r.controller} command")
        for row, (lo, hi) in (
            (0, (lim["lower_rad"][j], lim["upper_rad"][j])),
            (1, (-lim["velocity_rad_s"][j], lim["velocity_rad_s"][j])),
        ):
            for value in (lo, hi):
                if np.isfinite(value):
                    axes[row, j].axhline(value, color="r", lw=0.8, ls="--")
        axes[0, j].set_title(f"q{j + 1} [rad]")
        axes[1, j].set_title(f"dq{j + 1} [rad/s]")
        axes[1, j].set_xlabel("t [s]")
    axes[1, 0].legend(fontsize=7)
    fig.suptitle("Joint positions and velocities (red: limits)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


ZOOM_S = 0.1  # the torques plot's zoom window


def zoom_window(rollouts: list[Rollout], width_s: float = ZOOM_S) -> tuple[float, float]:
    """The window of ``width_s`` where the controllers' applied torques move most: the largest sum,
    over the window's ticks, of the largest per-joint torque step (over its limit) of any controller."""
    rough = [step_ratios(r.tau_applied, r.limits["torque_nm"]).max(axis=1) for r in rollouts if r.steps > 1]
    if not rough:
        return 0.0, width_s
    K = min(len(v) for v in rough)
    worst = np.max([v[:K] for v in rough], axis=0)
    dt = rollouts[0].dt
    w = max(1, min(K, int(round(width_s / dt))))
    sums = np.convolve(worst, np.ones(w), mode="valid")
    start = int(np.argmax(sums)) * dt
    return start, start + w * dt


def _plot_torques(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Each joint's demanded (dotted) and applied (solid) torque against its limits (red), every
    controller: the whole run on the left, on the right the window where they move most (chatter,
    bang-bang switching and saturation show there at the tick scale)."""
    n = rollouts[0].q.shape[1]
    limit = rollouts[0].limits["torque_nm"]
    t0, t1 = zoom_window(rollouts)
    fig, axes = plt.subplots(n, 2, figsize=(15, 1.9 * n + 1), sharex="col", gridspec_kw={"width_ratios": [3, 1]})
    axes = np.atleast_2d(axes)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j in range(n):
        for col, (lo, hi) in enumerate(((None, None), (t0, t1))):
            a = axes[j, col]
            for c, r in enumerate(rollouts):
                color = colors[c % len(colors)]
                sel = slice(None) if lo is None else (r.t >= lo) & (r.t <= hi)
                marker = "." if lo is not None else None
                a.plot(r.t[sel], r.tau_applied[sel, j], color=color, lw=0.7, marker=marker, ms=2, label=r.controller)
                a.plot(r.t[sel], r.tau_demanded[sel, j], color=color, lw=0.5, ls=":")
            for value in (-limit[j], limit[j]):
                a.axhline(value, color="r", lw=0.8, ls="--")
            a.set_ylim(-1.15 * limit[j], 1.15 * limit[j])
            a.grid(alpha=0.3)
        axes[j, 0].set_ylabel(f"τ{j + 1} [N·m]")
    axes[0, 0].set_title("applied (solid) and demanded (dotted) torque; red: limits")
    axes[0, 1].set_title(f"zoom {t0:.3f}–{t1:.3f} s (most torque motion)")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _plot_compute_time(plt, path: Path, rollouts: list[Rollout]) -> Path:
    fig, ax = plt.subplots(figsize=(10, 4))
    for r in rollouts:
        ax.plot(r.t, r.compute_time_s * 1e3, lw=0.5, label=r.controller)
    ax.axhline(rollouts[0].dt * 1e3, color="r", ls="--", lw=1, label="real-time deadline (dt)")
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("compute time per step [ms]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
