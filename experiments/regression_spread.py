"""How far each regression reference moves when only the arithmetic changes, and the tolerances
that follow from it (issue 12; it replaces issue 11's conditioning study).

Simulates every reference case of ``tests/regression/cases.py`` (``REFERENCE_CASES``) with the
shipped settings under variants a different machine could bring:

- OpenBLAS's kernels for other CPUs (``OPENBLAS_CORETYPE=Haswell``, ``=Sandybridge``; the native
  one here is AVX-512);
- numpy's own SIMD loops without AVX-512, and without AVX2 either (``NPY_DISABLE_CPU_FEATURES``),
  alone and combined with the matching OpenBLAS kernel (a typical AVX2 laptop, an old server);
- one and two BLAS threads;
- the initial joint position moved by ±1e-12 rad (a chaotic closed loop shows itself here first).

Each variant is its own process (both libraries read their environment when they load). Writes
``tests/regression/tolerances.json``: per case, controller and figure, the largest deviation of any
variant from the default run, and the tolerance the regression test applies,

    tolerance = max(FACTOR × spread, FLOOR_REL × |reference|, FLOOR_ABS)

(counts such as ``steps`` or ``solver_failures`` get no floor: they must match exactly unless a
variant moved them). A figure whose relative spread exceeds ``MAX_REL_SPREAD`` guards nothing and is
listed under ``excluded`` instead: the test skips it. Re-run after regenerating the references:

    python experiments/regression_spread.py [--jobs 2] [--dry-run]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.regression.cases import CASES, REFERENCE_CASES  # noqa: E402
from tests.regression.test_tracking_regression import FIGURES, TOLERANCE_FILE  # noqa: E402

FACTOR = 10.0
FLOOR_REL = 1e-8
FLOOR_ABS = 1e-12
MAX_REL_SPREAD = 1e-7  # 10 x that is a 1e-6 relative tolerance: still far below any real change
COUNTS = {"steps", "solver_failures", "velocity_fault", "saturated_steps"}

NO_AVX512 = "X86_V4"
NO_AVX2 = "X86_V3 X86_V4"
VARIANTS = {  # name -> (environment changes, initial-position offset of joint 1)
    "default": ({}, 0.0),
    "openblas Haswell": ({"OPENBLAS_CORETYPE": "Haswell"}, 0.0),
    "openblas Sandybridge": ({"OPENBLAS_CORETYPE": "Sandybridge"}, 0.0),
    "numpy without AVX-512": ({"NPY_DISABLE_CPU_FEATURES": NO_AVX512}, 0.0),
    "AVX2 machine": ({"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": NO_AVX512}, 0.0),
    "AVX machine": ({"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": NO_AVX2}, 0.0),
    "1 BLAS thread": ({"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}, 0.0),
    "2 BLAS threads": ({"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}, 0.0),
    "q0 + 1e-12": ({}, 1e-12),
    "q0 - 1e-12": ({}, -1e-12),
}
CHILD = """
import json, sys
sys.path.insert(0, sys.argv[3])
from tests.regression.cases import perturbed_metrics
print(json.dumps(perturbed_metrics(sys.argv[1], float(sys.argv[2])), default=float))
"""


def run_variant(case: str, env_changes: dict, offset: float) -> dict:
    env = {**os.environ, **env_changes}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, case, repr(offset), str(ROOT)],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if out.returncode != 0:
        raise SystemExit(f"{case} under {env_changes or 'default'} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def tolerance(figure: str, reference: float, spread: float) -> float:
    floor = 0.0 if figure in COUNTS else max(FLOOR_REL * abs(reference), FLOOR_ABS)
    return max(FACTOR * spread, floor)


def commit() -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    return out.stdout.strip() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--dry-run", action="store_true", help="print the table, do not write the file")
    args = parser.parse_args()
    jobs = [(case, name) for case in REFERENCE_CASES for name in VARIANTS]
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = {job: pool.submit(run_variant, job[0], *VARIANTS[job[1]]) for job in jobs}
        results = {job: f.result() for job, f in futures.items()}
    tolerances, excluded = {}, {}
    print(f"{'case':14s} {'controller':16s} {'figure':34s} {'reference':>12s} {'spread':>10s} {'rel.':>9s}  worst")
    for case in REFERENCE_CASES:
        for controller in CASES[case][2]:
            for figure in FIGURES:
                base = results[(case, "default")][controller][figure]
                deviations = {
                    name: abs(results[(case, name)][controller][figure] - base)
                    for name in VARIANTS
                    if name != "default"
                }
                worst = max(deviations, key=deviations.get)
                spread = deviations[worst]
                rel = spread / abs(base) if base else (0.0 if spread == 0 else float("inf"))
                entry = {"reference": base, "spread": spread, "worst_variant": worst if spread else None}
                label = worst if spread else "-"
                print(f"{case:14s} {controller:16s} {figure:34s} {base:12.6g} {spread:10.2g} {rel:9.2g}  {label}")
                if rel > MAX_REL_SPREAD:
                    excluded.setdefault(case, {}).setdefault(controller, {})[figure] = entry
                    continue
                entry["tolerance"] = tolerance(figure, base, spread)
                tolerances.setdefault(case, {}).setdefault(controller, {})[figure] = entry
    document = {
        "what": "regression tolerances from the measured spread of each reference figure",
        "command": "python experiments/regression_spread.py",
        "date": dt.date.today().isoformat(),
        "commit": commit(),
        "rule": f"tolerance = max({FACTOR:g} x spread, {FLOOR_REL:g} x |reference|, {FLOOR_ABS:g}); "
        f"counts: {FACTOR:g} x spread; figures with relative spread > {MAX_REL_SPREAD:g} are excluded",
        "variants": {name: {"environment": env, "initial_q_offset_rad": off} for name, (env, off) in VARIANTS.items()},
        "tolerances": tolerances,
        "excluded": excluded,
    }
    if args.dry_run:
        return
    TOLERANCE_FILE.write_text(json.dumps(document, indent=2, sort_keys=False) + "\n")
    print(f"wrote {TOLERANCE_FILE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
