"""How long a run's plots take (issue 33): ``plots.write_plots`` called several times in one process
on a finished run's time series, with the machine's calibration row.

The first call draws into fresh figures; later ones into the kept figures of the same layout
(``plots.kept_figure``), as a sweep's worker or the test suite does. Run it from an old checkout
(``PYTHONPATH=<worktree>``) and this one, alternated, for an A/B.

    python experiments/plot_timing.py RUN_DIR [--calls 4] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a run folder of hmpc run (its timeseries_*.parquet)")
    parser.add_argument("--calls", type=int, default=4, help="write_plots calls in this process (default 4)")
    parser.add_argument("--out", default=None, help="where the PNGs go (default: a temporary folder)")
    args = parser.parse_args()

    from hmpc_cli import calibration, plots
    from hmpc_cli.results import read_rollout

    run = Path(args.run_dir)
    names = sorted(p.stem.removeprefix("timeseries_") for p in run.glob("timeseries_*.parquet"))
    if not names:
        raise SystemExit(f"{run}: no timeseries_*.parquet (expected a run folder of hmpc run)")
    rollouts = [read_rollout(run, name) for name in names]
    plots.pyplot()  # matplotlib's import out of the first call's time
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="hmpc-plots-"))
    out.mkdir(parents=True, exist_ok=True)
    row = calibration.measure()["median_ms"]
    times = []
    for _ in range(args.calls):
        t0 = time.perf_counter()
        plots.write_plots(out, rollouts, row)
        times.append(time.perf_counter() - t0)
    size_kb = sum(p.stat().st_size for p in out.glob("*.png")) // 1000
    print(
        f"{plots.__file__}: {len(names)} controllers, calibration row {row:.3f} ms; write_plots "
        + ", ".join(f"{t:.2f}" for t in times)
        + f" s (first call: fresh figures); {size_kb} kB of PNGs in {out}"
    )


if __name__ == "__main__":
    main()
