"""What the riccati warm start carries from tick to tick (issue 33): per tick of a closed loop, the
iterations and the smallest and largest positive multiplier it started from, and the histogram of
iterations with each count's median step time. It showed the multipliers of far bounds sinking ~200 ×
a tick through the denormals to 0 (every ~130 ticks a tick of 4-6 iterations, the p99 of the dynamic
MPC at N = 80), fixed by ``riccati_kernels.LAMBDA_FLOOR``.

    python experiments/warm_start_trace.py [SCENARIO] [--controller dynamic_mpc] [--horizon 80]
        [--seconds 1] [--every 10]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import hmpc_cli  # noqa: E402, F401, I001 - first: its one-BLAS-thread setting must precede numpy's start
import numpy as np  # noqa: E402, I001


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "configs" / "payload.yaml"))
    parser.add_argument("--controller", default="dynamic_mpc")
    parser.add_argument("--horizon", type=int, default=80)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument(
        "--every", type=int, default=10, help="print every this many ticks (and each tick of >1 iteration)"
    )
    args = parser.parse_args()

    from hmpc_cli import api
    from hmpc_cli.qp import riccati

    trace = []
    solve = riccati.RiccatiSolver.solve

    def traced(self):
        held = self.lam[self.lam > 0]
        out = solve(self)
        trace.append((out[2], held.min() if held.size else 0.0, held.max() if held.size else 0.0))
        return out

    riccati.RiccatiSolver.solve = traced
    overrides = {
        "simulation.duration_s": args.seconds,
        f"controllers.{args.controller}.horizon": args.horizon,
        f"controllers.{args.controller}.solver": "riccati",
    }
    result = api.run(args.scenario, [args.controller], overrides)
    step_ms = result.rollouts[args.controller].compute_time_s * 1e3
    trace = trace[-len(step_ms) :]  # the ticks' solves (the warm-up's tiny problem and the reset's come first)
    print(f"{args.scenario} {args.controller} N = {args.horizon}, {len(trace)} ticks; calibration row "
          f"{result.calibration['median_ms']:.3f} ms")  # fmt: skip
    print("tick  iterations  smallest / largest multiplier started from")
    for k, (iterations, low, high) in enumerate(trace):
        if k % args.every == 0 or iterations > 1:
            print(f"{k:5d}  {iterations:10d}  {low:.3g} / {high:.3g}")
    counts = np.array([t[0] for t in trace])
    print("\n| iterations | ticks | median step [ms] |\n|---|---|---|")
    for c in np.unique(counts):
        print(f"| {c} | {int((counts == c).sum())} | {np.median(step_ms[counts == c]):.3f} |")
    print(f"\nstep median {np.median(step_ms):.3f} ms, p99 {np.percentile(step_ms, 99):.3f} ms")


if __name__ == "__main__":
    main()
