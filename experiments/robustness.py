"""The robustness study (issue 18): how each controller degrades when the plant is not its model.

One effect at a time, each from the ideal plant up to a severe level, then the four together, on a
scenario (default: the whole payload scenario) and every controller it defines; the dynamic MPC is
run a second time with its delay compensation (``delay_compensation_steps`` = the plant's delay)
wherever the plant delays. The effects (``plant:`` keys, README *Scenario files*):

- ``delay``: ``actuation_delay_steps`` 0, 1, 2, 3 ticks;
- ``bandwidth``: ``torque_bandwidth_hz`` ∞, 500, 200, 100, 50 Hz;
- ``friction``: unknown joint friction, a share f of each joint's torque limit τ_max: Coulomb f·τ_max
  and viscous f·τ_max / q̇_max (f more at full speed), f = 0, 2, 5, 10 %;
- ``noise``: white noise on the measured state, 0, 1, 3, 10 × (1e-5 rad, 1e-3 rad/s);
- ``encoder``: the measured position rounded to an encoder of 2^b counts per joint revolution,
  b = 20, 16, 14, 12 (off first);
- ``together``: 1 tick, 200 Hz, 10 % friction and 1 × noise at once (issue 18's question), and the plant
  of ``configs/payload_realistic.yaml`` (1 tick, 200 Hz, 2 N·m Coulomb friction, 1 × noise; issue 27).

Writes ``<results>/robustness/<scenario>/<stamp>/``: ``metrics.csv`` (one row per point and controller,
every metric of ``hmpc run``, and the point's overrides, so any run can be repeated with ``hmpc run
SCENARIO`` and them), ``robustness.png`` (per effect: Σ‖e_pos‖, Σ‖e_ori‖ and
the mean torque step over the limits, one line per controller; a cross marks a run that diverged) and
``table.md``, and ``timing.json`` (its wall time, the calibration rows before and after, the time scaled to a
0.12 ms row by the faster of them). The folder appears only when everything is done (an interrupted study
leaves nothing).

Reproducibility: the same code on the same machine gives the same table to the last digit. Under any
change of arithmetic (another BLAS or CPU, or a code change at rounding level) most figures move by
~1e-12 relative, but two kinds of row move more, and are reproducible only to that: the encoder rows
(~1 %: rounding a position to an encoder step turns a 1e-16 difference into a whole count where a joint
sits on a step's edge) and loops that ring or lose QPs (the uncompensated dynamic MPC on 3 ticks of
delay: Σ‖e_pos‖ ~1 %, its count of failed QPs ~20 %; docs/measurements/2026-12-22-meshes-jacobi-poses.md).

    python experiments/robustness.py [SCENARIO] [--duration S] [--jobs J] [--only EFFECT ...] [--engine mujoco]
                                     [-c osc,dynamic_mpc,...]
    python experiments/robustness.py --replot RESULTS_DIR   (redraw a finished study's plot and table)
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NOISE = (1e-5, 1e-3)  # rad, rad/s: the "realistic encoder noise"
COMPENSATED = "dynamic_mpc_compensated"


def _friction(share: float, torque_nm, velocity_rad_s) -> list[str]:
    if share == 0:
        return []
    coulomb = [round(float(share * t), 6) for t in torque_nm]
    viscous = [round(float(share * t / v), 6) for t, v in zip(torque_nm, velocity_rad_s)]
    return [f"plant.friction_nm={coulomb}", f"plant.damping_nm_s_rad={viscous}"]


def _noise(scale: float) -> list[str]:
    if scale == 0:
        return []
    return [f"plant.sensor_noise={{q_rad: {scale * NOISE[0]:g}, dq_rad_s: {scale * NOISE[1]:g}}}"]


def points(torque_nm, velocity_rad_s) -> list[tuple[str, str, float, list[str], int]]:
    """(effect, label, level, overrides, delay) for every point; the ideal plant is each effect's first."""
    out = [("ideal", "ideal", 0.0, [], 0)]
    out += [("delay", f"{d} ticks", d, [f"plant.actuation_delay_steps={d}"], d) for d in (1, 2, 3)]
    out += [("bandwidth", f"{f:g} Hz", f, [f"plant.torque_bandwidth_hz={f:g}"], 0) for f in (500, 200, 100, 50)]
    out += [
        ("friction", f"{100 * s:g} %", 100 * s, _friction(s, torque_nm, velocity_rad_s), 0) for s in (0.02, 0.05, 0.1)
    ]
    out += [("noise", f"{s:g} x", s, _noise(s), 0) for s in (1, 3, 10)]
    out += [
        ("encoder", f"2^{b}", b, [f"plant.sensor_noise.encoder_resolution_rad={2 * math.pi / 2**b:.6g}"], 0)
        for b in (20, 16, 14, 12)
    ]
    together = ["plant.actuation_delay_steps=1", "plant.torque_bandwidth_hz=200"]
    together += _friction(0.1, torque_nm, velocity_rad_s) + _noise(1)
    out.append(("together", "1 tick + 200 Hz + 10 % + 1 x", 1.0, together, 1))
    # configs/payload_realistic.yaml's plant (issue 27): 1 tick, 200 Hz, 1 x noise, 2 N.m Coulomb friction
    realistic = ["plant.actuation_delay_steps=1", "plant.torque_bandwidth_hz=200", "plant.friction_nm=2", *_noise(1)]
    out.append(("together", "1 tick + 200 Hz + 2 N.m + 1 x", 2.0, realistic, 1))
    return out


def compensated_copy(source: Path) -> tuple[list[str], list[str]]:
    """The scenario's controllers, plus a copy of its dynamic MPC (``COMPENSATED``, whose delay
    compensation each point sets) as an override, so the scenario's own file (and its relative
    paths) is what every run reads; returns (controllers, overrides)."""
    import json

    from hmpc_cli import yamlio

    controllers = (yamlio.loads(source.read_text()) or {}).get("controllers") or {}
    names = list(controllers)
    dynamic = [n for n in names if (controllers[n] or {}).get("kind", n) == "dynamic_mpc"]
    if not dynamic:
        return names, []
    copy = {**(controllers[dynamic[0]] or {}), "kind": "dynamic_mpc"}
    return [*names, COMPENSATED], [f"controllers.{COMPENSATED}={json.dumps(copy)}"]


def plot(path: Path, rows: list[dict]) -> None:
    from hmpc_cli.plots import pyplot

    plt = pyplot()
    effects = [e for e in ("delay", "bandwidth", "friction", "noise", "encoder") if any(r["effect"] == e for r in rows)]
    metrics = [
        ("accumulated_position_error_m", "Σ‖e_pos‖ [m]"),
        ("accumulated_orientation_error_rad", "Σ‖e_ori‖ [rad]"),
        ("torque_hf_ratio", "HF τ / τ_max (RMS > ~40 Hz)"),
        ("torque_limit_share", "ticks with τ ≥ 99 % of a limit [%]"),
    ]
    linear = {"torque_limit_share": 100.0}  # a share, drawn in percent on a linear axis (it is often 0)
    axis_label = {
        "delay": "actuation delay [ticks]",
        "bandwidth": "torque bandwidth [Hz] (∞ = ideal)",
        "friction": "unknown friction [% of τ_max]",
        "noise": "sensor noise [× 1e-5 rad, 1e-3 rad/s]",
        "encoder": "encoder [bits per revolution] (∞ = ideal)",
    }
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(
        len(metrics), len(effects), figsize=(4.0 * len(effects), 3.0 * len(metrics)), sharey="row", squeeze=False
    )
    ideal_x = {"delay": 0, "friction": 0, "noise": 0, "bandwidth": 1000, "encoder": 24}
    for j, effect in enumerate(effects):
        for name in controllers:
            ideal = [r for r in rows if r["effect"] == "ideal" and r["controller"] == name]
            mine = [r for r in rows if r["effect"] == effect and r["controller"] == name]
            if not mine:
                continue
            series = [(ideal_x[effect], ideal[0])] if ideal else []
            series += [(r["level"], r) for r in mine]
            series.sort(key=lambda p: p[0])
            for i, (key, _) in enumerate(metrics):
                ax = axes[i, j]
                x = [p[0] for p in series]
                y = [100.0 * p[1][key] if key in linear else max(p[1][key], 1e-12) for p in series]
                (line,) = ax.plot(x, y, marker="o", ms=3, label=name)
                bad = [(xv, yv) for xv, yv, p in zip(x, y, series) if not math.isnan(p[1]["diverged_at_s"])]
                if bad:
                    ax.plot(*zip(*bad), "x", color=line.get_color(), ms=9, mew=2)
        for i, (key, label) in enumerate(metrics):
            ax = axes[i, j]
            if key in linear:  # the row shares its y axis: one range for all of it
                top = max((linear[key] * r[key] for r in rows if r[key] == r[key]), default=1.0)
                ax.set_ylim(0.0, 1.1 * top if top > 0 else 1.0)
            else:
                ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            if j == 0:
                ax.set_ylabel(label)
            if i == len(metrics) - 1:
                ax.set_xlabel(axis_label[effect])
        if effect in ("bandwidth",):
            for ax in axes[:, j]:
                ax.set_xscale("log")
                ax.set_xticks([50, 100, 200, 500, 1000], ["50", "100", "200", "500", "∞"])
        if effect == "delay":
            for ax in axes[:, j]:
                ax.set_xticks([0, 1, 2, 3])
        if effect == "noise":
            for ax in axes[:, j]:
                ax.set_xscale("symlog", linthresh=1.0)
                ax.set_xticks([0, 1, 3, 10], ["0", "1", "3", "10"])
        if effect == "encoder":
            for ax in axes[:, j]:
                ax.set_xticks([12, 14, 16, 20, 24], ["12", "14", "16", "20", "∞"])
    shown = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            shown.setdefault(label, handle)
    labels, handles = list(shown), list(shown.values())
    fig.suptitle("robustness: one plant effect at a time, from the ideal plant (× = diverged)", y=0.995, fontsize=11)
    ncol = max(1, len(labels))
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.965), ncol=ncol, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _diverged(r: dict) -> str:
    return "" if math.isnan(r["diverged_at_s"]) else f"{r['diverged_at_s']:.3f}"


def table(rows: list[dict]) -> str:
    lines = [
        "| effect | level | controller | Σ‖e_pos‖ m | Σ‖e_ori‖ rad | max ‖e_pos‖ m | HF τ/τ_max | τ at limit % "
        "| mean Δτ/τ_max | chatter % | failed QPs | diverged at s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['effect']} | {r['label']} | {r['controller']} | {r['accumulated_position_error_m']:.4g} "
            f"| {r['accumulated_orientation_error_rad']:.4g} | {r['max_position_error_m']:.3g} "
            f"| {r['torque_hf_ratio']:.3g} | {100 * r['torque_limit_share']:.2f} "
            f"| {r['torque_step_mean_ratio']:.3g} | {100 * r['chatter_share']:.2f} | {r['solver_failures']} "
            f"| {_diverged(r)} |"
        )
    return "\n".join(lines) + "\n"


def collect(tasks, results, copy: list[str]) -> list[dict]:
    """The rows, in the planned order, printed as they come (``results``: each task's metrics)."""
    rows = []
    for (effect, label, level, name, overrides), metrics in zip(tasks, results):
        m = metrics.iloc[0].to_dict()
        shown = [o for o in overrides if o not in copy]  # the copy's definition is the same everywhere
        rows.append({"effect": effect, "label": label, "level": level, "overrides": " ".join(shown), **m})
        print(
            f"{effect:9s} {label:28s} {name:24s} Σ‖e_pos‖ {m['accumulated_position_error_m']:10.4g} "
            f"Σ‖e_ori‖ {m['accumulated_orientation_error_rad']:10.4g} HF {m['torque_hf_ratio']:.3g} "
            f"at limit {100 * m['torque_limit_share']:5.2f} %",
            flush=True,
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "configs" / "payload.yaml"))
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--jobs", type=int, default=2, help="simulations at once (default 2)")
    parser.add_argument("--only", nargs="*", default=None, help="effects to run (the ideal plant always runs)")
    parser.add_argument("--results-dir", default=str(ROOT / "results"))
    parser.add_argument(
        "--engine", choices=["pybullet", "mujoco"], default=None, help="the plant's engine (default: the scenario's)"
    )
    parser.add_argument(
        "-c",
        "--controllers",
        default=None,
        help="comma-separated: these of the scenario's controllers only (default: every one; the compensated "
        "copy comes with the dynamic MPC)",
    )
    parser.add_argument("--replot", metavar="DIR", help="redraw robustness.png and table.md of a finished study")
    args = parser.parse_args()
    if args.replot:
        import pandas as pd

        folder = Path(args.replot)
        rows = pd.read_csv(folder / "metrics.csv").to_dict("records")
        (folder / "table.md").write_text(table(rows))
        plot(folder / "robustness.png", rows)
        print(folder)
        return

    import pandas as pd

    from hmpc_cli import api, workers
    from hmpc_cli.results import RunDirectory
    from hmpc_cli.robots.robot import build_robot_setup

    source = Path(args.scenario)
    engine = [] if args.engine is None else [f"simulation.engine={args.engine}"]
    base = api.load(
        source, overrides=engine
    )  # a wrong scenario (or a missing extra) is refused here, before anything is made
    limits = build_robot_setup(base).limits
    grid = points(list(limits.torque_nm), list(limits.velocity_rad_s))
    if args.only:
        grid = [p for p in grid if p[0] in ("ideal", *args.only)]
    common = engine + ([] if args.duration is None else [f"simulation.duration_s={args.duration:g}"])
    from hmpc_cli import calibration

    row_start = calibration.measure()["median_ms"]  # the machine's speed, for a scaled wall time (issue 33)
    started = time.perf_counter()
    names, copy = compensated_copy(source)
    if args.controllers:
        wanted = args.controllers.split(",")
        unknown = [c for c in wanted if c not in names]
        if unknown:
            raise SystemExit(f"--controllers: {', '.join(unknown)} not in {source} (it has {', '.join(names)})")
        kinds = {name: c.kind for name, c in base.controllers.items()}
        keep_copy = COMPENSATED in wanted or any(kinds.get(n) == "dynamic_mpc" for n in wanted)  # with one
        names = [n for n in names if n in wanted or (n == COMPENSATED and keep_copy)]
    common += copy
    with RunDirectory(Path(args.results_dir) / "robustness" / base.name) as run:
        tasks = []
        for effect, label, level, overrides, delay in grid:
            for name in names:
                extra = []
                if name == COMPENSATED:
                    if delay == 0:
                        continue  # without a delay it is the dynamic MPC itself
                    extra = [f"controllers.{COMPENSATED}.delay_compensation_steps={delay}"]
                tasks.append((effect, label, level, name, [*common, *overrides, *extra]))
        print(f"{len(tasks)} simulations on {args.jobs} workers")
        specs = [api.RunSpec(source, [t[3]], t[4]) for t in tasks]
        planned = api.load(source, copy)  # the controllers with the compensated copy: each run's rough cost
        costs = [workers.cost(planned, t[3]) for t in tasks]
        rows = collect(tasks, api.run_many(specs, args.jobs, costs), copy)  # nothing more starts on an error
        pd.DataFrame(rows).to_csv(run.tmp / "metrics.csv", index=False)
        (run.tmp / "table.md").write_text(table(rows))
        plot(run.tmp / "robustness.png", rows)
        wall = time.perf_counter() - started
        row_end = calibration.measure()["median_ms"]
        # by the faster of the two rows: a row read in a passing slow moment (0.218 at the start of one run
        # whose end read 0.150, 2026-12-22) would make the study look faster than it ran
        factor = calibration.scale_factor(min(row_start, row_end))
        timing = {
            "wall_s": round(wall, 1),
            "workers": args.jobs,
            "calibration_ms": round(row_start, 4),
            "calibration_end_ms": round(row_end, 4),
            "scaled_wall_s": round(wall * factor, 1) if factor else None,
        }
        (run.tmp / "timing.json").write_text(json.dumps(timing, indent=2) + "\n")
    print(
        f"{run.final} ({wall:.0f} s on {args.jobs} workers; calibration row {row_start:.3f} / {row_end:.3f} ms at "
        f"start / end: {timing['scaled_wall_s']} s scaled to a 0.12 ms row by the faster)"
    )


def _interrupted(signum, frame):
    raise KeyboardInterrupt  # SIGTERM / SIGHUP: the same clean-up as Ctrl-C (no partial folder left)


if __name__ == "__main__":
    import signal

    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, _interrupted)
    np.seterr(all="ignore")
    main()
