"""hmpc: real-time MPC and hierarchical task control of industrial manipulators."""

import os

# One BLAS thread: the control loop's matrices are small (≤ a few hundred rows), where OpenBLAS's
# threads cost more than they save, and a second busy process (a parallel sweep, CI) turns them into
# millisecond stalls (figures: docs/measurements/2026-12-17-structure.md).
# Set before numpy is imported; an explicit setting in the environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
