"""The compiled kernels of ``hmpc_cli.riccati`` (numba, ``cache=True``), in a module of their own: numba's
cache is invalidated whenever the source file changes, and a cold compile takes ~40 s on a 2-core
machine, so the Python around them lives elsewhere. Status codes and INFINITY are defined here."""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a core dependency; without it the solver is unavailable, and says so
    from numba import njit
except ImportError:  # pragma: no cover - exercised only on an incomplete install
    njit = None

INFINITY = 1e9  # as hmpc_cli.qp.data: a bound at or beyond it is no bound

SOLVED, MAX_ITER, NOT_CONVEX, INFEASIBLE_BOX, NON_FINITE = 0, 1, 2, 3, 4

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
    def solve_stagewise(A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu, u_start, lam_start, tol, max_iter, x_out, u_out):
        """The interior-point iterations; returns (status, iterations). ``lam_start`` (2 × (N+1)·nx +
        N·nu: the lower then the upper bounds' multipliers over [x_0..x_N, u_0..u_{N−1}]) starts the
        multipliers where positive (1 elsewhere) and receives the solution's."""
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
                ll[i] = lam_start[0, i] if lam_start[0, i] > 0.0 else 1.0
            if has_hi[i]:
                width = hi[i] - lo[i] if has_lo[i] else max(1.0, abs(hi[i]))
                su[i] = max(hi[i] - z[i], 1e-2 * width)
                lh[i] = lam_start[1, i] if lam_start[1, i] > 0.0 else 1.0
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
            f = 0.0  # the objective, from the gradients: ½ zᵀ(∇f + linear term), x_0's cross term whole
            for k in range(N):
                _a_v(R[k], us[k], gu[k])
                _a_v(S[k], xs[k], tmp_u)
                for i in range(nu):
                    gu[k, i] += tmp_u[i] + r[k, i]
                    f += 0.5 * us[k, i] * (gu[k, i] + r[k, i] + (tmp_u[i] if k == 0 else 0.0))
                if k > 0:
                    _at_v(S[k], us[k], tmp)
                    for i in range(nx):
                        gx[k, i] += tmp[i]
            for k in range(1, N + 1):
                for i in range(nx):
                    f += 0.5 * xs[k, i] * (gx[k, i] + q[k, i])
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
            # converged: input gradient and bounds' residual relative to the problem's gradients and
            # bounds, the duality gap relative to the objective
            if res_d <= tol * scale_g and res_p <= tol * scale_z and gap <= tol * max(1.0, abs(f)):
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
        lam_start[0] = ll
        lam_start[1] = lh
        x_out[:] = xs[1:]
        u_out[:] = us
        return SOLVED, it


if njit is not None:

    @njit(cache=True, error_model="numpy")
    def recentre_stagewise(A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu, x_bar, u_bar):
        """``StageQp.recentre`` in place (see there)."""
        N, nx, nu = B.shape[0], B.shape[1], B.shape[2]
        tx = np.empty(nx)
        tu = np.empty(nu)
        for k in range(N):
            _a_v(R[k], u_bar[k], tu)
            for i in range(nu):
                r[k, i] += tu[i]
            _a_v(S[k], x_bar[k], tu)
            for i in range(nu):
                r[k, i] += tu[i]
            _a_v(A[k], x_bar[k], tx)
            for i in range(nx):
                b[k, i] += tx[i] - x_bar[k + 1, i]
            _a_v(B[k], u_bar[k], tx)
            for i in range(nx):
                b[k, i] += tx[i]
            if k > 0:
                _at_v(S[k], u_bar[k], tx)
                for i in range(nx):
                    q[k, i] += tx[i]
        for k in range(1, N + 1):
            _a_v(Q[k], x_bar[k], tx)
            for i in range(nx):
                q[k, i] += tx[i]
        for i in range(nx):
            x0[i] -= x_bar[0, i]
        for k in range(N + 1):
            for i in range(nx):
                if abs(lx[k, i]) < INFINITY:
                    lx[k, i] -= x_bar[k, i]
                if abs(ux[k, i]) < INFINITY:
                    ux[k, i] -= x_bar[k, i]
        for k in range(N):
            for i in range(nu):
                if abs(lu[k, i]) < INFINITY:
                    lu[k, i] -= u_bar[k, i]
                if abs(uu[k, i]) < INFINITY:
                    uu[k, i] -= u_bar[k, i]
