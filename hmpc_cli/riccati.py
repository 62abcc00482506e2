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

Stopping: the input gradient, the bounds' primal residual and the complementarity gap all below
``tolerance`` relative to the problem's scale (``_converged``). Anything else after ``max_iter``
iterations (an infeasible box, say: the slacks cannot close) is a failure, and then its iterate is
not handed out. The kernels are compiled with numba (``cache=True``: a few seconds the first time
on a machine, then loaded from the cache; ``warm_up`` compiles them before any timed step), one
thread, and without fast-math, so that the floating-point operations happen in the order written
on every CPU.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a core dependency; without it the solver is unavailable, and says so
    from numba import njit
except ImportError:  # pragma: no cover - exercised only on an incomplete install
    njit = None

INFINITY = 1e9  # as hmpc_cli.qp: a bound at or beyond it is no bound

SOLVED, MAX_ITER, NOT_CONVEX, INFEASIBLE_BOX, NON_FINITE = 0, 1, 2, 3, 4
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


if njit is not None:

    @njit(cache=True, error_model="numpy")
    def _a_v(A, v, out):
        for i in range(A.shape[0]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * v[k]
            out[i] = s

    @njit(cache=True, error_model="numpy")
    def _at_v(A, v, out):
        out[:] = 0.0
        for k in range(A.shape[0]):
            a = v[k]
            if a != 0.0:
                for i in range(A.shape[1]):
                    out[i] += A[k, i] * a

    @njit(cache=True, error_model="numpy")
    def _cholesky(M, L):
        """L Lᵀ = M (lower, in L); False if M is not numerically positive definite."""
        n = M.shape[0]
        L[:] = 0.0
        for j in range(n):
            s = M[j, j]
            for k in range(j):
                s -= L[j, k] * L[j, k]
            if not s > 1e-300:
                return False
            d = math.sqrt(s)
            L[j, j] = d
            for i in range(j + 1, n):
                s = M[i, j]
                for k in range(j):
                    s -= L[i, k] * L[j, k]
                L[i, j] = s / d
        return True

    @njit(cache=True, error_model="numpy")
    def _chol_solve(L, v):
        """v ← (L Lᵀ)⁻¹ v, in place."""
        n = L.shape[0]
        for i in range(n):
            s = v[i]
            for k in range(i):
                s -= L[i, k] * v[k]
            v[i] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = v[i]
            for k in range(i + 1, n):
                s -= L[k, i] * v[k]
            v[i] = s / L[i, i]

    @njit(cache=True, error_model="numpy")
    def _factor(A, B, Q, S, R, Dx, Du, P, K, L, col, Y, Rb, Sb, X, T):
        """The Riccati recursion's matrices for the Hessian with the barrier's diagonals Dx, Du:
        P_k (cost-to-go), K_k (feedback), L_k (Cholesky factor of the input Hessian). The products
        are BLAS calls into preallocated buffers (twice as fast as loops at these sizes, as
        measured: 8.6 against 20 µs a stage at nx = 18, nu = 6). False if an input Hessian is not
        positive definite."""
        N, nx, nu = B.shape[0], B.shape[1], B.shape[2]
        P[N] = Q[N]
        for i in range(nx):
            P[N, i, i] += Dx[N, i]
        for k in range(N - 1, -1, -1):
            Pn = P[k + 1]
            np.dot(B[k].T, Pn, Y)  # Bᵀ P
            np.dot(Y, B[k], Rb)  # R + Bᵀ P B + D
            Rb += R[k]
            for i in range(nu):
                Rb[i, i] += Du[k, i]
            np.dot(Y, A[k], Sb)  # S + Bᵀ P A
            Sb += S[k]
            if not _cholesky(Rb, L[k]):
                return False
            for j in range(nx):  # K = −Rb⁻¹ Sb, column by column
                for i in range(nu):
                    col[i] = -Sb[i, j]
                _chol_solve(L[k], col)
                for i in range(nu):
                    K[k, i, j] = col[i]
            if k > 0:
                Pk = P[k]
                np.dot(A[k].T, Pn, X)  # Q + Aᵀ P A + D + Sbᵀ K
                np.dot(X, A[k], Pk)
                np.dot(Sb.T, K[k], T)
                Pk += T
                Pk += Q[k]
                for i in range(nx):
                    Pk[i, i] += Dx[k, i]
                for i in range(nx):  # symmetric in exact arithmetic: kept so
                    for j in range(i + 1, nx):
                        v = 0.5 * (Pk[i, j] + Pk[j, i])
                        Pk[i, j] = v
                        Pk[j, i] = v
        return True

    @njit(cache=True, error_model="numpy")
    def _direction(A, B, P, K, L, gx, gu, d, dx, du, p, Pd, rb, tmp):
        """The LQ step for gradients gx, gu and dynamics defects d with the factors of ``_factor``:
        the backward pass of the affine terms, then the forward rollout from Δx_0 = 0."""
        N, nx, nu = B.shape[0], B.shape[1], B.shape[2]
        kff = du  # the feed-forward terms, overwritten by the forward pass
        p[:] = gx[N]
        for k in range(N - 1, -1, -1):
            _a_v(P[k + 1], d[k], Pd)
            for i in range(nx):
                Pd[i] += p[i]
            _at_v(B[k], Pd, rb)
            for i in range(nu):
                rb[i] += gu[k, i]
            for i in range(nu):
                kff[k, i] = -rb[i]
            _chol_solve(L[k], kff[k])
            if k > 0:
                _at_v(A[k], Pd, tmp)
                for i in range(nx):
                    s = gx[k, i] + tmp[i]
                    for m in range(nu):
                        s += K[k, m, i] * rb[m]
                    p[i] = s
        dx[0] = 0.0
        for k in range(N):
            _a_v(K[k], dx[k], rb)
            for i in range(nu):
                du[k, i] += rb[i]
            _a_v(A[k], dx[k], tmp)
            _a_v(B[k], du[k], dx[k + 1])
            for i in range(nx):
                dx[k + 1, i] += tmp[i] + d[k, i]

    @njit(cache=True, error_model="numpy")
    def _max_step(s, ds, lam, dlam, mask, alpha):
        for i in range(s.size):
            if mask[i]:
                if ds[i] < 0.0:
                    a = -s[i] / ds[i]
                    if a < alpha:
                        alpha = a
                if dlam[i] < 0.0:
                    a = -lam[i] / dlam[i]
                    if a < alpha:
                        alpha = a
        return alpha

    @njit(cache=True, error_model="numpy")
    def _solve(A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu, u_start, tol, max_iter, x_out, u_out):
        """The interior-point iterations; returns (status, iterations)."""
        N, nx, nu = B.shape[0], B.shape[1], B.shape[2]
        # the bounds present, flattened: states x_1..x_N then inputs (row 0 of the state arrays unused)
        nz = (N + 1) * nx + N * nu
        lo = np.empty(nz)
        hi = np.empty(nz)
        lo[: (N + 1) * nx] = lx.ravel()
        hi[: (N + 1) * nx] = ux.ravel()
        lo[(N + 1) * nx :] = lu.ravel()
        hi[(N + 1) * nx :] = uu.ravel()
        has_lo = np.zeros(nz, np.bool_)
        has_hi = np.zeros(nz, np.bool_)
        for i in range(nx, nz):
            has_lo[i] = lo[i] > -INFINITY
            has_hi[i] = hi[i] < INFINITY
            if has_lo[i] and has_hi[i] and lo[i] > hi[i]:
                return INFEASIBLE_BOX, 0
        m = 0
        for i in range(nz):
            m += has_lo[i] + has_hi[i]
        # the primal start: u_start pulled inside its box, and the states it gives (dynamics exact)
        z = np.zeros(nz)
        xs = z[: (N + 1) * nx].reshape(N + 1, nx)
        us = z[(N + 1) * nx :].reshape(N, nu)
        xs[0] = x0
        for k in range(N):
            for i in range(nu):
                j = (N + 1) * nx + k * nu + i
                v = u_start[k, i]
                if has_lo[j] and has_hi[j]:
                    margin = 0.01 * (hi[j] - lo[j])
                    v = min(max(v, lo[j] + margin), hi[j] - margin)
                elif has_lo[j]:
                    v = max(v, lo[j] + 1e-2 * max(1.0, abs(lo[j])))
                elif has_hi[j]:
                    v = min(v, hi[j] - 1e-2 * max(1.0, abs(hi[j])))
                us[k, i] = v
        tmp = np.empty(nx)
        for k in range(N):
            _a_v(A[k], xs[k], xs[k + 1])
            _a_v(B[k], us[k], tmp)
            for i in range(nx):
                xs[k + 1, i] += tmp[i] + b[k, i]
        # slacks and multipliers; where a bound is absent they stay 0 (slack 1) and count for nothing
        sl = np.ones(nz)
        su = np.ones(nz)
        ll = np.zeros(nz)
        lh = np.zeros(nz)
        scale_z = 1.0
        for i in range(nz):
            if has_lo[i]:
                scale_z = max(scale_z, abs(lo[i]))
            if has_hi[i]:
                scale_z = max(scale_z, abs(hi[i]))
        for i in range(nz):
            if has_lo[i]:
                width = hi[i] - lo[i] if has_hi[i] else max(1.0, abs(lo[i]))
                sl[i] = max(z[i] - lo[i], 1e-2 * width)
                ll[i] = 1.0
            if has_hi[i]:
                width = hi[i] - lo[i] if has_lo[i] else max(1.0, abs(hi[i]))
                su[i] = max(hi[i] - z[i], 1e-2 * width)
                lh[i] = 1.0
        # work arrays
        gx = np.zeros((N + 1, nx))
        gu = np.zeros((N, nu))
        gx_flat = gx.reshape(-1)
        gu_flat = gu.reshape(-1)
        rdu = np.zeros((N, nu))
        d = np.zeros((N, nx))
        P = np.zeros((N + 1, nx, nx))
        K = np.zeros((N, nu, nx))
        L = np.zeros((N, nu, nu))
        X = np.zeros((nx, nx))
        Y = np.zeros((nu, nx))
        Rb = np.zeros((nu, nu))
        Sb = np.zeros((nu, nx))
        T = np.zeros((nx, nx))
        col = np.zeros(nu)
        Dz = np.zeros(nz)
        Dx = Dz[: (N + 1) * nx].reshape(N + 1, nx)
        Du = Dz[(N + 1) * nx :].reshape(N, nu)
        gt = np.zeros(nz)
        gtx = gt[: (N + 1) * nx].reshape(N + 1, nx)
        gtu = gt[(N + 1) * nx :].reshape(N, nu)
        dz = np.zeros(nz)
        dzx = dz[: (N + 1) * nx].reshape(N + 1, nx)
        dzu = dz[(N + 1) * nx :].reshape(N, nu)
        dsl = np.zeros(nz)
        dsu = np.zeros(nz)
        dll = np.zeros(nz)
        dlh = np.zeros(nz)
        rpl = np.zeros(nz)
        rpu = np.zeros(nz)
        p = np.zeros(nx)
        Pd = np.zeros(nx)
        rb = np.zeros(nu)
        pi = np.zeros(nx)
        tmp_u = np.zeros(nu)
        it = 0
        while True:
            # the cost's gradient and the input-gradient residual (costates by the backward recursion)
            for k in range(1, N + 1):
                _a_v(Q[k], xs[k], gx[k])
                for i in range(nx):
                    gx[k, i] += q[k, i]
            for k in range(N):
                _a_v(R[k], us[k], gu[k])
                _a_v(S[k], xs[k], tmp_u)
                for i in range(nu):
                    gu[k, i] += tmp_u[i] + r[k, i]
                if k > 0:
                    _at_v(S[k], us[k], tmp)
                    for i in range(nx):
                        gx[k, i] += tmp[i]
            scale_g = 1.0
            for i in range(nx, (N + 1) * nx):
                scale_g = max(scale_g, abs(gx_flat[i]))
            for i in range(N * nu):
                scale_g = max(scale_g, abs(gu_flat[i]))
            for i in range(nx):
                pi[i] = gx[N, i] - ll[N * nx + i] + lh[N * nx + i]
            res_d = 0.0
            for k in range(N - 1, -1, -1):
                _at_v(B[k], pi, tmp_u)
                for i in range(nu):
                    j = (N + 1) * nx + k * nu + i
                    v = gu[k, i] + tmp_u[i] - ll[j] + lh[j]
                    rdu[k, i] = v
                    res_d = max(res_d, abs(v))
                if k > 0:
                    _at_v(A[k], pi, tmp)
                    for i in range(nx):
                        j = k * nx + i
                        pi[i] = gx[k, i] + tmp[i] - ll[j] + lh[j]
            res_p = 0.0
            gap = 0.0
            for i in range(nx, nz):
                if has_lo[i]:
                    rpl[i] = z[i] - lo[i] - sl[i]
                    res_p = max(res_p, abs(rpl[i]))
                    gap += sl[i] * ll[i]
                if has_hi[i]:
                    rpu[i] = hi[i] - z[i] - su[i]
                    res_p = max(res_p, abs(rpu[i]))
                    gap += su[i] * lh[i]
            for k in range(N):  # the dynamics' defects (zero up to rounding from the exact start)
                _a_v(A[k], xs[k], tmp)
                _a_v(B[k], us[k], d[k])
                for i in range(nx):
                    d[k, i] += tmp[i] + b[k, i] - xs[k + 1, i]
                    res_p = max(res_p, abs(d[k, i]))
            if not (math.isfinite(res_d) and math.isfinite(res_p) and math.isfinite(gap)):
                return NON_FINITE, it
            if res_d <= tol * scale_g and res_p <= tol * scale_z and gap <= tol * scale_g * scale_z:
                break
            if it >= max_iter:
                return MAX_ITER, it
            it += 1
            mu = gap / m if m > 0 else 0.0
            for i in range(nz):
                Dz[i] = 0.0
                if has_lo[i]:
                    Dz[i] += ll[i] / sl[i]
                if has_hi[i]:
                    Dz[i] += lh[i] / su[i]
            if not _factor(A, B, Q, S, R, Dx, Du, P, K, L, col, Y, Rb, Sb, X, T):
                return NOT_CONVEX, it
            sigma_mu = 0.0
            for corrector in range(2):
                # the LQ step's gradient: the cost's, with the barrier's terms (module docstring)
                for i in range(nz):
                    if i < nx:
                        v = 0.0
                    elif i < (N + 1) * nx:
                        v = gx_flat[i]
                    else:
                        v = gu_flat[i - (N + 1) * nx]
                    if has_lo[i]:
                        c = sigma_mu - (dsl[i] * dll[i] if corrector else 0.0)
                        v += -c / sl[i] + ll[i] / sl[i] * rpl[i]
                    if has_hi[i]:
                        c = sigma_mu - (dsu[i] * dlh[i] if corrector else 0.0)
                        v += c / su[i] - lh[i] / su[i] * rpu[i]
                    gt[i] = v
                _direction(A, B, P, K, L, gtx, gtu, d, dzx, dzu, p, Pd, rb, tmp)
                for i in range(nz):
                    if has_lo[i]:
                        c = sigma_mu - (dsl[i] * dll[i] if corrector else 0.0)
                        ds = rpl[i] + dz[i]
                        dl = (c - sl[i] * ll[i] - ll[i] * ds) / sl[i]
                        dsl[i] = ds
                        dll[i] = dl
                    if has_hi[i]:
                        c = sigma_mu - (dsu[i] * dlh[i] if corrector else 0.0)
                        ds = rpu[i] - dz[i]
                        dl = (c - su[i] * lh[i] - lh[i] * ds) / su[i]
                        dsu[i] = ds
                        dlh[i] = dl
                alpha = _max_step(sl, dsl, ll, dll, has_lo, 1.0)
                alpha = _max_step(su, dsu, lh, dlh, has_hi, alpha)
                if corrector == 0:
                    if m == 0:
                        break
                    gap_aff = 0.0
                    for i in range(nz):
                        if has_lo[i]:
                            gap_aff += (sl[i] + alpha * dsl[i]) * (ll[i] + alpha * dll[i])
                        if has_hi[i]:
                            gap_aff += (su[i] + alpha * dsu[i]) * (lh[i] + alpha * dlh[i])
                    sigma = (gap_aff / gap) ** 3
                    sigma_mu = sigma * mu
            alpha = 1.0 if m == 0 else min(1.0, 0.995 * alpha)
            for i in range(nz):
                z[i] += alpha * dz[i]
                if has_lo[i]:
                    sl[i] += alpha * dsl[i]
                    ll[i] += alpha * dll[i]
                if has_hi[i]:
                    su[i] += alpha * dsu[i]
                    lh[i] += alpha * dlh[i]
            xs[0] = x0  # Δx_0 = 0: kept exact
            dsl[:] = 0.0
            dsu[:] = 0.0
            dll[:] = 0.0
            dlh[:] = 0.0
        x_out[:] = xs[1:]
        u_out[:] = us
        return SOLVED, it


def available() -> bool:
    return njit is not None


class RiccatiSolver:
    """Solves a ``StageQp``'s current values; the start is the last solution's inputs moved on by
    a stage (or zeros), the states those inputs give."""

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
        self.u_start = np.zeros((data.N, data.nu))
        self.x = np.zeros((data.N, data.nx))
        self.u = np.zeros((data.N, data.nu))

    def solve(self) -> tuple[str, bool, int]:
        """(status, solved, iterations); the solution in ``self.x`` (x_1..x_N) and ``self.u``."""
        d = self.data
        status, iterations = _solve(*d.arrays, self.u_start, self.tolerance, self.max_iter, self.x, self.u)
        solved = status == SOLVED
        if self.warm_start and solved:
            self.u_start[:-1] = self.u[1:]
            self.u_start[-1] = self.u[-1]
        elif not solved:
            self.u_start[:] = 0.0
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
