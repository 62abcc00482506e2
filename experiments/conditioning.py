"""How far the CI-sized figures move when only the arithmetic changes (issue 11, item 4).

Runs configs/ci/payload_short.yaml with the shipped settings under: the default OpenBLAS kernels;
OPENBLAS_CORETYPE=Haswell and =Sandybridge (other kernels, other rounding); a 1e-12 rad and a
1e-13 rad perturbation of the initial joint position; and two BLAS threads. Each variant is its
own process (OpenBLAS reads its environment at load). Prints, per controller and figure, the
baseline value and the largest relative deviation of any variant from it.

    python experiments/conditioning.py [--controllers dynamic_mpc,kinematic_mpc] [--out spread.csv]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "configs" / "ci" / "payload_short.yaml"
FIGURES = [
    "accumulated_position_error_m",
    "accumulated_orientation_error_rad",
    "max_position_error_m",
    "max_orientation_error_rad",
    "torque_step_mean_ratio",
    "chatter_share",
    "saturated_steps",
]
VARIANTS = {  # name -> (environment changes, overrides)
    "default": ({}, []),
    "haswell": ({"OPENBLAS_CORETYPE": "Haswell"}, []),
    "sandybridge": ({"OPENBLAS_CORETYPE": "Sandybridge"}, []),
    "q0+1e-12": ({}, ["robot.initial_q_rad=[1e-12, 0.6, -1.2, 0.0, -1.3, 0.0]"]),
    "q0+1e-13": ({}, ["robot.initial_q_rad=[0.0, 0.6, -1.2, 1e-13, -1.3, 0.0]"]),
    "2 threads": ({"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}, []),
}
CHILD = """
import json, sys
from hmpc_cli.config import load_scenario
from hmpc_cli.metrics import compute_metrics
from hmpc_cli.runner import simulate
path, controllers, overrides = sys.argv[1], sys.argv[2].split(","), json.loads(sys.argv[3])
config = load_scenario(path, overrides)
print(json.dumps({c: compute_metrics(simulate(config, c)) for c in controllers}, default=float))
"""


def run_variant(env_changes: dict, overrides: list[str], controllers: list[str]) -> dict:
    env = {**os.environ, **env_changes}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(SCENARIO), ",".join(controllers), json.dumps(overrides)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="osc,hierarchical_ik,kinematic_mpc,dynamic_mpc")
    parser.add_argument("--out", type=Path, default=None, help="write the per-variant figures as CSV")
    args = parser.parse_args()
    controllers = args.controllers.split(",")
    results = {}
    for name, (env, overrides) in VARIANTS.items():
        print(f"running {name} ...", file=sys.stderr, flush=True)
        results[name] = run_variant(env, overrides, controllers)
    rows = []
    print(f"{'controller':16s} {'figure':36s} {'default':>12s} {'max rel. deviation':>20s}  worst variant")
    for c in controllers:
        for figure in FIGURES:
            base = results["default"][c][figure]
            deviations = {
                name: abs(r[c][figure] - base) / max(abs(base), 1e-300) if base else abs(r[c][figure])
                for name, r in results.items()
                if name != "default"
            }
            worst = max(deviations, key=deviations.get)
            print(f"{c:16s} {figure:36s} {base:12.6g} {deviations[worst]:20.3g}  {worst}")
            per_variant = {k: results[k][c][figure] for k in results}
            rows.append({"controller": c, "figure": figure, **per_variant})
    if args.out:
        import pandas as pd

        pd.DataFrame(rows).to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
