"""A run's plots (``write_plots``: tracking, accumulated errors, joints, torques, compute time) and
the one matplotlib set-up every plot of the project uses (``pyplot``: Agg, imported when first needed).
Whole-run lines are drawn through each bucket's minimum and maximum (``thinned``), so every spike and
tick-to-tick flip stays visible at plot resolution.

A process that writes many runs' plots (a sweep's worker, the test suite) draws each into the figure
it drew the last one of its layout into, emptied (``kept_figure``): the axes and their ticks, most of a
figure's cost, are made once (a sweep point's five plots 4.5 → ~2.5 s), and the PNG is the one a fresh
figure gives, pixel for pixel (tests/unit/test_plots.py)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from hmpc_cli.metrics import accumulated_errors, step_ratios
from hmpc_cli.rollout import Rollout


def pyplot():
    """matplotlib's pyplot on the Agg backend (no display): the one set-up every plot of the project uses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_KEPT = threading.local()  # a thread's figures: never one figure drawn by two threads at once


def kept_figures() -> dict[str, tuple[tuple, object, object]]:
    """This thread's figures by plot name: (layout, figure, axes) of the last plot of that name drawn."""
    if not hasattr(_KEPT, "figures"):
        _KEPT.figures = {}
    return _KEPT.figures


def kept_figure(name: str, layout: tuple, **subplots):
    """A figure of ``subplots`` (``Figure.subplots``' arguments with ``figsize``) for the plot ``name``:
    the one this process drew its last ``name`` plot into if its ``layout`` was the same, emptied of
    every line, text, legend and limit drawn (as a fresh one draws), else a new one (not pyplot's: it
    lives as long as the thread keeps it, one per plot name)."""
    kept = kept_figures()
    cached = kept.get(name)
    if cached is not None and cached[0] == layout:
        _, fig, axes = cached
        _empty(fig)
        return fig, axes
    from matplotlib.figure import Figure

    figsize = subplots.pop("figsize")
    fig = Figure(figsize=figsize)
    axes = fig.subplots(**subplots)
    kept[name] = (layout, fig, axes)
    return fig, axes


def _empty(fig) -> None:
    """``fig`` as its axes were made: no artist, legend, title or label drawn, the colour cycle at its
    start, linear scales and both axes' limits autoscaled from the next data."""
    for legend in list(fig.legends):
        legend.remove()
    for ax in fig.axes:
        for artist in [*ax.lines, *ax.texts, *ax.collections, *ax.patches, *ax.images]:
            artist.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        ax.set_prop_cycle(None)
        ax.set_xscale("linear")  # a scale set after the lines were drawn autoscales as it did the first time
        ax.set_yscale("linear")
        for loc in ("left", "center", "right"):
            ax.set_title("", loc=loc)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.relim()
        ax.set_autoscale_on(True)


PNG_COMPRESSION = 3  # zlib's level: half the encoding time of its default 6, for files ~13 % larger


def save_png(fig, path: Path) -> Path:
    """``fig`` as the PNG every plot of a run is (110 dpi, ``PNG_COMPRESSION``)."""
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": PNG_COMPRESSION})
    return path


def write_plots(directory: Path, rollouts: list[Rollout], calibration_ms: float | None = None) -> list[Path]:
    """Every plot of a run; ``calibration_ms``: the machine's calibration row, which
    ``compute_time.png`` quotes and scales the step times by."""
    plt = pyplot()
    paths = [
        _plot_tracking(plt, directory / "tracking.png", rollouts),
        _plot_accumulated(plt, directory / "accumulated_errors.png", rollouts),
        _plot_joints(plt, directory / "joints.png", rollouts),
        _plot_torques(plt, directory / "torques.png", rollouts),
        _plot_compute_time(plt, directory / "compute_time.png", rollouts, calibration_ms),
    ]
    plt.close("all")
    return paths


PLOT_POINTS = 3000  # a whole-run line is drawn through at most ~2 x this many points


def thinned(t: np.ndarray, y: np.ndarray, points: int = PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` reduced to each bucket's minimum and maximum, in time order, when longer than
    ``2 * points``: a line through them looks as the full one does at plot resolution (every spike
    and every tick-to-tick flip band stays visible), at a fraction of the drawing time."""
    K = len(t)
    if 2 * points >= K:
        return t, y
    b = -(-K // points)  # bucket length
    m = (K // b) * b
    ty, yy = t[:m].reshape(-1, b), y[:m].reshape(-1, b)
    lo, hi = np.argmin(_nan_to(yy, np.inf), axis=1), np.argmax(_nan_to(yy, -np.inf), axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    rows = np.arange(len(yy))
    t_out = np.column_stack([ty[rows, first], ty[rows, second]]).ravel()
    y_out = np.column_stack([yy[rows, first], yy[rows, second]]).ravel()
    return np.concatenate([t_out, t[m:]]), np.concatenate([y_out, y[m:]])


def _nan_to(y: np.ndarray, value: float) -> np.ndarray:
    return np.where(np.isnan(y), value, y) if np.isnan(y).any() else y


def _figure_legend(fig, ax, ncol: int | None = None, top_in: float = 0.45) -> None:
    """One legend for the whole figure, in its own band ``top_in`` inches under the figure's top
    (the caller leaves that band free of panels and their titles)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(
            handles,
            labels,
            loc="upper center",
            bbox_to_anchor=(0.5, 1 - top_in / fig.get_figheight()),
            ncol=ncol or len(handles),
            fontsize=9,
            frameon=False,
        )


def line_widths(count: int, widest: float = 2.6, narrowest: float = 1.0) -> list[float]:
    """One width per controller, the first widest: where lines coincide each still shows as a band
    round the next (a controller drawn later never hides an earlier one)."""
    if count <= 1:
        return [narrowest]
    return [float(w) for w in np.linspace(widest, narrowest, count)]


def _plot_tracking(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Paper Fig. 3: the end-effector position against the reference (dashed, drawn on top), the
    position error, and the orientation error (the rotation vector log(R_d Rᵀ), world frame, in rad)
    of every controller, the first drawn widest so that coinciding lines stay visible."""
    fig, axes = kept_figure("tracking", (), nrows=3, ncols=3, figsize=(15, 9.5), sharex=True)
    ref = rollouts[0]
    colors = controller_colors(plt)
    widths = line_widths(len(rollouts))
    rows = (
        ("position {} [m]", lambda r, i: r.position[:, i], lambda i: ref.position_desired[:, i]),
        ("position error {} [m]", lambda r, i: r.position_error[:, i], None),
        ("orientation error about {} [rad]", lambda r, i: r.orientation_error[:, i], None),
    )
    for row, (title, value, desired) in enumerate(rows):
        for i, axis in enumerate("xyz"):
            a = axes[row, i]
            for c, r in enumerate(rollouts):
                a.plot(*thinned(r.t, value(r, i)), color=colors[c % len(colors)], lw=widths[c], label=r.controller)
            if desired is None:
                a.axhline(0.0, color="k", ls="--", lw=1.0, zorder=5)
            else:
                a.plot(*thinned(ref.t, desired(i)), "k--", lw=1.0, dashes=(5, 4), label="desired", zorder=5)
            a.set_title(title.format(axis), fontsize=10)
            a.grid(alpha=0.3)
    for a in axes[-1]:
        a.set_xlabel("t [s]")
    _figure_legend(fig, axes[0, 0])
    fig.suptitle(
        "End-effector position (desired: black dashed), position and orientation error",
        y=1 - 0.1 / fig.get_figheight(),
    )
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.06, right=0.985, top=1 - 1.15 / height, bottom=0.6 / height, hspace=0.3, wspace=0.22)
    return save_png(fig, path)


def _plot_accumulated(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Paper Fig. 4a: accumulated task error norms over time."""
    fig, axes = kept_figure("accumulated", (), nrows=1, ncols=2, figsize=(12, 4.5))
    for r in rollouts:
        pos, ori = accumulated_errors(r)
        axes[0].plot(*thinned(r.t, pos), label=r.controller)
        axes[1].plot(*thinned(r.t, ori), label=r.controller)
    axes[0].set_title("accumulated position error Σ‖e‖ [m]")
    axes[1].set_title("accumulated orientation error Σ‖e‖ [rad]")
    for a in axes:
        a.set_xlabel("t [s]")
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.92, bottom=0.12, wspace=0.2)
    return save_png(fig, path)


def _show_limits(ax, lo: float, hi: float, data_min: float, data_max: float) -> None:
    """The limits as red dashed lines, inside the axis: the axis is widened to show a limit within
    3 x the data's extent, and a farther one is written in the corner instead of off-axis."""
    span = max(data_max - data_min, 1e-9)
    bottom, top = data_min - 0.05 * span, data_max + 0.05 * span
    off = []
    for value in (lo, hi):
        if not np.isfinite(value):
            continue
        if data_min - 3 * span <= value <= data_max + 3 * span:
            bottom, top = min(bottom, value - 0.05 * span), max(top, value + 0.05 * span)
            ax.axhline(value, color=LIMIT_COLOR, lw=0.8, ls="--")
        else:
            off.append(value)
    ax.set_ylim(bottom, top)
    if off:
        text = "limits " + " / ".join(f"{v:.3g}" for v in off) + " off scale"
        ax.text(0.02, 0.03, text, transform=ax.transAxes, fontsize=7, color=LIMIT_COLOR)


def _plot_joints(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Paper Fig. 6: joint positions and velocities with their limits (red), and the velocity the
    position-controlled ones command: dashed, same colour, drawn over every measured line (which are
    wide and pale under them), so a command shows wherever it is, on its own measurement or not."""
    n = rollouts[0].q.shape[1]
    fig, axes = kept_figure("joints", (n,), nrows=2, ncols=n, figsize=(3.2 * n, 6.5), sharex=True, squeeze=False)
    lim = rollouts[0].limits
    colors = controller_colors(plt)
    widths = line_widths(len(rollouts), widest=3.0, narrowest=1.6)
    for j in range(n):
        for row, (quantity, lo, hi) in enumerate(
            (
                ("q", lim["lower_rad"][j], lim["upper_rad"][j]),
                ("dq", -lim["velocity_rad_s"][j], lim["velocity_rad_s"][j]),
            )
        ):
            a = axes[row, j]
            values = []
            for c, r in enumerate(rollouts):
                y = getattr(r, quantity)[:, j]
                a.plot(*thinned(r.t, y), color=colors[c % len(colors)], lw=widths[c], alpha=0.55, label=r.controller)
                values.append(y)
            for c, r in enumerate(rollouts):
                if quantity == "dq" and r.mode == "position":
                    command = r.dq_command[:, j]
                    a.plot(
                        *thinned(r.t, command),
                        color=colors[c % len(colors)],
                        lw=1.0,
                        dashes=(4, 2.5),
                        zorder=4,
                        label=f"{r.controller} command",
                    )
                    values.append(command)
            finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.zeros(1)
            finite = finite if finite.size else np.zeros(1)
            _show_limits(a, lo, hi, float(finite.min()), float(finite.max()))
            a.grid(alpha=0.3)
        axes[0, j].set_title(f"q{j + 1} [rad]")
        axes[1, j].set_title(f"dq{j + 1} [rad/s]")
        axes[1, j].set_xlabel("t [s]")
    _figure_legend(fig, axes[1, 0])
    fig.suptitle(
        "Joint positions and velocities (pale: measured; dashed: commanded; red dashed: limits)",
        y=1 - 0.1 / fig.get_figheight(),
    )
    fig.subplots_adjust(left=0.05, right=0.99, top=0.84, bottom=0.08, hspace=0.25, wspace=0.3)
    return save_png(fig, path)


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


LIMIT_COLOR = "#d62728"  # matplotlib's red: the limit lines' alone


def controller_colors(plt) -> list[str]:
    """The colour cycle without the limits' red (the Panda's dynamic MPC, the fourth controller, was
    drawn in it: issue 31)."""
    from matplotlib.colors import to_hex

    return [c for c in plt.rcParams["axes.prop_cycle"].by_key()["color"] if to_hex(c) != LIMIT_COLOR]


def _plot_torques(plt, path: Path, rollouts: list[Rollout]) -> Path:
    """Each joint's demanded (dotted) and applied (solid) torque against its limits (red), every
    controller: the whole run on the left, on the right the window where they move most (chatter,
    bang-bang switching and saturation show there at the tick scale)."""
    n = rollouts[0].q.shape[1]
    limit = rollouts[0].limits["torque_nm"]
    t0, t1 = zoom_window(rollouts)
    fig, axes = kept_figure(
        "torques", (n,), nrows=n, ncols=2, figsize=(15, 1.9 * n + 1), sharex="col", gridspec_kw={"width_ratios": [3, 1]}
    )
    axes = np.atleast_2d(axes)
    colors = controller_colors(plt)
    widths = line_widths(len(rollouts), widest=2.2, narrowest=0.7)  # the first widest: none hides another
    for j in range(n):
        for col, (lo, hi) in enumerate(((None, None), (t0, t1))):
            a = axes[j, col]
            for c, r in enumerate(rollouts):
                color = colors[c % len(colors)]
                # demanded: dotted, lighter and under the applied line, so the two read apart at any scale
                if lo is None:  # the whole run
                    a.plot(*thinned(r.t, r.tau_demanded[:, j]), color=color, lw=1.1, ls=":", alpha=0.55, zorder=2)
                    a.plot(*thinned(r.t, r.tau_applied[:, j]), color=color, lw=widths[c], label=r.controller, zorder=3)
                else:
                    sel = (r.t >= lo) & (r.t <= hi)
                    a.plot(r.t[sel], r.tau_demanded[sel, j], color=color, lw=1.1, ls=":", alpha=0.55, zorder=2)
                    style = dict(color=color, lw=widths[c], marker=".", ms=2, label=r.controller, zorder=3)
                    a.plot(r.t[sel], r.tau_applied[sel, j], **style)
            for value in (-limit[j], limit[j]):
                a.axhline(value, color=LIMIT_COLOR, lw=0.8, ls="--")
            # wide enough for the largest demand too (a position-controlled arm's can be several limits)
            demanded = max(float(np.nanmax(np.abs(r.tau_demanded[:, j]), initial=0.0)) for r in rollouts)
            reach = max(1.15 * limit[j], 1.05 * demanded) if np.isfinite(demanded) else 1.15 * limit[j]
            a.set_ylim(-reach, reach)
            a.grid(alpha=0.3)
        axes[j, 0].set_ylabel(f"τ{j + 1} [N·m]")
    fig.suptitle(
        "Applied (solid) and demanded (dotted) joint torque; red dashed: limits", y=1 - 0.1 / fig.get_figheight()
    )
    axes[0, 1].set_title(f"zoom {t0:.3f}–{t1:.3f} s\n(where the torques move most)", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    _figure_legend(fig, axes[0, 0])
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.07, right=0.99, top=1 - 1.0 / height, bottom=0.5 / height, hspace=0.3)
    return save_png(fig, path)


def _plot_compute_time(plt, path: Path, rollouts: list[Rollout], calibration_ms: float | None = None) -> Path:
    """Each controller's step time (its bucket maxima, so no spike is hidden) against the 1 kHz
    deadline; the legend, above the axis, gives each one's median and p99, and with the machine's
    calibration the same scaled to the reference machine (in brackets), the calibration in the title."""
    from hmpc_cli.calibration import REFERENCE_MS, scale_factor

    factor = scale_factor(calibration_ms)
    fig, ax = kept_figure("compute_time", (), figsize=(11, 4.4))
    colors = controller_colors(plt)
    for c, r in enumerate(rollouts):
        ms = r.compute_time_s * 1e3
        ok = ms[np.isfinite(ms)]
        label = r.controller
        if ok.size:
            median, p99 = float(np.median(ok)), float(np.percentile(ok, 99))
            label += f" ({median:.3g} / {p99:.3g} ms"
            label += f"; [{median * factor:.3g} / {p99 * factor:.3g}])" if factor else ")"
        ax.plot(*thinned(r.t, ms), color=colors[c % len(colors)], lw=0.5, label=label)
    ax.axhline(rollouts[0].dt * 1e3, color=LIMIT_COLOR, ls="--", lw=1, label="deadline (dt)")
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("compute time per step [ms]")
    ax.grid(alpha=0.3, which="both")
    title = "Step time per tick (legend: median / p99"
    if factor:
        title += (
            f"; [× {factor:.2f}: a machine whose calibration is {REFERENCE_MS} ms; this one's {calibration_ms:.3f}]"
        )
    fig.suptitle(title + ")", y=1 - 0.1 / fig.get_figheight(), fontsize=10 if factor else None)
    _figure_legend(fig, ax, ncol=min(3 if factor else 4, len(rollouts) + 1), top_in=0.4)
    per_row = 3 if factor else 4
    rows = -(-(len(rollouts) + 1) // per_row)
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.07, right=0.98, top=1 - (0.55 + 0.22 * rows) / height, bottom=0.5 / height)
    return save_png(fig, path)
