"""hmpc: real-time MPC and hierarchical task control of industrial manipulators."""

import os
import sys

# One BLAS thread: the control loop's matrices are small (≤ a few hundred rows), where OpenBLAS's
# threads cost more than they save, and a second busy process (a parallel sweep, CI) turns them into
# millisecond stalls (figures: docs/measurements/2026-12-17-structure.md).
# Set before numpy is imported; an explicit setting in the environment wins.
_EXPLICIT = any(_var in os.environ for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
if "numpy" in sys.modules and not _EXPLICIT:
    # numpy came first (a notebook, a script): its BLAS already started a thread per core, which the
    # variables above no longer reach; limit it at run time (measured: a multi-threaded BLAS under
    # load took 16 ms for the 0.15 ms calibration work, docs/measurements/2026-12-17-calibration.md)
    try:
        from threadpoolctl import threadpool_limits

        _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        pass

__version__ = "0.1.0"
