"""Where a run's wall time goes (issue 33, item 1): each part of ``hmpc run`` timed in one process.

Per controller, the closed loop split into the controller's step (and its own phases: nominal,
linearization, build, solve), the simulator (PyBullet's step and state read, the plant's effects
around them) and the loop's own bookkeeping (the rest: recording into the rollout, checks,
progress); then metrics, time series, plots and snapshots, and the process start-up (a fresh
interpreter importing what ``hmpc run`` imports). Every figure with the calibration rows of the same
run, and scaled to a machine whose BLAS row reads 0.12 ms.

    python experiments/wall_time.py [SCENARIO] [KEY=VALUE ...] [-c NAME ...] [--out FILE.md]

A sweep point is one such run without the controllers another point simulated; a robustness point
is one controller's loop on a plant of ``plant:`` keys (e.g. ``plant.actuation_delay_steps=1``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def start_up_s(repeats: int = 3) -> float:
    """A fresh interpreter importing the run's modules (the median of ``repeats``)."""
    code = "import hmpc_cli.cli, hmpc_cli.jobs, hmpc_cli.runner, hmpc_cli.simulator, hmpc_cli.controllers"
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


class Timed:
    """Wraps ``owner.name`` to add each call's duration to ``self.seconds``."""

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.original, self.seconds = owner, name, getattr(owner, name), 0.0
        timed = self

        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return timed.original(*args, **kwargs)
            finally:
                timed.seconds += time.perf_counter() - t0

        setattr(owner, name, wrapper)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.original)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "configs" / "payload.yaml"))
    parser.add_argument("overrides", nargs="*")
    parser.add_argument("-c", "--controller", action="append", default=None)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()

    from hmpc_cli import api, calibration, jobs, results
    from hmpc_cli import plots as run_plots
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.plant import Plant
    from hmpc_cli.runner import simulate
    from hmpc_cli.simulator import Simulator
    from hmpc_cli.snapshots import write_snapshots

    rows: list[tuple[str, float, float | None]] = []  # (part, seconds, ticks it spans or None)
    rows.append(("process start-up (imports, fresh interpreter)", start_up_s(), None))
    t0 = time.perf_counter()
    config = api.load(args.scenario, args.overrides)
    setup, models = jobs.prepare(config, args.scenario)
    rows.append(("scenario read, robot and models built, path checked", time.perf_counter() - t0, None))
    t0 = time.perf_counter()
    machine = jobs.measure_machine()
    rows.append(("calibration rows", time.perf_counter() - t0, None))
    names = args.controller or list(config.controllers)
    rollouts = []
    for name in names:
        hooks = [Timed(Simulator, "step"), Timed(Simulator, "state")]
        hooks += [Timed(Plant, m) for m in ("measure", "command", "torque", "friction")]
        t0 = time.perf_counter()
        rollout = simulate(config, name, setup=setup, models=models)
        loop = time.perf_counter() - t0
        for hook in hooks:
            hook.restore()
        K = len(rollout.t)
        step = float(rollout.compute_time_s.sum())
        simulator = hooks[0].seconds + hooks[1].seconds
        plant = sum(h.seconds for h in hooks[2:])
        rows.append((f"{name}: the whole rollout", loop, K))
        rows.append((f"{name}: · controller step", step, K))
        for phase, seconds in rollout.timings_s.items():
            rows.append((f"{name}: · · {phase}", float(np.nansum(seconds)), K))
        rows.append((f"{name}: · PyBullet step and state read", simulator, K))
        rows.append((f"{name}: · plant effects (delay, lag, noise, friction)", plant, K))
        rows.append((f"{name}: · the loop's own (recording, checks, set-up)", loop - step - simulator - plant, K))
        rollouts.append(rollout)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        t0 = time.perf_counter()
        for r in rollouts:
            compute_metrics(r)
        rows.append(("metrics", time.perf_counter() - t0, None))
        t0 = time.perf_counter()
        for r in rollouts:
            results.write_timeseries(folder / f"timeseries_{r.controller}.parquet", r)
        rows.append(("time series (Parquet)", time.perf_counter() - t0, None))
        t0 = time.perf_counter()
        run_plots.write_plots(folder, rollouts, machine["median_ms"])
        rows.append(("plots (five PNGs, matplotlib's import included)", time.perf_counter() - t0, None))
        t0 = time.perf_counter()
        payload = config.payload
        write_snapshots(
            folder / "snapshots.png",
            rollouts,
            setup,
            payload.size_m if payload else None,
            payload.com_offset_m if payload else None,
        )
        rows.append(("snapshots", time.perf_counter() - t0, None))

    total = sum(s for part, s, _ in rows if "·" not in part)
    scale = calibration.scale_factor(machine["median_ms"])
    simulated = sum(len(r.t) * r.dt for r in rollouts)
    lines = [
        f"`python experiments/wall_time.py {' '.join([args.scenario, *args.overrides])}`"
        + (f" `-c {' -c '.join(names)}`" if args.controller else ""),
        "",
        f"calibration {machine['median_ms']:.3f} ms (step mix {machine['mix_median_ms']:.3f} ms); scaled: "
        f"× {scale:.2f}, a machine whose row reads {calibration.REFERENCE_MS} ms. {simulated:.1f} s simulated, "
        f"{total:.1f} s in all one after the other ({total * scale:.1f} s scaled: "
        f"{simulated / (total * scale):.2f} × real time).",
        "",
        "| part | s | scaled s | µs a tick | share |",
        "|---|---|---|---|---|",
    ]
    for part, seconds, ticks in rows:
        per_tick = f"{seconds / ticks * 1e6:.0f}" if ticks else ""
        lines.append(f"| {part} | {seconds:.2f} | {seconds * scale:.2f} | {per_tick} | {seconds / total:.1%} |")
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
