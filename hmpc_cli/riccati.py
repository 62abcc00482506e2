"""A stage-wise QP (the MPCs' optimal control problem) and its Riccati interior-point solver.

The problem (``StageQp``), over the inputs u_0..u_{N−1} and the states x_1..x_N from a given x_0:

    minimise  Σ_{k<N} ½ u_kᵀ R_k u_k + u_kᵀ S_k x_k + r_kᵀ u_k + ½ x_kᵀ Q_k x_k + q_kᵀ x_k
              + ½ x_Nᵀ Q_N x_N + q_Nᵀ x_N
    subject to  x_{k+1} = A_k x_k + B_k u_k + b_k,   lu_k ≤ u_k ≤ uu_k,   lx_k ≤ x_k ≤ ux_k  (k ≥ 1),

every bound a box (one-sided or absent where it is ±``INFINITY``). Its data are per-stage arrays
that a controller writes in place each tick, as it does ``QpData``'s.

The solver is a primal-dual interior-point method (Mehrotra's predictor-corrector): the bounds
get slacks and multipliers, and each iteration's Newton system is, after eliminating those, an
equality-constrained LQ problem whose Hessian only gains diagonal terms (λ/s). That problem is solved
by one backward Riccati recursion (a Cholesky factorisation of an nu×nu matrix per stage), whose
factors serve the predictor and the corrector alike; time is linear in N (the dense forms cost N³).
The dynamics' multipliers never appear: the costates of each iterate are the backward recursion
π_N = ∇ₓℓ_N, π_k = ∇ₓℓ_k + A_kᵀ π_{k+1} of the Lagrangian's state gradient, so the only dual
residual is the input gradient R u + S x + r + Bᵀπ − λₗ + λᵤ.

Stopping: the input gradient and the bounds' primal residual below ``tolerance`` relative to the
problem's gradients and bounds, and the duality gap below it relative to the objective. Anything
else after ``max_iter`` iterations (an infeasible box, say: the slacks cannot close), a Hessian that
is not positive definite or non-finite numbers is a failure, and then the iterate is not handed out.
The kernels (``hmpc_cli.riccati_kernels``) are compiled by numba with ``cache=True``: ~40 s the first
time on a 2-core machine, then loaded from the cache in ~2 s; ``warm_up`` compiles them before any
timed step. One thread, no fast-math: the kernels' own loops run in the order written; the stage
products are BLAS calls (twice as fast at these sizes), so the last bits follow the BLAS kernel, as
the dense solvers' do. Measurements and design: docs/measurements/2026-12-16-riccati.md.
"""

from __future__ import annotations

import math

import numpy as np

from hmpc_cli.riccati_kernels import (
    INFEASIBLE_BOX,
    INFINITY,
    MAX_ITER,
    NON_FINITE,
    NOT_CONVEX,
    SOLVED,
    njit,
)

if njit is not None:
    from hmpc_cli.riccati_kernels import recentre_stagewise, solve_stagewise

STATUS = {
    SOLVED: "Solved",
    MAX_ITER: "MaxIterations",
    NOT_CONVEX: "NotPositiveDefinite",
    INFEASIBLE_BOX: "PrimalInfeasible",
    NON_FINITE: "NumericalError",
}


class StageQp:
    """The stage-wise QP's data (see the module docstring), zero costs and no bounds to start with."""

    def __init__(self, N: int, nx: int, nu: int) -> None:
        if N < 1 or nx < 1 or nu < 1:
            raise ValueError("a stage-wise QP needs N, nx, nu ≥ 1")
        self.N, self.nx, self.nu = N, nx, nu
        self.A = np.zeros((N, nx, nx))
        self.B = np.zeros((N, nx, nu))
        self.b = np.zeros((N, nx))
        self.Q = np.zeros((N + 1, nx, nx))  # Q_0 and q_0 only add a constant: never read
        self.S = np.zeros((N, nu, nx))
        self.R = np.zeros((N, nu, nu))
        self.q = np.zeros((N + 1, nx))
        self.r = np.zeros((N, nu))
        self.x0 = np.zeros(nx)
        self.lx = np.full((N + 1, nx), -INFINITY)  # row 0: x_0 is given, its bounds are not read
        self.ux = np.full((N + 1, nx), INFINITY)
        self.lu = np.full((N, nu), -INFINITY)
        self.uu = np.full((N, nu), INFINITY)
        self.shift = None  # as QpData's: stage-wise data carry no constraint map (no active set)

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        return (self.A, self.B, self.b, self.Q, self.S, self.R, self.q, self.r, self.x0, self.lx, self.ux, self.lu,
                self.uu)  # fmt: skip

    def finite(self) -> bool:
        """Whether every value is finite (the bounds' ±INFINITY are finite)."""
        return all(math.isfinite(float(a.sum())) for a in self.arrays)

    @property
    def n(self) -> int:
        """The number of unknowns: [x_1..x_N, u_0..u_{N−1}], the order of a solution's ``x``."""
        return self.N * (self.nx + self.nu)

    def recentre(self, x_bar: np.ndarray, u_bar: np.ndarray) -> None:
        """Rewrite the problem, in place, in the deviations δx = x − x̄, δu = u − ū from a reference
        trajectory (x_bar: N+1 × nx, its row 0 the centre of x_0; u_bar: N × nu): the same minimiser,
        shifted, the cost's constant dropped. An MPC's QP in deviations from its nominal has gradients
        and bounds of the size of the correction, not of the trajectory, so that a relative
        tolerance means what it says (in absolute terms the cost's constant alone is ~1e9)."""
        if njit is None:  # pragma: no cover - numba is a core dependency
            raise ImportError("StageQp.recentre needs numba")
        recentre_stagewise(*self.arrays, np.ascontiguousarray(x_bar, float), np.ascontiguousarray(u_bar, float))

    def rollout(self, u: np.ndarray) -> np.ndarray:
        """The states x_1..x_N that the inputs ``u`` (N × nu) give from x_0."""
        x = np.empty((self.N, self.nx))
        prev = self.x0
        for k in range(self.N):
            prev = x[k] = self.A[k] @ prev + self.B[k] @ u[k] + self.b[k]
        return x

    def objective(self, x: np.ndarray, u: np.ndarray) -> float:
        """The cost of states x_1..x_N (N × nx) and inputs u (N × nu)."""
        xs = np.vstack([self.x0, x])
        total = 0.0
        for k in range(self.N):
            total += 0.5 * u[k] @ self.R[k] @ u[k] + u[k] @ self.S[k] @ xs[k] + self.r[k] @ u[k]
            if k > 0:
                total += 0.5 * xs[k] @ self.Q[k] @ xs[k] + self.q[k] @ xs[k]
        return float(total + 0.5 * xs[-1] @ self.Q[-1] @ xs[-1] + self.q[-1] @ xs[-1])

    def dense(self):
        """The same problem as a ``QpData`` over z = [x_1..x_N, u_0..u_{N−1}] (dynamics as equality
        rows, bounds as bounds): what the general solvers (and the tests) take."""
        from scipy import sparse

        from hmpc_cli.qp import QpData

        N, nx, nu = self.N, self.nx, self.nu
        X, U = N * nx, N * nu
        H = np.zeros((X + U, X + U))
        g = np.zeros(X + U)
        C = np.zeros((X, X + U))
        rhs = np.zeros(X)
        for k in range(N):
            xs, us = slice(k * nx, (k + 1) * nx), slice(X + k * nu, X + (k + 1) * nu)
            H[us, us] = self.R[k]
            g[us] = self.r[k]
            H[xs, xs] = self.Q[k + 1]
            g[xs] = self.q[k + 1]
            C[xs, xs] = np.eye(nx)
            C[xs, us] = -self.B[k]
            rhs[xs] = self.b[k]
            if k == 0:
                g[us] += self.S[0] @ self.x0
                rhs[xs] += self.A[0] @ self.x0
            else:
                prev = slice((k - 1) * nx, k * nx)
                H[us, prev] = self.S[k]
                H[prev, us] = self.S[k].T
                C[xs, prev] = -self.A[k]
        qp = QpData(sparse.csc_matrix(np.triu(np.ones_like(H))), sparse.csc_matrix(np.ones_like(C)))
        iu = np.triu_indices(X + U)
        qp.P_data[qp.positions("P", *iu)] = H[iu]
        qp.q[:] = g
        qp.C_dense[:] = C
        qp.l[:] = rhs
        qp.u[:] = rhs
        qp.lb[:X] = self.lx[1:].reshape(-1)
        qp.ub[:X] = self.ux[1:].reshape(-1)
        qp.lb[X:] = self.lu.reshape(-1)
        qp.ub[X:] = self.uu.reshape(-1)
        return qp


def available() -> bool:
    return njit is not None


class RiccatiSolver:
    """Solves a ``StageQp``'s current values. Warm start (default): the last solution's inputs and
    its bounds' multipliers moved on by a stage (the states those inputs give, the slacks they
    leave); closed loop on configs/ci/payload_short.yaml at N = 10 that takes 1.9 iterations a tick
    on average against 5.5 from the cold start (inputs zero, multipliers one). A warm start that does
    not converge is retried cold in the same call, so it costs time, never a failed tick."""

    WARM_ITERATIONS = 20  # a warm start still short of the optimum after these is given up (closed loop: ≤ 11)

    def __init__(self, data: StageQp, tolerance: float = 1e-9, max_iter: int = 50, warm_start: bool = True) -> None:
        if njit is None:
            from hmpc_cli.errors import SolverError

            raise SolverError("solver 'riccati' needs numba: pip install numba")
        if not (0 < tolerance < 1):
            raise ValueError("riccati tolerance must be in (0, 1)")
        self.data = data
        self.tolerance = float(tolerance)
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self.dual_warm_start = self.warm_start
        self.u_start = np.zeros((data.N, data.nu))
        self.nz = (data.N + 1) * data.nx + data.N * data.nu
        self.lam = np.zeros((2, self.nz))  # the bounds' multipliers (kernel layout), 0: none to start from
        self.x = np.zeros((data.N, data.nx))
        self.u = np.zeros((data.N, data.nu))

    def solve(self) -> tuple[str, bool, int]:
        """(status, solved, iterations); the solution in ``self.x`` (x_1..x_N) and ``self.u``."""
        d = self.data
        if not self.dual_warm_start:
            self.lam[:] = 0.0
        warm = bool(self.lam.any() or self.u_start.any())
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
            self.u_start[:-1] = self.u[1:]
            self.u_start[-1] = self.u[-1]
            X = (d.N + 1) * d.nx  # the multipliers moved on by a stage too
            for side in self.lam:
                xs, us = side[:X].reshape(d.N + 1, d.nx), side[X:].reshape(d.N, d.nu)
                xs[:-1] = xs[1:].copy()
                us[:-1] = us[1:].copy()
        elif not solved:
            self.u_start[:] = 0.0
            self.lam[:] = 0.0
        return STATUS[status], solved, int(iterations)


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) on a two-stage problem, so that no
    timed step pays for it."""
    if njit is None:
        return
    qp = StageQp(2, 2, 1)
    qp.A[:] = np.eye(2)
    qp.B[:, 1, 0] = 1.0
    qp.Q[:] = np.eye(2)
    qp.R[:] = 1.0
    qp.lu[:], qp.uu[:] = -1.0, 1.0
    qp.x0[:] = [1.0, 0.0]
    RiccatiSolver(qp).solve()
