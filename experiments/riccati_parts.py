"""What one riccati interior-point iteration costs, and its parts (issue 33): the dynamic MPC's QP of a
scenario (after ``--seconds`` of closed loop) solved by the kernel directly, with the iterations
forced to 0 (set-up, gradient and residual), 1 and 2, and the backward recursion (``_factor``) and
one LQ direction (``_direction``) timed alone on the same data. Medians of ``--repeat`` calls, with
the calibration row.

    python experiments/riccati_parts.py [SCENARIO] [--horizon 10,40,80] [--seconds 3] [--repeat 300]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _median_us(call, repeat: int) -> float:
    times = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        call()
        times[i] = time.perf_counter() - t0
    return float(np.median(times)) * 1e6


def _solver_after(scenario: Path, horizon: int, seconds: float, controller: str):
    """The riccati solver of ``controller`` after ``seconds`` of closed loop (its QP the last tick's)."""
    from hmpc_cli import runner
    from hmpc_cli.scenario import load_scenario

    built = {}
    original = runner.build_controller

    def keep(*args, **kwargs):
        built["controller"] = original(*args, **kwargs)
        return built["controller"]

    overrides = [
        f"simulation.duration_s={seconds:g}",
        f"controllers.{controller}.horizon={horizon}",
        f"controllers.{controller}.solver=riccati",
        f"controllers.{controller}.formulation=stagewise",
    ]
    runner.build_controller = keep
    try:
        runner.simulate(load_scenario(scenario, overrides), controller)
    finally:
        runner.build_controller = original
    return built["controller"].solver._impl.solver


def parts(solver, repeat: int) -> dict[str, float]:
    from hmpc_cli.qp import riccati_kernels as rk

    d = solver.data
    A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu = d.arrays

    def iterations(count: int):
        def call():
            rk.solve_stagewise(
                *d.arrays, solver.u_start.copy(), solver.lam.copy(), 1e-30, count, solver.x.copy(), solver.u.copy()
            )

        return call

    N, ny, nu = B.shape
    nx = Q.shape[1]
    nw = nx - ny
    Pyy, Pyw, Pww = np.zeros((N + 1, ny, ny)), np.zeros((N + 1, ny, nw)), np.zeros((N + 1, nw, nw))
    K, L = np.zeros((N, nu, nx)), np.zeros((N, nu, nu))
    work = [np.zeros(s) for s in ((nu, ny), (nu, nw), (nu, nu), (nu, ny), (nu, nx), (nx, nx), (ny, ny))]
    Y, Z, Rb, Sby, G, T, X = work
    Dx, Du = np.full((N + 1, nx), 1e-3), np.full((N, nu), 1e-3)

    def factor():
        rk._factor(A, B, Q, S, R, Dx, Du, Pyy, Pyw, Pww, K, L, Y, Z, Rb, Sby, G, T, X)

    rng = np.random.default_rng(0)
    gx, gu = rng.normal(size=(N + 1, nx)), rng.normal(size=(N, nu))
    vectors = [np.zeros(s) for s in ((N, nx), (N + 1, nx), (N, nu), (nx,), (nx,), (nu,), (nx,))]

    def direction():
        rk._direction(A, B, Pyy, Pyw, Pww, K, L, gx, gu, *vectors)

    for call in (iterations(0), iterations(1), factor, direction):
        call()  # compiled or loaded from the cache out of the timing
    out = {f"iterations={k}": _median_us(iterations(k), repeat) for k in (0, 1, 2)}
    out["_factor"] = _median_us(factor, repeat)
    out["_direction"] = _median_us(direction, repeat)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "configs" / "payload.yaml"))
    parser.add_argument("--controller", default="dynamic_mpc")
    parser.add_argument("--horizon", default="10,40,80")
    parser.add_argument("--seconds", type=float, default=3.0, help="closed loop before the QP is taken")
    parser.add_argument("--repeat", type=int, default=300)
    args = parser.parse_args()

    from hmpc_cli import calibration

    print(f"calibration row {calibration.measure()['median_ms']:.3f} ms (medians in µs)")
    for horizon in (int(h) for h in args.horizon.split(",")):
        solver = _solver_after(Path(args.scenario), horizon, args.seconds, args.controller)
        row = parts(solver, args.repeat)
        print(f"N = {horizon:3d}: " + ", ".join(f"{k} {v:.1f}" for k, v in row.items()))
    print(f"calibration row {calibration.measure()['median_ms']:.3f} ms at the end")


if __name__ == "__main__":
    main()
