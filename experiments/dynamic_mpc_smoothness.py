"""Why the dynamic MPC's torque rang at the sampling rate, and what each remedy buys (issue 11).

Simulates the dynamic MPC on configs/payload.yaml (12 kg parcel, 30 s) and on the same path with a
1 kg parcel (10 s, nothing saturates), once per variant, with OSC as the baseline, and prints one
markdown table: accumulated errors, torque-step mean / max (over the limits), chatter share, share
of ticks at a torque limit, failed QPs and the step time. Variants are override lists (the shipped
settings plus the changes named); condensed + daqp is used throughout for speed (the sparse form
gives the same plans: tests/unit/test_dynamic_mpc.py).

    python experiments/dynamic_mpc_smoothness.py [--only NAME ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hmpc_cli import api

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "configs" / "payload.yaml"
D = "controllers.dynamic_mpc."
FAST = [f"{D}solver=daqp", f"{D}formulation=condensed"]
NO_TORQUE_TERMS = [f"{D}torque_rate_weight=0", f"{D}nominal_torque_weight=0"]
PAPER = [f"{D}discretization=explicit", f"{D}task_jacobians=projected", *NO_TORQUE_TERMS]
VARIANTS = {
    "the paper's (explicit Euler, projected J, no torque terms)": PAPER,
    "the paper's, anchor: command": [*PAPER, f"{D}anchor=command"],
    "the paper's + torque rate 1e-7": [*PAPER, f"{D}torque_rate_weight=1e-7"],
    "the paper's + deviation from the OSC torque 1e-8": [*PAPER, f"{D}nominal_torque_weight=1e-8"],
    "semi-implicit Euler": [f"{D}task_jacobians=projected", *NO_TORQUE_TERMS],
    "semi-implicit + full J": NO_TORQUE_TERMS,
    "+ torque rate 1e-9": [f"{D}nominal_torque_weight=0"],
    "+ torque rate 1e-8 instead": [f"{D}nominal_torque_weight=0", f"{D}torque_rate_weight=1e-8"],
    "+ deviation from the OSC torque 1e-9 (shipped)": [],
    "shipped, Q_d read on rad/s": [f"{D}normalized_time=false"],
}
CASES = {"12 kg, 30 s": [], "1 kg, 10 s": ["payload.mass_kg=1", "simulation.duration_s=10"]}


def row(case: str, variant: str, m: dict) -> str:
    return (
        f"| {case} | {variant} | {m['accumulated_position_error_m']:.3g} "
        f"| {m['accumulated_orientation_error_rad']:.3g} "
        f"| {m['torque_step_mean_ratio']:.3g} / {m['torque_step_max_ratio']:.2f} | {100 * m['chatter_share']:.2f} "
        f"| {100 * m['torque_at_limit_share']:.1f} | {m['solver_failures']} "
        f"| {m['compute_time_median_ms']:.2f} / {m['compute_time_p99_ms']:.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="variant names to run (default: all)")
    args = parser.parse_args()
    print(
        "| case | variant | Σ‖e_pos‖ m | Σ‖e_ori‖ rad | torque step mean / max | chatter % | at limit % "
        "| failed QPs | step ms median / p99 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for case, case_overrides in CASES.items():
        osc = api.run(SCENARIO, ["osc"], case_overrides).metrics.iloc[0].to_dict()
        print(row(case, "OSC", osc), flush=True)
        for variant, overrides in VARIANTS.items():
            if args.only and variant not in args.only:
                continue
            m = api.run(SCENARIO, ["dynamic_mpc"], [*case_overrides, *FAST, *overrides]).metrics.iloc[0].to_dict()
            print(row(case, variant, m), flush=True)


if __name__ == "__main__":
    main()
