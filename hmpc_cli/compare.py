"""Comparing runs (``hmpc compare``, issue 31): run directories and sweep directories (their points) side
by side.

``collect`` reads each run's ``metrics.csv`` and resolved ``config.yaml``; ``comparison`` makes one row
per (run, controller) with every metric and one column per configuration key (dotted) whose value
differs between the runs; ``write`` puts ``comparison.csv``, ``comparison_errors.png`` (accumulated
errors over time, one line per run × controller) and ``comparison_torques.png`` (each joint's applied
torque, whole run and a 0.1 s zoom) into the output folder. Runs of robots with different joint counts
get no torque plot (a joint of one is not a joint of the other); the table and the error plot still
work.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hmpc_cli import yamlio
from hmpc_cli.errors import ConfigError

# the table's headline metrics: (header, column, format); lower is better for every one
HEADLINE = [
    ("Σ‖e_pos‖ [m]", "accumulated_position_error_m", "{:.4g}"),
    ("Σ‖e_ori‖ [rad]", "accumulated_orientation_error_rad", "{:.4g}"),
    ("max Δτ/lim", "torque_step_max_ratio", "{:.3g}"),
    ("HF τ/lim", "torque_hf_ratio", "{:.3g}"),
    ("max q̇/lim", "max_velocity_ratio", "{:.3g}"),
    ("median [ms]", "compute_time_median_ms", "{:.3f}"),
]


@dataclass
class Run:
    label: str
    path: Path
    metrics: Any  # pandas.DataFrame, one row per controller
    config: dict


def run_dirs(paths: list[Path]) -> list[Path]:
    """The run directories ``paths`` name: each a run (it holds ``metrics.csv``) or a sweep (its points,
    in name order). Anything else is one line naming it."""
    found: list[Path] = []
    for path in paths:
        if not path.is_dir():
            raise ConfigError(f"{path}: no such run or sweep directory")
        if (path / "metrics.csv").is_file():
            found.append(path)
        elif (path / "sweep.yaml").is_file():
            points = sorted(
                p for p in path.iterdir() if p.is_dir() and not p.name.startswith(".") and (p / "metrics.csv").is_file()
            )
            if not points:
                raise ConfigError(f"{path}: a sweep directory with no completed point")
            found.extend(points)
        else:
            raise ConfigError(f"{path}: not a run directory (no metrics.csv) nor a sweep directory (no sweep.yaml)")
    if len(found) < 2:
        raise ConfigError("hmpc compare: give two runs or more (or a sweep of two points or more)")
    return found


def _labels(dirs: list[Path]) -> list[str]:
    """Short names that tell the runs apart: the folder's name, with its parents' while two are alike."""
    depth = 1
    while True:
        labels = ["/".join(d.parts[-depth:]) for d in dirs]
        if len(set(labels)) == len(labels) or depth >= max(len(d.parts) for d in dirs):
            return labels
        depth += 1


def collect(paths: list[Path], controllers: list[str] | None = None) -> list[Run]:
    import pandas as pd

    dirs = run_dirs(paths)
    runs = []
    for label, path in zip(_labels(dirs), dirs):
        try:
            metrics = pd.read_csv(path / "metrics.csv")
            config = yamlio.loads((path / "config.yaml").read_text())
        except (OSError, UnicodeDecodeError, ConfigError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ConfigError(f"{path}: a damaged run ({first})") from None
        if "controller" not in metrics.columns or not isinstance(config, dict):
            raise ConfigError(
                f"{path}: a damaged run (metrics.csv has no controller column, or config.yaml no mapping)"
            )
        if controllers:
            metrics = metrics[metrics["controller"].isin(controllers)]
        runs.append(Run(label, path, metrics.reset_index(drop=True), config))
    if controllers and all(run.metrics.empty for run in runs):
        raise ConfigError(f"--controller: none of {', '.join(controllers)} is in these runs")
    return runs


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """A nested mapping as dotted keys (list items by index, as overrides name them)."""
    out: dict[str, Any] = {}
    if isinstance(data, dict):
        for key, value in data.items():
            out.update(flatten(value, f"{prefix}{key}."))
    elif isinstance(data, list) and any(isinstance(v, (dict, list)) for v in data):
        for i, value in enumerate(data):
            out.update(flatten(value, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = data
    return out


def differing_keys(runs: list[Run]) -> dict[str, list[Any]]:
    """The configuration keys whose values differ between the runs (absent counts as a value), with
    each run's value."""
    flat = [flatten(run.config) for run in runs]
    keys = sorted(set().union(*flat))
    return {key: [f.get(key) for f in flat] for key in keys if len({repr(f.get(key)) for f in flat}) > 1}


def comparison(runs: list[Run]):
    """One row per (run, controller): the run's label, every metric, every differing key's value."""
    import pandas as pd

    differ = differing_keys(runs)
    frames = []
    for i, run in enumerate(runs):
        frame = run.metrics.copy()
        frame.insert(0, "run", run.label)
        for key, values in differ.items():
            value = values[i]
            frame[key] = yamlio.dumps(value).strip() if isinstance(value, (list, dict)) else value
        frames.append(frame)
    return pd.concat(frames, ignore_index=True), list(differ)


def best_rows(table, column: str) -> set[int]:
    """The rows holding the lowest value of ``column`` among the rows of each controller kind."""
    best: set[int] = set()
    kinds = table["kind"] if "kind" in table.columns else table["controller"]
    for kind in kinds.unique():
        values = table.loc[kinds == kind, column].astype(float)
        if values.notna().any():
            best.add(int(values.idxmin()))
    return best


def write(runs: list[Run], out: Path) -> Path:
    """``comparison.csv`` and the two plots into ``out`` (a folder that exists)."""
    table, _ = comparison(runs)
    table.to_csv(out / "comparison.csv", index=False, float_format="%.6g")
    series = _series(runs)
    _plot_errors(series, out / "comparison_errors.png")
    joints = {s["tau"].shape[1] for s in series if s["tau"] is not None}
    if len(joints) == 1 and series:
        _plot_torques(series, out / "comparison_torques.png")
    return out


def _series(runs: list[Run]) -> list[dict]:
    import pandas as pd

    series = []
    for run in runs:
        for controller in run.metrics["controller"]:
            path = run.path / f"timeseries_{controller}.parquet"
            if not path.is_file():
                continue
            try:
                frame = pd.read_parquet(path)
            except Exception as exc:  # noqa: BLE001 - pyarrow raises its own kinds on a damaged file
                raise ConfigError(f"{path}: a damaged time series ({type(exc).__name__})") from None
            tau_cols = sorted(
                (c for c in frame.columns if c.startswith("tau_applied_")), key=lambda c: int(c.split("_")[2])
            )
            series.append(
                {
                    "label": f"{run.label} / {controller}",
                    "t": frame["t_s"].to_numpy(),
                    "pos": frame["position_error_norm_m"].to_numpy(np.float64),
                    "ori": frame["orientation_error_norm_rad"].to_numpy(np.float64),
                    "tau": frame[tau_cols].to_numpy(np.float64) if tau_cols else None,
                    "limits": _torque_limits(run.config, len(tau_cols)),
                }
            )
    return series


def _torque_limits(config: dict, n: int) -> np.ndarray | None:
    limits = (config.get("robot") or {}).get("torque_limits_nm")
    return np.array(limits, float) if isinstance(limits, list) and len(limits) == n else None


def _plot_errors(series: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), constrained_layout=True)
    for s in series:
        for ax, key in zip(axes, ("pos", "ori")):
            ax.plot(s["t"], np.cumsum(s[key]), label=s["label"], linewidth=1.2)
    axes[0].set_ylabel("Σ‖e_pos‖ [m]")
    axes[1].set_ylabel("Σ‖e_ori‖ [rad]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper left")
    fig.suptitle("accumulated errors, run × controller")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_torques(series: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = series[0]["tau"].shape[1]
    # the zoom: the 0.1 s where the applied torques of all runs move most
    t0 = series[0]["t"]
    motion = sum(np.abs(np.diff(s["tau"], axis=0)).sum(axis=1)[: len(t0) - 1] for s in series if len(s["t"]) == len(t0))
    window = max(1, int(round(0.1 / max(t0[1] - t0[0], 1e-9)))) if len(t0) > 1 else 1
    k = int(np.argmax(np.convolve(motion, np.ones(window), "valid"))) if np.size(motion) > window else 0
    zoom = (t0[k], t0[min(k + window, len(t0) - 1)])
    fig, axes = plt.subplots(n, 2, figsize=(14, 2.0 * n), squeeze=False, gridspec_kw={"width_ratios": [3, 1]})
    for j in range(n):
        for s in series:
            for ax in axes[j]:
                ax.plot(s["t"], s["tau"][:, j], linewidth=0.9, label=s["label"])
        limits = series[0]["limits"]
        for ax in axes[j]:
            if limits is not None:
                for sign in (-1, 1):
                    ax.axhline(sign * limits[j], color="0.3", linestyle="--", linewidth=0.8)
            ax.grid(alpha=0.3)
        axes[j, 0].set_ylabel(f"τ{j + 1} [N·m]")
        axes[j, 1].set_xlim(*zoom)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s] (zoom: where the torques move most)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle("applied joint torque, run × controller (dashed: limits)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
