"""The strongest baselines in the loop (issue 34), side by side in one ``hmpc run`` per scenario:

- ``configs/payload.yaml`` on the ideal plant and ``configs/payload_realistic.yaml`` (issue 19's real loop):
  OSC, the one-step QP (``qp_osc``, in both files), the dynamic MPC at N = 10 and 40 and Crocoddyl's
  nonlinear MPC (``crocoddyl_mpc``, Box-FDDP, one real-time iteration a tick) at N = 10 and 40;
- ``configs/singularity.yaml``: the IK and the kinematic MPC as shipped. A kinematic Crocoddyl variant is
  not natural: Crocoddyl's multibody models are torque-driven (a velocity-resolved arm would be a custom
  action model, no longer the library's own), so none is run.

Each run is an ordinary ``hmpc run`` (this prints its command line, the controllers added as overrides):
its folder under ``--results-dir`` has every metric, the time series and the plots. The table printed
(and written as ``baselines.md`` beside the runs) has the accumulated errors, the torque's content above
~40 Hz and its time at a limit, and the step time (median and p99) with the run's calibration row and
the times scaled to a 0.12 ms row.

    python experiments/baselines.py [--results-dir DIR] [--duration S] [--only payload,realistic,singularity]
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_DYNAMIC = "damping_weight: 1e-4, torque_weight: 0.0, keep_residual: true"  # payload.yaml's own
PEERS = [
    f"controllers.dynamic_mpc_n10={{kind: dynamic_mpc, horizon: 10, {SHIPPED_DYNAMIC}}}",
    "controllers.crocoddyl_n10={kind: crocoddyl_mpc, horizon: 10}",
    "controllers.crocoddyl_n40={kind: crocoddyl_mpc, horizon: 40}",
]
TORQUE = ["osc", "qp_osc", "dynamic_mpc_n10", "dynamic_mpc", "crocoddyl_n10", "crocoddyl_n40"]
SCENARIOS = {
    "payload": ("configs/payload.yaml", PEERS, TORQUE),
    "realistic": ("configs/payload_realistic.yaml", PEERS, TORQUE),
    "singularity": ("configs/singularity.yaml", [], ["hierarchical_ik", "kinematic_mpc"]),
}
COLUMNS = [
    ("Σ‖e_pos‖ [m]", "accumulated_position_error_m", "{:.4g}"),
    ("Σ‖e_ori‖ [rad]", "accumulated_orientation_error_rad", "{:.4g}"),
    ("HF τ/lim", "torque_hf_ratio", "{:.4f}"),
    ("at limit", "torque_at_limit_share", "{:.2%}"),
    ("max Δτ/lim", "torque_step_max_ratio", "{:.3f}"),
    ("failed", "solver_failures", "{:d}"),
    ("median [ms]", "compute_time_median_ms", "{:.3f}"),
    ("p99 [ms]", "compute_time_p99_ms", "{:.3f}"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results-dir", default="results/baselines")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the files')")
    parser.add_argument("--only", default=",".join(SCENARIOS))
    args = parser.parse_args()
    from hmpc_cli import api

    lines = []
    for key in args.only.split(","):
        path, peers, controllers = SCENARIOS[key]
        overrides = list(peers) + ([f"simulation.duration_s={args.duration}"] if args.duration else [])
        command = ["hmpc", "run", path, *overrides, "-c", ",".join(controllers), "--results-dir", args.results_dir]
        print(shlex.join(command), flush=True)
        result = api.run(
            str(ROOT / path),
            controllers=controllers,
            overrides=overrides,
            results_dir=args.results_dir,
            jobs=0,
        )
        meta = json.loads((Path(result.folder) / "meta.json").read_text())
        row = meta["calibration_ms"]["median"]
        scale = 0.12 / row
        lines += [
            f"### {key}: `{shlex.join(command)}`",
            "",
            f"{result.folder}; calibration row {row:.3f} ms (times × {scale:.2f} scale them to a 0.12 ms row)",
            "",
            "| controller | " + " | ".join(c for c, _, _ in COLUMNS) + " | median, p99 scaled [ms] |",
            "|---" * (len(COLUMNS) + 2) + "|",
        ]
        for _, m in result.metrics.iterrows():
            cells = [fmt.format(int(m[k]) if fmt == "{:d}" else float(m[k])) for _, k, fmt in COLUMNS]
            scaled = f"{m['compute_time_median_ms'] * scale:.3f}, {m['compute_time_p99_ms'] * scale:.3f}"
            lines.append(f"| {m['controller']} | " + " | ".join(cells) + f" | {scaled} |")
        lines.append("")
        print("\n".join(lines[-len(result.metrics) - 6 :]), flush=True)
    out = Path(args.results_dir) / "baselines.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
