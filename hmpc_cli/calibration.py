"""Fixed pieces of work, timed: how fast (and how jittery) the machine is right now.

Step times measured on different machines or days compare only through them; ``hmpc bench`` opens and
closes its table with them, and every run records them in ``meta.json``.

- ``measure``: one 120×120 Cholesky factorisation and a product (BLAS-bound, ~0.12 ms on a quiet
  machine: the reference row every scaled figure of the project is quoted against).
- ``measure_mix``: the control step's own mix, a tick's worth of what the controllers call: small
  numpy products and solves, Pinocchio's RNEA, ABA and frame Jacobian on the RS007N, and a handful of
  Python calls. A machine whose BLAS is fast but whose interpreter or caches are slow (or shared)
  moves this row and not the first (issue 33).
"""

from __future__ import annotations

import time

import numpy as np

REFERENCE_MS = 0.12  # the calibration row of the machine every scaled figure is quoted for


def scale_factor(calibration_median_ms: float | None) -> float | None:
    """What a step time measured here is multiplied by to quote it for the reference machine (whose
    ``measure`` row reads ``REFERENCE_MS``); None without a calibration."""
    if calibration_median_ms is None or not calibration_median_ms > 0:
        return None
    return REFERENCE_MS / calibration_median_ms


def _summary(times: np.ndarray) -> dict[str, float]:
    ms = times * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "wall_s": float(times.sum()),
    }


def measure(steps: int = 5000) -> dict[str, float]:
    """A 120×120 Cholesky factorisation and a product, timed ``steps`` times: median, p90, p99 and max
    in ms, and the seconds it took. Its p99 / median is the machine's own jitter, which no controller
    change removes."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(120, 120))
    H = A @ A.T + np.eye(120)
    times = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        np.linalg.cholesky(H) @ A
        times[k] = time.perf_counter() - t0
    return _summary(times)


def _step_mix():
    """The work of one mixed sample, set up once: a closure doing it."""
    import pinocchio as pin

    from hmpc_cli.robots.catalog import builtin_urdf_path

    model = pin.buildModelFromUrdf(str(builtin_urdf_path("rs007n")))
    data = model.createData()
    frame = model.nframes - 1
    rng = np.random.default_rng(1)
    q, v, a = (rng.normal(size=model.nv) for _ in range(3))
    J6 = rng.normal(size=(6, 6))
    M12 = rng.normal(size=(12, 12)) + 12 * np.eye(12)
    b12 = rng.normal(size=12)
    blocks = rng.normal(size=(10, 6, 6))

    def scale(x: np.ndarray, s: float) -> np.ndarray:
        return x * s

    def sample() -> None:
        tau = pin.rnea(model, data, q, v, a)
        pin.aba(model, data, q, v, tau)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        x = np.linalg.solve(M12, b12)
        y = J @ v
        for block in blocks:  # a horizon's worth of small products, each a Python call
            y = scale(block @ y, 0.5) + J6 @ x[:6]

    return sample


def measure_mix(steps: int = 2000) -> dict[str, float]:
    """The step's own mix (module docstring), timed ``steps`` times: median, p90, p99, max in ms and
    the seconds it took."""
    sample = _step_mix()
    for _ in range(20):  # first calls: caches and lazy set-up out of the timing
        sample()
    times = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        sample()
        times[k] = time.perf_counter() - t0
    return _summary(times)
