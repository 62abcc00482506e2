"""A stage-wise QP (the MPCs' optimal control problem), the data the riccati solver takes.

The problem (``StageQp``), over the inputs u_0..u_{N−1} and the states x_1..x_N from a given x_0:

    minimise  Σ_{k<N} ½ u_kᵀ R_k u_k + u_kᵀ S_k x_k + r_kᵀ u_k + ½ x_kᵀ Q_k x_k + q_kᵀ x_k
              + ½ x_Nᵀ Q_N x_N + q_Nᵀ x_N
    subject to  x_{k+1} = A_k x_k + B_k u_k + b_k,   lu_k ≤ u_k ≤ uu_k,   lx_k ≤ x_k ≤ ux_k  (k ≥ 1),

every bound a box (one-sided or absent where it is ±``INFINITY``), Q_k and R_k symmetric.

The state may end in ``nw`` = nu states that are the previous input: x = [y; w] with

    y_{k+1} = A_k y_k + B_k u_k + b_k,   w_{k+1} = u_k + b_k (its w part),

so that a cost on the input's rate, (u_k − w_k)ᵀ W (u_k − w_k), is a stage cost. Then ``A`` and
``B`` hold the y rows and columns alone (ny = nx − nw of them), and the riccati solver's recursion
runs on y with a few nu-sized terms for w instead of on the whole state (``dense`` writes the
whole matrices for the other solvers). The data are per-stage arrays that a controller writes in
place each tick, as it does ``QpData``'s; ``dense`` gives the same problem as a ``QpData``.
"""

from __future__ import annotations

import math

import numpy as np

from hmpc_cli.qp.riccati_kernels import INFINITY, njit

if njit is not None:
    from hmpc_cli.qp.riccati_kernels import all_finite, recentre_stagewise


class StageQp:
    """The stage-wise QP's data (see the module docstring), zero costs and no bounds to start with."""

    def __init__(self, N: int, nx: int, nu: int, nw: int = 0) -> None:
        if N < 1 or nx < 1 or nu < 1:
            raise ValueError("a stage-wise QP needs N, nx, nu ≥ 1")
        if nw not in (0, nu) or nw >= nx:
            raise ValueError("nw (the states that are the previous input) must be 0 or nu, and below nx")
        self.N, self.nx, self.nu, self.nw = N, nx, nu, nw
        self.ny = ny = nx - nw
        self.A = np.zeros((N, ny, ny))  # the y-states' dynamics (all the states' when nw = 0)
        self.B = np.zeros((N, ny, nu))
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
        if njit is None:  # pragma: no cover - numba is a core dependency
            return all(math.isfinite(float(a.sum())) for a in self.arrays)
        return bool(all_finite(*self.arrays))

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
        ny, prev = self.ny, self.x0
        for k in range(self.N):
            x[k, :ny] = self.A[k] @ prev[:ny] + self.B[k] @ u[k] + self.b[k, :ny]
            if self.nw:
                x[k, ny:] = u[k] + self.b[k, ny:]
            prev = x[k]
        return x

    def whole_dynamics(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Stage k's A and B over the whole state (the w rows: w_{k+1} = u_k)."""
        ny = self.ny
        A = np.zeros((self.nx, self.nx))
        B = np.zeros((self.nx, self.nu))
        A[:ny, :ny] = self.A[k]
        B[:ny] = self.B[k]
        if self.nw:
            B[ny:] = np.eye(self.nw)
        return A, B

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

        from hmpc_cli.qp.data import QpData

        N, nx, nu = self.N, self.nx, self.nu
        X, U = N * nx, N * nu
        H = np.zeros((X + U, X + U))
        g = np.zeros(X + U)
        C = np.zeros((X, X + U))
        rhs = np.zeros(X)
        for k in range(N):
            A_k, B_k = self.whole_dynamics(k)
            xs, us = slice(k * nx, (k + 1) * nx), slice(X + k * nu, X + (k + 1) * nu)
            H[us, us] = self.R[k]
            g[us] = self.r[k]
            H[xs, xs] = self.Q[k + 1]
            g[xs] = self.q[k + 1]
            C[xs, xs] = np.eye(nx)
            C[xs, us] = -B_k
            rhs[xs] = self.b[k]
            if k == 0:
                g[us] += self.S[0] @ self.x0
                rhs[xs] += A_k @ self.x0
            else:
                prev = slice((k - 1) * nx, k * nx)
                H[us, prev] = self.S[k]
                H[prev, us] = self.S[k].T
                C[xs, prev] = -A_k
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
