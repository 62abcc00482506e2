"""The riccati solver: a Riccati interior point for the stage-wise QP (``hmpc_cli.qp.stage.StageQp``).

The solver is a primal-dual interior-point method (Mehrotra's predictor-corrector): the bounds
get slacks and multipliers, and each iteration's Newton system is, after eliminating those, an
equality-constrained LQ problem whose Hessian only gains diagonal terms (λ/s). That problem is solved
by one backward Riccati recursion (a Cholesky factorisation of an nu×nu matrix per stage), whose
factors serve the predictor and the corrector alike; time is linear in N (the dense forms cost N³).
Where the corrector's right-hand side is below 1e-3 of the stopping tolerance (every bound far from
binding: most closed-loop ticks) it is skipped and the predictor's step taken at full length; a warm
start's multipliers are floored at 1e-20, so that those of far bounds never sink into the denormals.
States that are the previous input (``StageQp.nw``, the torque-rate term's) are carried in closed
form, so the recursion's matrices are those of the other states. The primal (slacks) and dual
(multipliers) step lengths are taken apart: one common step would be held at 99.5 % by the
multipliers of bounds far from binding, which the affine step sends towards zero.
The dynamics' multipliers never appear: the costates of each iterate are the backward recursion
π_N = ∇ₓℓ_N, π_k = ∇ₓℓ_k + A_kᵀ π_{k+1} of the Lagrangian's state gradient, so the only dual
residual is the input gradient R u + S x + r + Bᵀπ − λₗ + λᵤ.

Stopping: the input gradient and the bounds' primal residual below ``tolerance`` relative to the
problem's gradients and bounds, and the duality gap below it relative to the objective. Anything
else after ``max_iter`` iterations (an infeasible box, say: the slacks cannot close), a Hessian that
is not positive definite or non-finite numbers is a failure, and then the iterate is not handed out.
The kernels (``hmpc_cli.qp.riccati_kernels``) are compiled by numba with ``cache=True``: ~40 s the first
time on a 2-core machine, then loaded from the cache in ~2 s; ``warm_up`` compiles them before any
timed step. One thread, no fast-math: the kernels' own loops run in the order written; the stage
products are BLAS calls (twice as fast at these sizes), so the last bits follow the BLAS kernel, as
the dense solvers' do. Measurements and design: docs/measurements/2026-12-16-riccati.md.
"""

from __future__ import annotations

import numpy as np

from hmpc_cli.errors import SolverError
from hmpc_cli.qp.data import QpResult
from hmpc_cli.qp.registry import require
from hmpc_cli.qp.riccati_kernels import (
    INFEASIBLE_BOX,
    MAX_ITER,
    NON_FINITE,
    NOT_CONVEX,
    SOLVED,
    njit,
)
from hmpc_cli.qp.stage import StageQp

if njit is not None:
    from hmpc_cli.qp.riccati_kernels import shift_warm_start, solve_stagewise

STATUS = {
    SOLVED: "Solved",
    MAX_ITER: "MaxIterations",
    NOT_CONVEX: "NotPositiveDefinite",
    INFEASIBLE_BOX: "PrimalInfeasible",
    NON_FINITE: "NumericalError",
}


def available() -> bool:
    return njit is not None


class RiccatiSolver:
    """Solves a ``StageQp``'s current values. Warm start (default): the last solution's inputs and
    its bounds' multipliers moved on by a stage (the states those inputs give, the slacks they
    leave); closed loop on configs/ci/payload_short.yaml at N = 10 that takes 1.37 iterations a tick
    on average against 5.1 from the cold start (inputs zero, multipliers one), and many ticks none
    (the shifted solution already meets the tolerance). A warm start that does
    not converge is retried cold in the same call, so it costs time, never a failed tick."""

    WARM_ITERATIONS = 20  # a warm start still short of the optimum after these is given up (closed loop: ≤ 11)

    def __init__(self, data: StageQp, tolerance: float = 1e-9, max_iter: int = 50, warm_start: bool = True) -> None:
        if njit is None:
            from hmpc_cli.errors import SolverError

            raise SolverError("solver 'riccati' needs numba: pip install numba")
        warm_up()  # the kernels compiled or loaded once per process, one process at a time
        if not (0 < tolerance < 1):
            raise ValueError("riccati tolerance must be in (0, 1)")
        self.data = data
        self.tolerance = float(tolerance)
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self.u_start = np.zeros((data.N, data.nu))
        self.nz = (data.N + 1) * data.nx + data.N * data.nu
        self.lam = np.zeros((2, self.nz))  # the bounds' multipliers (kernel layout), 0: none to start from
        self.x = np.zeros((data.N, data.nx))
        self.u = np.zeros((data.N, data.nu))
        self._warm = False  # whether u_start and lam hold the last solution, moved on

    def solve(self) -> tuple[str, bool, int]:
        """(status, solved, iterations); the solution in ``self.x`` (x_1..x_N) and ``self.u``."""
        d = self.data
        if not self.warm_start:  # the kernel leaves the last solution's multipliers in lam
            self.lam[:] = 0.0
        warm = self._warm
        cap = min(self.max_iter, self.WARM_ITERATIONS) if warm else self.max_iter
        status, iterations = solve_stagewise(*d.arrays, self.u_start, self.lam, self.tolerance, cap, self.x, self.u)
        if status != SOLVED and warm:  # a warm start that led nowhere: once more from the cold start
            self.u_start[:] = 0.0
            self.lam[:] = 0.0
            status, more = solve_stagewise(
                *d.arrays, self.u_start, self.lam, self.tolerance, self.max_iter, self.x, self.u
            )
            iterations += more
        solved = status == SOLVED
        if self.warm_start and solved:
            shift_warm_start(self.u, self.u_start, self.lam, d.nx)
        elif not solved:
            self.u_start[:] = 0.0
            self.lam[:] = 0.0
        self._warm = self.warm_start and solved
        return STATUS[status], solved, int(iterations)


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) on a two-stage problem, so that no
    timed step pays for it: the solver's, the data check's and the recentring's (``kernels.warm_up``:
    once per process, one process at a time)."""
    if njit is None:
        return
    from hmpc_cli import kernels
    from hmpc_cli.qp import riccati_kernels

    kernels.warm_up(riccati_kernels, _solve_tiny)


def _solve_tiny() -> None:
    qp = StageQp(2, 2, 1)
    qp.A[:] = np.eye(2)
    qp.B[:, 1, 0] = 1.0
    qp.Q[:] = np.eye(2)
    qp.R[:] = 1.0
    qp.lu[:], qp.uu[:] = -1.0, 1.0
    qp.x0[:] = [1.0, 0.0]
    qp.finite()
    qp.recentre(np.zeros((3, 2)), np.zeros((2, 1)))
    RiccatiSolver(qp).solve()


class Adapter:
    """``RiccatiSolver`` behind ``QpSolver``; x = [x_1..x_N, u_0..u_{N−1}]."""

    SETTINGS = ("max_iter", "warm_start")

    def __init__(self, data: StageQp, settings: dict) -> None:
        require("numba")
        warm_up()  # compiled (or loaded from the cache) now, not in the first timed step
        self.solver = RiccatiSolver(data, **settings)

    @staticmethod
    def tolerance_settings(tolerance: float) -> dict[str, float]:
        return {"tolerance": tolerance}

    @classmethod
    def check_settings(cls, settings: dict) -> None:
        unknown = set(settings) - set(cls.SETTINGS)
        if unknown:
            raise SolverError(
                f"riccati has no setting {', '.join(sorted(unknown))} (it takes: {', '.join(cls.SETTINGS)})"
            )
        max_iter = settings.get("max_iter", 1)
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise SolverError(f"riccati rejects these settings: max_iter must be a positive integer (got {max_iter!r})")
        if not isinstance(settings.get("warm_start", True), bool):
            raise SolverError("riccati rejects these settings: warm_start must be true or false")

    def solve(self) -> QpResult:
        status, solved, iterations = self.solver.solve()
        x = np.concatenate([self.solver.x.reshape(-1), self.solver.u.reshape(-1)]) if solved else None
        return QpResult(x, status, solved, iterations, 0.0)
