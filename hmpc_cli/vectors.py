"""Per-tick checks on small 1-D vectors without numpy's reduction wrappers: ``isfinite(v).all()``,
``abs(a - b).max()`` and ``v.any()`` cost 1.4-2.3 µs of Python a call on a joint vector, a BLAS dot
product or a Python max over the list 0.6-1.2 µs (issue 33: a handful a tick, in every MPC)."""

from __future__ import annotations

import math

import numpy as np


def finite(v: np.ndarray) -> bool:
    """Whether every entry of the 1-D ``v`` is finite (an entry past ~1e154 counts as non-finite too:
    its square overflows; no controller's state or plan gets there without having blown up)."""
    return math.isfinite(v.dot(v))


def max_abs_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| over the entries of two 1-D vectors (exact: the same number as numpy's)."""
    return max(map(abs, (a - b).tolist()))
