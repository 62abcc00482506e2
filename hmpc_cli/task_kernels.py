"""The compiled kernels of ``hmpc_cli.tasks`` (numba, ``cache=True``): the hierarchical resolutions at the
velocity level (truncated SVD) and at the acceleration level (truncated eigen-decomposition), on the
tasks' stacked Jacobian. Every controller resolves its stack once a tick, and an MPC's nominal once
more per stage: at these sizes (3 × 6) numpy's dispatch was most of the cost (~90 µs a resolution of
two tasks against ~5 µs here). The decompositions are Jacobi's (one-sided for the SVD, cyclic for the
symmetric eigenproblem), written out here rather than numba's LAPACK calls: at 3 × 3 and 3 × 6 those
were ~3 µs each hot and several times that inside a control step (dispatch, workspace, and a code path
the step had pushed out of the caches); the OSC step went 75 → 66 µs a tick, the kinematic MPC's
nominal 77 → 54 (payload_realistic). Equal to LAPACK's to the condition number's rounding
(tests/unit/test_tasks.py). In a module of their own: numba's cache is invalidated whenever the
source file changes (see ``tasks`` for the maths and the conventions).

A task's rows are ``J[start:end]``, the tasks' ends in ``ends`` (priority order). A non-finite input
gives NaN out (the callers' finiteness checks catch it), not an exception, as the numpy versions did.
"""

from __future__ import annotations

import numpy as np

try:  # numba is a core dependency
    from numba import njit
except ImportError:  # pragma: no cover - exercised only on an incomplete install
    njit = None

if njit is not None:

    @njit(cache=True, error_model="numpy")
    def _finite(a) -> bool:
        for v in a.flat:  # noqa: SIM110 - no generators in nopython mode
            if not np.isfinite(v):
                return False
        return True

    @njit(cache=True, error_model="numpy", inline="always")
    def _row_dot(A, i, x) -> float:
        """Σ_k A[i, k] x[k], in order (fixed rounding)."""
        acc = 0.0
        for k in range(x.size):
            acc += A[i, k] * x[k]
        return acc

    @njit(cache=True, error_model="numpy")
    def _kept_sum(left, values, right, threshold, out) -> None:
        """out = Σ_k left[:, k] right[:, k]ᵀ / values[k] over the values above ``threshold`` (a truncated
        decomposition's inverse: the dropped directions contribute nothing)."""
        out[:] = 0.0
        for k in range(values.size):
            if values[k] > threshold:
                inv = 1.0 / values[k]
                for i in range(left.shape[0]):
                    li = left[i, k] * inv
                    for j in range(right.shape[0]):
                        out[i, j] += li * right[j, k]

    @njit(cache=True, error_model="numpy", inline="always")
    def _rotation(alpha, beta, gamma):
        """(c, s) of the Jacobi rotation that zeroes the off-diagonal entry γ of the symmetric 2 × 2
        [[α, γ], [γ, β]] (the smaller of the two angles)."""
        zeta = (beta - alpha) / (2.0 * gamma)
        t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
        c = 1.0 / np.sqrt(1.0 + t * t)
        return c, c * t

    @njit(cache=True, error_model="numpy", inline="always")
    def _rotate_rows(M, i, j, c, s) -> None:
        """Rows i and j of M ← (c row_i − s row_j, s row_i + c row_j)."""
        for k in range(M.shape[1]):
            mi = M[i, k]
            mj = M[j, k]
            M[i, k] = c * mi - s * mj
            M[j, k] = s * mi + c * mj

    @njit(cache=True, error_model="numpy", inline="always")
    def _rotate_columns(M, i, j, c, s) -> None:
        """Columns i and j of M ← (c col_i − s col_j, s col_i + c col_j)."""
        _rotate_rows(M.T, i, j, c, s)

    @njit(cache=True, error_model="numpy")
    def _jacobi_rows(B, U) -> None:
        """One-sided (Hestenes) Jacobi: rotate the rows of B (d × n) in pairs until they are orthogonal,
        the rotations accumulated in U (d × d, from the identity): B as given = U B as left, U orthonormal
        and the rows left σ_i v_iᵀ, an SVD (σ_i = ‖row i‖). Compact code, no LAPACK call: at 3 × 6
        LAPACK's dispatch and the size of its code were most of the cost, the more so inside a control
        step that has pushed it out of the caches. Stops when every pair is orthogonal to rounding
        (|b_i·b_j| ≤ 1e-15 ‖b_i‖ ‖b_j‖), after 30 sweeps at most."""
        d, n = B.shape
        for i in range(d):
            for j in range(d):
                U[i, j] = 1.0 if i == j else 0.0
        for _ in range(30):
            rotated = False
            for i in range(d - 1):
                for j in range(i + 1, d):
                    alpha = 0.0
                    beta = 0.0
                    gamma = 0.0
                    for k in range(n):
                        alpha += B[i, k] * B[i, k]
                        beta += B[j, k] * B[j, k]
                        gamma += B[i, k] * B[j, k]
                    if abs(gamma) <= 1e-15 * np.sqrt(alpha * beta) or gamma == 0.0:
                        continue
                    rotated = True
                    c, s = _rotation(alpha, beta, gamma)
                    _rotate_rows(B, i, j, c, s)
                    _rotate_columns(U, i, j, c, s)
            if not rotated:
                return

    @njit(cache=True, error_model="numpy")
    def _truncated_pinv(A, threshold, out) -> bool:
        """out = A⁺ (A: d × n), singular values at or below ``threshold`` dropped; False (out NaN) for a
        non-finite A. By one-sided Jacobi on A's rows (on Aᵀ's when d > n): A = U B, B's rows
        σ_i v_iᵀ, so A⁺ = Σ_i v_i u_iᵀ / σ_i = Σ_i b_i u_iᵀ / σ_i²."""
        if not _finite(A):
            out[:] = np.nan
            return False
        d, n = A.shape
        wide = d <= n
        B = A.copy() if wide else A.T.copy()
        m = B.shape[0]
        U = np.empty((m, m))
        _jacobi_rows(B, U)
        out[:] = 0.0
        for i in range(m):
            s2 = 0.0
            for k in range(B.shape[1]):
                s2 += B[i, k] * B[i, k]
            if not np.sqrt(s2) > threshold:
                continue
            inv = 1.0 / s2
            for k in range(B.shape[1]):  # wide: out (n × d) += b_i u_iᵀ / σ²; tall: out (n × d) += u_i b_iᵀ / σ²
                bk = B[i, k] * inv
                for a in range(m):
                    if wide:
                        out[k, a] += bk * U[a, i]
                    else:
                        out[a, k] += U[a, i] * bk
        return True

    @njit(cache=True, error_model="numpy")
    def _jacobi_eigh(S, w, V) -> None:
        """The eigen-decomposition of a symmetric S (d × d, its lower triangle read) by cyclic Jacobi
        rotations: eigenvalues in w (unordered), eigenvectors in V's columns. Compact code, as
        ``_jacobi_rows``; stops when every off-diagonal entry is negligible against its diagonal pair
        (|a_pq| ≤ 1e-15 √|a_pp a_qq|, or 0), after 30 sweeps at most."""
        d = S.shape[0]
        A = np.empty((d, d))
        for i in range(d):
            for j in range(i + 1):
                A[i, j] = S[i, j]
                A[j, i] = S[i, j]
            for j in range(d):
                V[i, j] = 1.0 if i == j else 0.0
        for _ in range(30):
            rotated = False
            for p in range(d - 1):
                for q in range(p + 1, d):
                    apq = A[p, q]
                    if apq == 0.0 or abs(apq) <= 1e-15 * np.sqrt(abs(A[p, p] * A[q, q])):
                        continue
                    rotated = True
                    c, s = _rotation(A[p, p], A[q, q], apq)
                    _rotate_columns(A, p, q, c, s)  # Gᵀ A G
                    _rotate_rows(A, p, q, c, s)
                    _rotate_columns(V, p, q, c, s)
            if not rotated:
                break
        for i in range(d):
            w[i] = A[i, i]

    @njit(cache=True, error_model="numpy")
    def _truncated_inv_psd(S, threshold, out) -> bool:
        """out = S⁻¹ of a symmetric positive semidefinite S (its lower triangle read), eigenvalues at or
        below ``threshold`` dropped; False (out NaN) for a non-finite S."""
        if not _finite(S):
            out[:] = np.nan
            return False
        d = S.shape[0]
        w = np.empty(d)
        V = np.empty((d, d))
        _jacobi_eigh(S, w, V)
        _kept_sum(V, w, V, threshold, out)  # S⁻¹ = Σ v_k v_kᵀ / λ_k
        return True

    @njit(cache=True, error_model="numpy", inline="always")
    def _product(A, B, out) -> None:
        """out = A B, each entry one running sum in the order of the inner index."""
        for i in range(A.shape[0]):
            for j in range(B.shape[1]):
                acc = 0.0
                for k in range(A.shape[1]):
                    acc += A[i, k] * B[k, j]
                out[i, j] = acc

    @njit(cache=True, error_model="numpy")
    def _project(J, r0, r1, P, first, out) -> None:
        """out[r0:r1] = J[r0:r1] P (J itself for the first task: P is the identity)."""
        if first:
            out[r0:r1] = J[r0:r1]
        else:
            _product(J[r0:r1], P, out[r0:r1])

    @njit(cache=True, error_model="numpy")
    def _null_update(P, X, J_pre, first) -> None:
        """P ← P − X J_pre (the identity for P when ``first``); X: n × d, J_pre: d × n."""
        n, d = X.shape
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(d):
                    acc += X[i, k] * J_pre[k, j]
                base = (1.0 if i == j else 0.0) if first else P[i, j]
                P[i, j] = base - acc

    @njit(cache=True, error_model="numpy")
    def _apply_task(J, r0, r1, target, X, out) -> None:
        """out += X (target − J[r0:r1] out): a task's correction of the resolution so far."""
        n, d = X.shape
        residual = np.empty(d)
        for a in range(d):
            residual[a] = target[r0 + a] - _row_dot(J, r0 + a, out)
        for i in range(n):
            out[i] += _row_dot(X, i, residual)

    @njit(cache=True, error_model="numpy")
    def _task_inverse(J_pre, threshold, M_inv, dynamic, out) -> None:
        """out = a task's inverse: J_pre⁺ (truncated SVD), or with ``dynamic`` the dynamically consistent
        J̄ = M⁻¹ J_preᵀ (J_pre M⁻¹ J_preᵀ)⁺ (truncated eigen-decomposition)."""
        if not dynamic:
            _truncated_pinv(J_pre, threshold, out)
            return
        d, n = J_pre.shape
        X = np.empty((n, d))
        _product(M_inv, J_pre.T, X)  # M⁻¹ J_preᵀ
        S = np.empty((d, d))
        _product(J_pre, X, S)  # J_pre M⁻¹ J_preᵀ
        S_inv = np.empty((d, d))
        _truncated_inv_psd(S, threshold, S_inv)
        _product(X, S_inv, out)

    @njit(cache=True, error_model="numpy")
    def _resolve(J, ends, targets, threshold, M_inv, dynamic, out, P, projected) -> None:
        """The hierarchy, task by task: J_pre = J P, its inverse X (``_task_inverse``), out += X (target −
        J out), P −= X J_pre (P = I before the first task; the identity without tasks)."""
        n = J.shape[1]
        out[:] = 0.0
        start = 0
        for t in range(ends.size):
            end = ends[t]
            first = t == 0
            _project(J, start, end, P, first, projected)
            J_pre = projected[start:end]
            X = np.empty((n, end - start))
            _task_inverse(J_pre, threshold, M_inv, dynamic, X)
            _apply_task(J, start, end, targets, X, out)
            _null_update(P, X, J_pre, first)
            start = end
        if ends.size == 0:
            P[:] = 0.0
            for i in range(n):
                P[i, i] = 1.0

    @njit(cache=True, error_model="numpy")
    def hierarchical_velocity(J, ends, targets, threshold, null_velocity, use_null, dq, P, projected) -> None:
        """dq = the hierarchical IK velocity (``tasks.hierarchical_velocity``), plus ``null_velocity``
        projected into what the tasks leave free when ``use_null``; the final projector in P and
        each task's J^(j|pre) in its rows of ``projected``."""
        n = J.shape[1]
        _resolve(J, ends, targets, threshold, np.empty((0, 0)), False, dq, P, projected)
        if use_null:
            for i in range(n):
                dq[i] += _row_dot(P, i, null_velocity)

    @njit(cache=True, error_model="numpy")
    def hierarchical_acceleration(J, ends, targets, M_inv, threshold, ddq, P, projected) -> None:
        """ddq = the hierarchical operational-space acceleration (``tasks.hierarchical_acceleration``)
        with dynamically consistent inverses; the final projector in P and each task's J^(j|pre) in
        its rows of ``projected``."""
        _resolve(J, ends, targets, threshold, M_inv, True, ddq, P, projected)

    @njit(cache=True, error_model="numpy")
    def _spd_inverse(M, out) -> bool:
        """out = M⁻¹ of a symmetric positive definite M (its lower triangle read) by its Cholesky factor
        L: M⁻¹ = L⁻ᵀ L⁻¹; False (out NaN) where M is not positive definite or not finite."""
        n = M.shape[0]
        L = np.zeros((n, n))
        for j in range(n):
            s = M[j, j]
            for k in range(j):
                s -= L[j, k] * L[j, k]
            if not s > 0.0:  # (NaN included)
                out[:] = np.nan
                return False
            L[j, j] = np.sqrt(s)
            for i in range(j + 1, n):
                s = M[i, j]
                for k in range(j):
                    s -= L[i, k] * L[j, k]
                L[i, j] = s / L[j, j]
        inv = np.zeros((n, n))  # L⁻¹, lower triangular
        for j in range(n):
            inv[j, j] = 1.0 / L[j, j]
            for i in range(j + 1, n):
                s = 0.0
                for k in range(j, i):
                    s -= L[i, k] * inv[k, j]
                inv[i, j] = s / L[i, i]
        for i in range(n):
            for j in range(i, n):
                s = 0.0
                for k in range(j, n):
                    s += inv[k, i] * inv[k, j]
                out[i, j] = s
                out[j, i] = s
        return True

    @njit(cache=True, error_model="numpy")
    def osc_torque(
        J, ends, acceleration, velocity, error, drift, kp, kd, q, dq, M, b, threshold, null_kp, null_kd, posture,
        M_inv, ddq, P, projected, tau,
    ):  # fmt: skip
        """The OSC torque (``controllers.osc``): each task's PD law on the reference with feed-forward
        minus the drift, a = ẍ_d + k_d (ẋ_d − J q̇) + k_p e − J̇q̇, resolved hierarchically (ddq, the
        final projector P, the projected Jacobians), τ = M ddq + b, plus the posture task's
        acceleration −k_d q̇ + k_p (posture − q) through M in the null space (Pᵀ M ·) when either gain
        is positive. ``M_inv`` receives M⁻¹ (by Cholesky, ``_spd_inverse``: Pinocchio's computeMinverse
        cost ~4 µs a call hot and ~10 inside a control step; NaN where M is not positive definite).
        Every output is written in place."""
        m, n = J.shape
        _spd_inverse(M, M_inv)
        a = np.empty(m)
        for r in range(m):
            a[r] = acceleration[r] + kd[r] * (velocity[r] - _row_dot(J, r, dq)) + kp[r] * error[r] - drift[r]
        hierarchical_acceleration(J, ends, a, M_inv, threshold, ddq, P, projected)
        for i in range(n):
            tau[i] = _row_dot(M, i, ddq) + b[i]
        if null_kd > 0.0 or null_kp > 0.0:
            ddq_null = np.empty(n)
            for i in range(n):
                ddq_null[i] = -null_kd * dq[i] + (null_kp * (posture[i] - q[i]) if null_kp != 0.0 else 0.0)
            force = np.empty(n)
            for i in range(n):
                force[i] = _row_dot(M, i, ddq_null)
            P_T = P.T
            for i in range(n):
                tau[i] += _row_dot(P_T, i, force)
