"""Where Clarabel's time goes on the MPCs' QPs, and which of its settings buy time.

Each variant is one ``hmpc bench`` combination (payload scenario, N = 10, closed loop, the same
process), set through the controllers' ``solver_settings``; the table gives the step median, the
solve median, Clarabel's iterations and the solve time per iteration, and the tracking sums of the
timed stretch (a setting that loses accuracy shows there, or as failures).

    python experiments/clarabel_settings.py [--duration 2] [--horizon 10]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hmpc_cli.bench import plan_bench, run_bench

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "payload.yaml"
LOOSE = {"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-6, "tol_ktratio": 1e-5}

# name -> solver_settings (the project's defaults: iterative refinement off, tolerances as configured)
VARIANTS = {
    "project defaults": {},
    "iterative refinement on (Clarabel's default)": {"iterative_refinement_enable": True},
    "tolerances 1e-6": LOOSE,
    "no equilibration": {"equilibrate_enable": False},
    "faer direct solver": {"direct_solve_method": "faer"},
    "refinement on, tolerances 1e-6": {"iterative_refinement_enable": True, **LOOSE},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per variant")
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--budget", type=float, default=60.0, help="wall-clock seconds per variant")
    args = parser.parse_args()
    cases = [("kinematic_mpc", "sparse"), ("dynamic_mpc", "sparse"), ("dynamic_mpc", "condensed")]
    print(
        "| controller | form | Clarabel settings | step median ms | solve median ms | iterations | "
        "ms / iteration | Σ‖e_pos‖ m | Σ‖e_ori‖ rad | failures |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for controller, formulation in cases:
        for name, settings in VARIANTS.items():
            overrides = [f"controllers.{controller}.solver_settings={_flow(settings)}"]
            jobs = plan_bench(
                [CONFIG], [controller], [args.horizon], ["clarabel"], [formulation], args.duration, overrides, False
            )
            row = next(r for r in run_bench(jobs, args.budget) if r["kind"] == controller)
            per_iteration = row["solve_median_ms"] / max(row["iterations_median"], 1)
            print(
                f"| {controller} | {formulation} | {name} | {row['median_ms']:.2f} | {row['solve_median_ms']:.2f} | "
                f"{row['iterations_median']:.0f} | {per_iteration:.3f} | {row['accumulated_position_error_m']:.3f} | "
                f"{row['accumulated_orientation_error_rad']:.2f} | {row['solver_failures']} |",
                flush=True,
            )


def _flow(settings: dict) -> str:
    """A YAML flow mapping for an override value."""
    items = ", ".join(f"{k}: {str(v).lower() if isinstance(v, bool) else v}" for k, v in settings.items())
    return "{" + items + "}"


if __name__ == "__main__":
    main()
