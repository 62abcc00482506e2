"""A finished sweep summarised: ``summary.csv`` and the metrics against each axis."""

from __future__ import annotations

import re
from pathlib import Path

from hmpc_cli.sweep.grid import Job, SweepDefinition


def summarise(sweep_dir: Path, definition: SweepDefinition, jobs: list[Job]):
    """summary.csv: one row per run and controller, the axis values first, then the metrics."""
    import pandas as pd

    from hmpc_cli.metrics import METRIC_COLUMNS

    frames = []
    for job in jobs:
        metrics = pd.read_csv(sweep_dir / job.name / "metrics.csv")
        for key in reversed(list(definition.axes)):
            metrics.insert(0, key, [job.point[key]] * len(metrics))
        metrics.insert(0, "run", job.name)
        frames.append(metrics)
    summary = pd.concat(frames, ignore_index=True)
    summary = summary[["run", *definition.axes, *METRIC_COLUMNS]]
    summary.to_csv(sweep_dir / "summary.csv", index=False, float_format="%.9g")
    return summary


def write_sweep_plots(sweep_dir: Path, summary, axes: list[str], dt_s: float) -> list[Path]:
    """Per axis: compute time (median, p99, with the real-time line), accumulated errors and the
    applied torque's oscillation (``torque_hf_ratio``; the share of ticks at a limit) against it."""
    from hmpc_cli.plots import pyplot

    plt = pyplot()

    paths = []
    for axis in axes:
        numeric = summary[axis].map(lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)).all()
        fig, (a_time, a_pos, a_ori, a_smooth) = plt.subplots(1, 4, figsize=(21, 4.5))
        a_chatter = a_smooth.twinx()
        others = [a for a in axes if a != axis]  # one line per controller and value of the other axes
        for group, rows in summary.groupby(["controller", *others], sort=False):
            group = group if isinstance(group, tuple) else (group,)
            label = ", ".join([str(group[0])] + [f"{k}={v}" for k, v in zip(others, group[1:])])
            rows = rows.sort_values(axis) if numeric else rows
            x = rows[axis] if numeric else rows[axis].astype(str)
            a_time.plot(x, rows["compute_time_median_ms"], "o-", label=f"{label} median")
            a_time.plot(x, rows["compute_time_p99_ms"], "s--", alpha=0.6, label=f"{label} p99")
            a_pos.plot(x, rows["accumulated_position_error_m"], "o-", label=label)
            a_ori.plot(x, rows["accumulated_orientation_error_rad"], "o-", label=label)
            (line,) = a_smooth.plot(x, rows["torque_hf_ratio"], "o-", label=f"{label} HF τ/limit")
            a_chatter.plot(x, 100 * rows["torque_limit_share"], "x:", color=line.get_color(), label=f"{label} at limit")
        a_time.axhline(dt_s * 1e3, color="r", ls="--", lw=1, label="real time (dt)")
        a_chatter.set_ylim(bottom=0)
        a_chatter.set_ylabel("ticks with a torque at its limit [%] (x, dotted)")
        for a, column in ((a_pos, "accumulated_position_error_m"), (a_ori, "accumulated_orientation_error_rad")):
            if (summary[column] > 0).all():
                a.set_yscale("log")
        a_time.set_ylabel("compute time per step [ms]")
        a_pos.set_ylabel("Σ‖e_pos‖ [m]")
        a_ori.set_ylabel("Σ‖e_ori‖ [rad]")
        a_smooth.set_ylabel("applied torque: RMS above ~40 Hz / limit (o, solid)")
        for a in (a_time, a_pos, a_ori, a_smooth):
            a.set_xlabel(axis)
            a.grid(alpha=0.3)
        for a in (a_time, a_pos, a_ori):
            a.legend(fontsize=7)
        handles, labels = (
            sum(pair, []) for pair in zip(*(ax.get_legend_handles_labels() for ax in (a_smooth, a_chatter)))
        )
        a_smooth.legend(handles, labels, fontsize=7)
        fig.suptitle(f"sweep over {axis}")
        fig.tight_layout()
        path = sweep_dir / f"sweep_{re.sub(r'[^A-Za-z0-9_.-]+', '_', axis)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
