"""The machine's calibration and the one BLAS thread it (and every control step) is timed with."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize("numpy_first", [False, True])
def test_blas_runs_one_thread_whichever_is_imported_first(numpy_first):
    """hmpc sets one BLAS thread before numpy starts; where numpy came first (a notebook) it limits
    the running BLAS instead (a multi-threaded one under load read 16 ms for the 0.15 ms calibration)."""
    env = {
        k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    }
    imports = "import numpy, hmpc_cli" if numpy_first else "import hmpc_cli, numpy"
    code = (
        f"{imports}\nfrom threadpoolctl import threadpool_info\nimport json\n"
        "print(json.dumps([i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas']))"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    threads = json.loads(out.stdout.strip().splitlines()[-1])
    assert threads and all(t == 1 for t in threads), threads
