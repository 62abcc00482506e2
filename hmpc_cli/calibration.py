"""One fixed piece of work, timed: how fast (and how jittery) the machine is right now.

Step times measured on different machines or days compare only through it; ``hmpc bench`` opens and
closes its table with it, and every run records it in ``meta.json``."""

from __future__ import annotations

import time

import numpy as np


def measure(steps: int = 5000) -> dict[str, float]:
    """A 120×120 Cholesky factorisation and a product (~0.12 ms on a quiet machine), timed ``steps``
    times: median, p90, p99 and max in ms, and the seconds it took. Its p99 / median is the machine's
    own jitter, which no controller change removes."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(120, 120))
    H = A @ A.T + np.eye(120)
    times = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        np.linalg.cholesky(H) @ A
        times[k] = time.perf_counter() - t0
    ms = times * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "wall_s": float(times.sum()),
    }
