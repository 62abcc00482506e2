"""The references hold on other machines (issue 12): every reference case re-simulated in a fresh
process with numpy's baseline SIMD loops (every dispatched target this CPU has switched off: on this
AVX-512 machine, no AVX2 and no AVX-512), one BLAS thread and the initial joint position moved by
1e-12 rad must stay within the measured tolerances. A controller whose figures depend on
the last bits of the arithmetic (as the ringing dynamic MPC of issue 11 did: 8 % under a 1e-13
perturbation) fails here on any machine, not only on another CPU.

OpenBLAS's kernel (``OPENBLAS_CORETYPE``) is deliberately left alone: on some processors the
machines this suite runs on set it to work around wrong results of older OpenBLAS builds, so tests
and CI must not change it. ``experiments/regression_spread.py`` covers the other kernels (Haswell,
Sandybridge) when the tolerances are measured."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import REPO
from tests.regression.cases import REFERENCE_CASES
from tests.regression.test_tracking_regression import violations


def numpy_baseline() -> dict[str, str]:
    """The environment that makes numpy use its baseline loops on this CPU (nothing where it
    dispatches to no extra target, or where its private feature tables are not there)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:
        return {}
    found = [feature for feature in __cpu_dispatch__ if __cpu_features__.get(feature)]
    return {"NPY_DISABLE_CPU_FEATURES": " ".join(found)} if found else {}


ENVIRONMENT = {**numpy_baseline(), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
OFFSET_RAD = 1e-12
CHILD = """
import json, sys
from tests.regression.cases import perturbed_metrics
print(json.dumps(perturbed_metrics(sys.argv[1], float(sys.argv[2])), default=float))
"""


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(REFERENCE_CASES))
def test_the_references_hold_on_another_arithmetic(case):
    out = subprocess.run(
        [sys.executable, "-c", CHILD, case, repr(OFFSET_RAD)],
        env={**os.environ, **ENVIRONMENT},
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    measured = json.loads(out.stdout.strip().splitlines()[-1])
    problems = violations(case, measured)
    assert not problems, f"under {ENVIRONMENT} and q0 + {OFFSET_RAD:g} rad:\n" + "\n".join(problems)
