"""Which calibration row predicts the control step's time (issue 33, item 5): the BLAS reference
(``calibration.measure``) or the step's own mix (``calibration.measure_mix``).

The machine's speed is varied on purpose, by background load of different kinds (none; a busy
Python loop; a memory-bound copy loop; two busy loops on two cores), and under each the two rows and
the median step of three controllers are measured back to back. A row predicts the step well when
step / row stays the same however the machine is loaded: the table gives each ratio's spread
(coefficient of variation over the loads; lower is better). Run on different days, the same table
answers the issue's question across days; the runs' meta.json and every bench carry both rows.

    python experiments/calibration_study.py [--repeat 2] [--csv FILE]
    python experiments/calibration_study.py --pool FILE

``--csv`` appends the rows (with the date and commit) to FILE; ``--pool`` prints the spreads over all
of FILE's rows of each commit that was read on more than one day: the cross-day answer.
docs/measurements/calibration-readings.csv holds the readings so far.
"""

from __future__ import annotations

import argparse
import csv
import datetime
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


STEPS = {"dynamic MPC N=40 riccati": "dynamic_ms", "kinematic MPC N=10 daqp": "kinematic_ms", "OSC": "osc_ms"}
FIELDS = ["date", "commit", "load", "round", "blas_ms", "mix_ms", *STEPS.values()]


def spread_table(rows: list[dict]) -> str:
    """The markdown table of each step's spread (coefficient of variation) of step / row, per row."""
    blas = np.array([float(m["blas_ms"]) for m in rows])
    mix = np.array([float(m["mix_ms"]) for m in rows])
    lines = [
        "| step | spread of step / BLAS row | spread of step / mix row | the step's own spread |",
        "|---|---|---|---|",
    ]
    for label, key in STEPS.items():
        step = np.array([float(m[key]) for m in rows])
        cv = [float(np.std(x) / np.mean(x)) for x in (step / blas, step / mix, step)]
        lines.append(f"| {label} | {cv[0]:.1%} | {cv[1]:.1%} | {cv[2]:.1%} |")
    return "\n".join(lines)


def pool(path: Path) -> None:
    """The spreads over every row of each commit read on more than one day (the same code, so the
    steps differ only by the machine), with each day's mean step and rows."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    for commit in dict.fromkeys(m["commit"] for m in rows):
        mine = [m for m in rows if m["commit"] == commit]
        days = list(dict.fromkeys(m["date"] for m in mine))
        if len(days) < 2:
            continue
        print(f"\ncommit {commit}: {len(mine)} rows on {', '.join(days)}\n")
        print("| day | BLAS row [ms] | mix row [ms] | " + " | ".join(f"{s} [ms]" for s in STEPS) + " |")
        print("|---|---|---|" + "---|" * len(STEPS))
        for day in days:
            d = [m for m in mine if m["date"] == day]
            means = [np.mean([float(m[k]) for m in d]) for k in ("blas_ms", "mix_ms", *STEPS.values())]
            print(f"| {day} | " + " | ".join(f"{v:.3f}" for v in means) + " |")
        print()
        print(spread_table(mine))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2, help="rounds over the loads")
    parser.add_argument("--csv", type=Path, default=None, help="append the rows to this CSV file")
    parser.add_argument("--pool", type=Path, default=None, help="only pool the readings of this CSV file")
    args = parser.parse_args()
    if args.pool is not None:
        pool(args.pool)
        return
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    stamp = {"date": datetime.date.today().isoformat(), "commit": commit.stdout.strip() or "?"}
    rows = []
    for r in range(args.repeat):
        for load, programs in LOADS.items():
            m = measure_under(programs)
            print(f"{load:22s} round {r + 1}: BLAS {m['blas']:.3f} ms, mix {m['mix']:.3f} ms, "
                  + ", ".join(f"{c[0]} {m[c[0]]:.3f}" for c in CASES), flush=True)  # fmt: skip
            row = {**stamp, "load": load, "round": r + 1}
            row["blas_ms"] = round((m["blas"] + m["blas after"]) / 2, 4)
            row["mix_ms"] = round((m["mix"] + m["mix after"]) / 2, 4)
            row.update({key: round(m[label], 4) for label, key in STEPS.items()})
            rows.append(row)
    print("\n| load | round | BLAS row [ms] | mix row [ms] | " + " | ".join(c[0] + " [ms]" for c in CASES) + " |")
    print("|---|---|---|---|" + "---|" * len(CASES))
    for m in rows:
        print(f"| {m['load']} | {m['round']} | {m['blas_ms']:.3f} | {m['mix_ms']:.3f} | "
              + " | ".join(f"{m[key]:.3f}" for key in STEPS.values()) + " |")  # fmt: skip
    print()
    print(spread_table(rows))
    if args.csv is not None:
        new = not args.csv.exists()
        with args.csv.open("a", newline="") as f:
            writer = csv.DictWriter(f, FIELDS)
            if new:
                writer.writeheader()
            writer.writerows(rows)
        print(f"\nappended {len(rows)} rows to {args.csv}")


if __name__ == "__main__":
    main()
