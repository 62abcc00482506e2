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
# a warm start's multiplier starts at least here: the multipliers of bounds far from binding shrink ~200 ×
# an iteration, and carried from tick to tick they sank through the denormals (each operation on one
# ~100 × slower) to 0 after ~130 ticks, where the start takes 1 (a cold start) and the tick 4-6 iterations.
# At 1e-20 they weigh nothing: the gap they add, Σ s λ, is ~1e-15 for a thousand bounds of width 100.
LAMBDA_FLOOR = 1e-20
# Mehrotra's corrector is skipped where its right-hand side is below this share of the stopping
# tolerance on the input gradient (``solve_stagewise``): half an iteration's LQ solves, where nothing binds
CORRECTOR_NEGLIGIBLE = 1e-3

# a primal step this long is a full step: 0.995 × (1 / 0.995), the corrector-free step's length, is
# 1 − 1.1e-16; it leaves (1 − α) of each residual
FULL_STEP = 1.0 - 1e-12

SOLVED, MAX_ITER, NOT_CONVEX, INFEASIBLE_BOX, NON_FINITE = 0, 1, 2, 3, 4

if njit is not None:

    @njit(cache=True, error_model="numpy", inline="always")
    def _dot(a, v, n):
        """Σ a[k] v[k] over k < n, in four running sums (the sums' chains overlap; fixed order)."""
        s0 = s1 = s2 = s3 = 0.0
        m = n - n % 4
        for k in range(0, m, 4):
            s0 += a[k] * v[k]
            s1 += a[k + 1] * v[k + 1]
            s2 += a[k + 2] * v[k + 2]
            s3 += a[k + 3] * v[k + 3]
        for k in range(m, n):
            s0 += a[k] * v[k]
        return (s0 + s1) + (s2 + s3)

    @njit(cache=True, error_model="numpy")
    def _a_v(A, v, out):
        for i in range(A.shape[0]):
            out[i] = _dot(A[i], v, A.shape[1])

    @njit(cache=True, error_model="numpy")
    def _a_v_add(A, v, out):
        for i in range(A.shape[0]):
            out[i] += _dot(A[i], v, A.shape[1])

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
    def _factor(Ay, By, Q, S, R, Dx, Du, Pyy, Pyw, Pww, K, L, Y, Z, Rb, Sby, G, T, X):
        """The Riccati recursion's matrices for the Hessian with the barrier's diagonals Dx, Du:
        P_k (cost-to-go, in the blocks of y and w, see ``solve_stagewise``), K_k (feedback), L_k
        (Cholesky factor of the input Hessian). With w_{k+1} = u_k the recursion is that of the
        y-states alone plus a few nu-sized terms: B'ᵀP'B' = (Bᵀ P_yy + P_wy) B + Bᵀ P_yw + P_ww,
        B'ᵀP'A' = [(Bᵀ P_yy + P_wy) A, 0], A'ᵀP'A' = [[Aᵀ P_yy A, 0], [0, 0]]. Then with
        G = L⁻¹ S̄ (S̄ = S + B'ᵀP'A'), K = −L⁻ᵀ G and P = Q + D + A'ᵀP'A' − Gᵀ G. The products
        are BLAS calls into preallocated buffers; the triangular solves run along rows of nx.
        False if an input Hessian is not positive definite."""
        N, ny, nu = By.shape[0], By.shape[1], By.shape[2]
        nx = Q.shape[1]
        nw = nx - ny
        QN = Q[N]
        for i in range(ny):
            for j in range(ny):
                Pyy[N, i, j] = QN[i, j]
            for j in range(nw):
                Pyw[N, i, j] = QN[i, ny + j]
            Pyy[N, i, i] += Dx[N, i]
        for i in range(nw):
            for j in range(nw):
                Pww[N, i, j] = QN[ny + i, ny + j]
            Pww[N, i, i] += Dx[N, ny + i]
        for k in range(N - 1, -1, -1):
            np.dot(By[k].T, Pyy[k + 1], Y)  # Y = Bᵀ P_yy + P_wy
            if nw:
                Pn = Pyw[k + 1]
                for i in range(nu):
                    for j in range(ny):
                        Y[i, j] += Pn[j, i]
                np.dot(By[k].T, Pn, Z)  # Z = Bᵀ P_yw + P_ww
                Pw = Pww[k + 1]
                for i in range(nu):
                    for j in range(nw):
                        Z[i, j] += Pw[i, j]
            np.dot(Y, By[k], Rb)  # R̄ = R + D + Y B + Z
            Rk = R[k]
            for i in range(nu):
                for j in range(nu):
                    Rb[i, j] += Rk[i, j]
                Rb[i, i] += Du[k, i]
            if nw:
                for i in range(nu):
                    for j in range(nw):
                        Rb[i, j] += Z[i, j]
            np.dot(Y, Ay[k], Sby)  # S̄ = [S_y + Y A, S_w]
            Lk = L[k]
            if not _cholesky(Rb, Lk):
                return False
            Sk = S[k]
            for i in range(nu):  # G = L⁻¹ S̄, row by row
                for j in range(ny):
                    G[i, j] = Sby[i, j] + Sk[i, j]
                for j in range(nw):
                    G[i, ny + j] = Sk[i, ny + j]
                for m in range(i):
                    a = Lk[i, m]
                    for j in range(nx):
                        G[i, j] -= a * G[m, j]
                a = 1.0 / Lk[i, i]
                for j in range(nx):
                    G[i, j] *= a
            Kk = K[k]
            for i in range(nu - 1, -1, -1):  # K = −L⁻ᵀ G
                for j in range(nx):
                    Kk[i, j] = -G[i, j]
                for m in range(i + 1, nu):
                    a = Lk[m, i]
                    for j in range(nx):
                        Kk[i, j] -= a * Kk[m, j]
                a = 1.0 / Lk[i, i]
                for j in range(nx):
                    Kk[i, j] *= a
            if k > 0:
                Pk = Pyy[k]
                np.dot(Ay[k].T, Pyy[k + 1], X)  # P_yy = Q_yy + D + Aᵀ P_yy A − G_yᵀ G_y
                np.dot(X, Ay[k], Pk)
                np.dot(G.T, G, T)
                Qk = Q[k]
                for i in range(ny):
                    for j in range(ny):
                        Pk[i, j] += Qk[i, j] - T[i, j]
                    Pk[i, i] += Dx[k, i]
                for i in range(ny):  # symmetric in exact arithmetic: kept so
                    for j in range(i + 1, ny):
                        v = 0.5 * (Pk[i, j] + Pk[j, i])
                        Pk[i, j] = v
                        Pk[j, i] = v
                if nw:
                    Pk = Pyw[k]
                    for i in range(ny):
                        for j in range(nw):
                            Pk[i, j] = Qk[i, ny + j] - T[i, ny + j]
                    Pk = Pww[k]
                    for i in range(nw):
                        for j in range(nw):
                            Pk[i, j] = Qk[ny + i, ny + j] - 0.5 * (T[ny + i, ny + j] + T[ny + j, ny + i])
                        Pk[i, i] += Dx[k, ny + i]
        return True

    @njit(cache=True, error_model="numpy")
    def _direction(Ay, By, Pyy, Pyw, Pww, K, L, gx, gu, d, dx, du, p, Pd, rb, tmp):
        """The LQ step for gradients gx, gu and dynamics defects d with the factors of ``_factor``:
        the backward pass of the affine terms, then the forward rollout from Δx_0 = 0."""
        N, ny, nu = By.shape[0], By.shape[1], By.shape[2]
        nw = Pww.shape[1]
        nx = ny + nw
        kff = du  # the feed-forward terms, overwritten by the forward pass
        p[:] = gx[N]
        for k in range(N - 1, -1, -1):
            dk = d[k]
            _at_v(Pyy[k + 1], dk[:ny], Pd[:ny])  # P d + p (P symmetric)
            if nw:
                _a_v_add(Pyw[k + 1], dk[ny:], Pd[:ny])
                _at_v(Pyw[k + 1], dk[:ny], Pd[ny:])
                _a_v_add(Pww[k + 1], dk[ny:], Pd[ny:])
            for i in range(nx):
                Pd[i] += p[i]
            _at_v(By[k], Pd[:ny], rb)  # r̄ = B'ᵀ (P d + p) + g_u
            for i in range(nu):
                rb[i] += gu[k, i] + (Pd[ny + i] if nw else 0.0)
            for i in range(nu):
                kff[k, i] = -rb[i]
            _chol_solve(L[k], kff[k])
            if k > 0:
                _at_v(Ay[k], Pd[:ny], tmp[:ny])
                _at_v(K[k], rb, p)
                for i in range(ny):
                    p[i] += gx[k, i] + tmp[i]
                for i in range(ny, nx):
                    p[i] += gx[k, i]
        dx[0] = 0.0
        for k in range(N):
            _a_v(K[k], dx[k], rb)
            for i in range(nu):
                du[k, i] += rb[i]
            _a_v(Ay[k], dx[k, :ny], tmp[:ny])
            _a_v(By[k], du[k], dx[k + 1, :ny])
            for i in range(ny):
                dx[k + 1, i] += tmp[i] + d[k, i]
            for i in range(nw):
                dx[k + 1, ny + i] = du[k, i] + d[k, ny + i]

    @njit(cache=True, error_model="numpy")
    def _max_step(v, dv, mask, alpha):
        """The longest step (at most alpha) along dv that keeps the masked entries of v ≥ 0."""
        for i in range(v.size):
            if mask[i] and dv[i] < 0.0:
                a = -v[i] / dv[i]
                if a < alpha:
                    alpha = a
        return alpha

    @njit(cache=True, error_model="numpy")
    def _step(Ay, By, bk, x, u, out, tmp):
        """out = A' x + B' u + b: the y-states by A and B, the w-states (if any) the input."""
        ny = By.shape[0]
        _a_v(Ay, x[:ny], out[:ny])
        _a_v(By, u, tmp[:ny])
        for i in range(ny):
            out[i] += tmp[i] + bk[i]
        for i in range(out.size - ny):
            out[ny + i] = u[i] + bk[ny + i]

    @njit(cache=True, error_model="numpy")
    def solve_stagewise(A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu, u_start, lam_start, tol, max_iter, x_out, u_out):
        """The interior-point iterations; returns (status, iterations). The data as ``StageQp``'s:
        A and B over the first ny states, the other nx − ny (0 or nu) the previous input, which the
        recursion carries in closed form. ``lam_start`` (2 × (N+1)·nx + N·nu: the lower then the
        upper bounds' multipliers over [x_0..x_N, u_0..u_{N−1}]) starts the multipliers where
        positive (1 elsewhere) and receives the solution's. Q and R are taken as symmetric."""
        N, ny, nu = B.shape[0], B.shape[1], B.shape[2]
        nx = Q.shape[1]
        nw = nx - ny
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
            _step(A[k], B[k], b[k], xs[k], us[k], xs[k + 1], tmp)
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
                ll[i] = max(lam_start[0, i], LAMBDA_FLOOR) if lam_start[0, i] > 0.0 else 1.0
            if has_hi[i]:
                width = hi[i] - lo[i] if has_lo[i] else max(1.0, abs(hi[i]))
                su[i] = max(hi[i] - z[i], 1e-2 * width)
                lh[i] = max(lam_start[1, i], LAMBDA_FLOOR) if lam_start[1, i] > 0.0 else 1.0
        # work arrays
        gx = np.zeros((N + 1, nx))
        gu = np.zeros((N, nu))
        gx_flat = gx.reshape(-1)
        gu_flat = gu.reshape(-1)
        rdu = np.zeros((N, nu))
        d = np.zeros((N, nx))
        Pyy = np.zeros((N + 1, ny, ny))
        Pyw = np.zeros((N + 1, ny, nw))
        Pww = np.zeros((N + 1, nw, nw))
        K = np.zeros((N, nu, nx))
        L = np.zeros((N, nu, nu))
        X = np.zeros((ny, ny))
        Y = np.zeros((nu, ny))
        Z = np.zeros((nu, nw))
        Rb = np.zeros((nu, nu))
        Sby = np.zeros((nu, ny))
        G = np.zeros((nu, nx))
        T = np.zeros((nx, nx))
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
                _at_v(Q[k], xs[k], gx[k])  # Q symmetric
                for i in range(nx):
                    gx[k, i] += q[k, i]
            f = 0.0  # the objective, from the gradients: ½ zᵀ(∇f + linear term), x_0's cross term whole
            for k in range(N):
                _at_v(R[k], us[k], gu[k])  # R symmetric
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
                _at_v(B[k], pi[:ny], tmp_u)  # B'ᵀ π
                for i in range(nu):
                    j = (N + 1) * nx + k * nu + i
                    v = gu[k, i] + tmp_u[i] - ll[j] + lh[j] + (pi[ny + i] if nw else 0.0)
                    rdu[k, i] = v
                    res_d = max(res_d, abs(v))
                if k > 0:
                    _at_v(A[k], pi[:ny], tmp[:ny])  # A'ᵀ π
                    for i in range(nx):
                        j = k * nx + i
                        pi[i] = gx[k, i] + (tmp[i] if i < ny else 0.0) - ll[j] + lh[j]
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
                _step(A[k], B[k], b[k], xs[k], us[k], d[k], tmp)
                for i in range(nx):
                    d[k, i] -= xs[k + 1, i]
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
            if not _factor(A, B, Q, S, R, Dx, Du, Pyy, Pyw, Pww, K, L, Y, Z, Rb, Sby, G, T, X):
                return NOT_CONVEX, it
            sigma_mu = 0.0
            exact = False  # this iteration's step is Newton's on a problem that is linear there (below)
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
                _direction(A, B, Pyy, Pyw, Pww, K, L, gtx, gtu, d, dzx, dzu, p, Pd, rb, tmp)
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
                # the longest steps that keep the slacks (primal) and the multipliers (dual)
                # positive, taken apart: the multipliers of bounds far from binding shrink by the
                # affine step's −λ, which alone would hold one common step at 99.5 % of 1 and
                # leave 1/200 of every residual (one iteration per factor 200 where no bound
                # binds). The predictor's are at most 1; the corrector's may exceed it, so that
                # 99.5 % of them is still a full step where nothing comes near its boundary.
                cap = 1.0 if corrector == 0 else 1.0 / 0.995
                alpha_p = _max_step(su, dsu, has_hi, _max_step(sl, dsl, has_lo, cap))
                alpha_d = _max_step(lh, dlh, has_hi, _max_step(ll, dll, has_lo, cap))
                if corrector == 0:
                    if m == 0:
                        exact = True
                        break
                    gap_aff = 0.0
                    second = 0.0  # the largest |Δs Δλ| / s, and the smallest slack
                    s_min = math.inf
                    for i in range(nz):
                        if has_lo[i]:
                            gap_aff += (sl[i] + alpha_p * dsl[i]) * (ll[i] + alpha_d * dll[i])
                            second = max(second, abs(dsl[i] * dll[i]) / sl[i])
                            s_min = min(s_min, sl[i])
                        if has_hi[i]:
                            gap_aff += (su[i] + alpha_p * dsu[i]) * (lh[i] + alpha_d * dlh[i])
                            second = max(second, abs(dsu[i] * dlh[i]) / su[i])
                            s_min = min(s_min, su[i])
                    sigma = (gap_aff / gap) ** 3
                    sigma_mu = sigma * mu
                    # the corrector's right-hand side, (σμ − Δs Δλ) / s on each bound's gradient, is at
                    # most σμ / s_min + second. Where every bound is far from binding (the usual closed-
                    # loop tick) that is ~1e-20 of the gradients: the corrector would move the step by
                    # nothing the stopping test sees, so the predictor's step is taken, at full length
                    if sigma_mu / s_min + second <= CORRECTOR_NEGLIGIBLE * tol * scale_g:
                        cap = 1.0 / 0.995
                        alpha_p = _max_step(su, dsu, has_hi, _max_step(sl, dsl, has_lo, cap))
                        alpha_d = _max_step(lh, dlh, has_hi, _max_step(ll, dll, has_lo, cap))
                        exact = True
                        break
            if m == 0:
                alpha_p = alpha_d = 1.0
            else:
                alpha_p = min(1.0, 0.995 * alpha_p)
                alpha_d = min(1.0, 0.995 * alpha_d)
            moved = 0.0  # the largest multiplier change of the step
            for i in range(nz):
                z[i] += alpha_p * dz[i]
                if has_lo[i]:
                    sl[i] += alpha_p * dsl[i]
                    ll[i] += alpha_d * dll[i]
                    moved = max(moved, abs(dll[i]))
                if has_hi[i]:
                    su[i] += alpha_p * dsu[i]
                    lh[i] += alpha_d * dlh[i]
                    moved = max(moved, abs(dlh[i]))
            xs[0] = x0  # Δx_0 = 0: kept exact
            dsl[:] = 0.0
            dsu[:] = 0.0
            dll[:] = 0.0
            dlh[:] = 0.0
            if (
                exact
                and alpha_p >= FULL_STEP
                and (1.0 - alpha_p) * res_d + (1.0 - alpha_d) * moved <= CORRECTOR_NEGLIGIBLE * tol * scale_g
                and (1.0 - alpha_p) * res_p <= CORRECTOR_NEGLIGIBLE * tol * scale_z
            ):
                # Newton's step where its second-order terms Δs Δλ are negligible (the corrector's test):
                # the stationarity, the bounds' and the dynamics' residuals are linear in the step, so a
                # step of length α leaves (1 − α) of them, (1 − α_d) Δλ of the multipliers' part (the dual
                # step stops at 99.5 % of the far bounds' multipliers' way to 0: ~1e-17 here), nothing
                # the stopping test sees; only the gap (Σ s λ, the complementarity) is not linear. Where
                # it meets the test (against 1, not the objective: as strict or stricter) the next pass's
                # residuals, a fifth of a one-iteration solve, would only confirm it (measured on the
                # closed loops: ~1e-17 against the test's ~1e-8).
                gap = 0.0
                for i in range(nx, nz):
                    if has_lo[i]:
                        gap += sl[i] * ll[i]
                    if has_hi[i]:
                        gap += su[i] * lh[i]
                if gap <= tol:
                    break
        lam_start[0] = ll
        lam_start[1] = lh
        x_out[:] = xs[1:]
        u_out[:] = us
        return SOLVED, it


if njit is not None:

    @njit(cache=True, error_model="numpy")
    def recentre_stagewise(A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu, x_bar, u_bar):
        """``StageQp.recentre`` in place (see there)."""
        N, nu = B.shape[0], B.shape[2]
        nx = Q.shape[1]
        tx = np.empty(nx)
        t2 = np.empty(nx)
        tu = np.empty(nu)
        for k in range(N):
            _a_v(R[k], u_bar[k], tu)
            for i in range(nu):
                r[k, i] += tu[i]
            _a_v(S[k], x_bar[k], tu)
            for i in range(nu):
                r[k, i] += tu[i]
            _step(A[k], B[k], b[k], x_bar[k], u_bar[k], tx, t2)
            for i in range(nx):
                b[k, i] = tx[i] - x_bar[k + 1, i]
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

    @njit(cache=True, error_model="numpy", inline="always")
    def _zero_if_finite(a):
        """0 if every value of the flat array is finite, NaN otherwise (v·0 is NaN for ±inf and NaN)."""
        s0 = s1 = s2 = s3 = 0.0
        n = a.size
        m = n - n % 4
        for k in range(0, m, 4):
            s0 += a[k] * 0.0
            s1 += a[k + 1] * 0.0
            s2 += a[k + 2] * 0.0
            s3 += a[k + 3] * 0.0
        for k in range(m, n):
            s0 += a[k] * 0.0
        return s0 + s1 + s2 + s3

    @njit(cache=True, error_model="numpy")
    def all_finite(A, B, b, Q, S, R, q, r, x0, lx, ux, lu, uu):
        """Whether every value of the stage-wise QP's data is finite (``StageQp.finite``)."""
        s = _zero_if_finite(A.ravel()) + _zero_if_finite(B.ravel()) + _zero_if_finite(Q.ravel())
        s += _zero_if_finite(S.ravel()) + _zero_if_finite(R.ravel()) + _zero_if_finite(b.ravel())
        s += _zero_if_finite(q.ravel()) + _zero_if_finite(r.ravel()) + _zero_if_finite(x0)
        s += _zero_if_finite(lx.ravel()) + _zero_if_finite(ux.ravel()) + _zero_if_finite(lu.ravel())
        s += _zero_if_finite(uu.ravel())
        return s == 0.0

    @njit(cache=True, error_model="numpy")
    def shift_warm_start(u, u_start, lam, nx):
        """The next tick's start: the solution's inputs and its bounds' multipliers (``lam``, in the
        kernel's layout) moved on by a stage, the last stage repeated."""
        N, nu = u.shape[0], u.shape[1]
        for k in range(N - 1):
            for i in range(nu):
                u_start[k, i] = u[k + 1, i]
        for i in range(nu):
            u_start[N - 1, i] = u[N - 1, i]
        X = (N + 1) * nx
        for side in range(2):
            lam_s = lam[side]
            for j in range(N * nx):
                lam_s[j] = lam_s[j + nx]
            for j in range((N - 1) * nu):
                lam_s[X + j] = lam_s[X + j + nu]
