"""Which calibration row predicts the control step's time (issue 33, item 5): the BLAS reference
(``calibration.measure``) or the step's own mix (``calibration.measure_mix``).

The machine's speed is varied on purpose, by background load of different kinds (none; a busy
Python loop; a memory-bound copy loop; two busy loops on two cores), and under each the two rows and
the median step of three controllers are measured back to back. A row predicts the step well when
step / row stays the same however the machine is loaded: the table gives each ratio's spread
(coefficient of variation over the loads; lower is better). Run on different days, the same table
answers the issue's question across days; the runs' meta.json and every bench carry both rows.

    python experiments/calibration_study.py [--repeat 2]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import hmpc_cli  # noqa: E402, F401, I001 - first: its one-BLAS-thread setting must precede numpy's start
import numpy as np  # noqa: E402, I001

LOADS = {
    "quiet": [],
    "1 busy Python loop": ["while True: pass"],
    "1 memory-bound loop": ["import numpy as np\na = np.ones(2**25)\nwhile True: b = a.copy()"],
    "2 busy Python loops": ["while True: pass", "while True: pass"],
}
CASES = [  # (label, scenario, controller, overrides)
    ("dynamic MPC N=40 riccati", "configs/ci/payload_short.yaml", "dynamic_mpc", {"simulation.duration_s": 1.0}),
    ("kinematic MPC N=10 daqp", "configs/singularity.yaml", "kinematic_mpc", {"simulation.duration_s": 1.0}),
    ("OSC", "configs/ci/payload_short.yaml", "osc", {"simulation.duration_s": 1.0}),
]


def measure_under(programs: list[str]) -> dict[str, float]:
    from hmpc_cli import api
    from hmpc_cli.calibration import measure, measure_mix

    hogs = [subprocess.Popen([sys.executable, "-c", p]) for p in programs]
    try:
        time.sleep(0.5 if hogs else 0.0)
        out = {"blas": measure(2000)["median_ms"], "mix": measure_mix(1000)["median_ms"]}
        for label, scenario, controller, overrides in CASES:
            metrics = api.run(ROOT / scenario, [controller], overrides).metrics
            out[label] = float(metrics["compute_time_median_ms"].iloc[0])
        out["blas after"] = measure(2000)["median_ms"]
        out["mix after"] = measure_mix(1000)["median_ms"]
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2, help="rounds over the loads")
    args = parser.parse_args()
    rows = []
    for r in range(args.repeat):
        for load, programs in LOADS.items():
            m = measure_under(programs)
            m["load"], m["round"] = load, r + 1
            rows.append(m)
            print(f"{load:22s} round {r + 1}: BLAS {m['blas']:.3f} ms, mix {m['mix']:.3f} ms, "
                  + ", ".join(f"{c[0]} {m[c[0]]:.3f}" for c in CASES), flush=True)  # fmt: skip
    print("\n| load | round | BLAS row [ms] | mix row [ms] | " + " | ".join(c[0] + " [ms]" for c in CASES) + " |")
    print("|---|---|---|---|" + "---|" * len(CASES))
    for m in rows:
        blas, mix = (m["blas"] + m["blas after"]) / 2, (m["mix"] + m["mix after"]) / 2
        print(
            f"| {m['load']} | {m['round']} | {blas:.3f} | {mix:.3f} | "
            + " | ".join(f"{m[c[0]]:.3f}" for c in CASES)
            + " |"
        )
    print("\n| step | spread of step / BLAS row | spread of step / mix row |\n|---|---|---|")
    for label, *_ in CASES:
        step = np.array([m[label] for m in rows])
        blas = np.array([(m["blas"] + m["blas after"]) / 2 for m in rows])
        mix = np.array([(m["mix"] + m["mix after"]) / 2 for m in rows])
        cv = [float(np.std(x) / np.mean(x)) for x in (step / blas, step / mix)]
        print(f"| {label} | {cv[0]:.1%} | {cv[1]:.1%} |")
    step = np.array([[m[c[0]] for c in CASES] for m in rows])
    print(
        f"\nthe steps' own spread over the loads: {', '.join(f'{s:.1%}' for s in np.std(step, 0) / np.mean(step, 0))}"
    )


if __name__ == "__main__":
    main()
