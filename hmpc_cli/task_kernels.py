"""The compiled kernels of ``hmpc_cli.tasks`` (numba, ``cache=True``): the hierarchical resolutions at the
velocity level (truncated SVD) and at the acceleration level (truncated eigen-decomposition), on the
tasks' stacked Jacobian. Every controller resolves its stack once a tick, and an MPC's nominal once
more per stage: at these sizes (3 × 6) numpy's dispatch was most of the cost (~90 µs a resolution of
two tasks against ~5 µs here). In a module of their own: numba's cache is invalidated whenever the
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

    @njit(cache=True, error_model="numpy")
    def _truncated_pinv(A, threshold, out) -> bool:
        """out = A⁺ (A: d × n), singular values at or below ``threshold`` dropped; False (out NaN) for a
        non-finite A."""
        if not _finite(A):
            out[:] = np.nan
            return False
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        _kept_sum(Vt.T, s, U, threshold, out)  # A⁺ = Σ v_k u_kᵀ / σ_k
        return True

    @njit(cache=True, error_model="numpy")
    def _truncated_inv_psd(S, threshold, out) -> bool:
        """out = S⁻¹ of a symmetric positive semidefinite S (its lower triangle read), eigenvalues at or
        below ``threshold`` dropped; False (out NaN) for a non-finite S."""
        if not _finite(S):
            out[:] = np.nan
            return False
        d = S.shape[0]
        lower = np.empty((d, d))
        for i in range(d):
            for j in range(i + 1):
                lower[i, j] = S[i, j]
                lower[j, i] = S[i, j]
        w, V = np.linalg.eigh(lower)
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
    def osc_torque(
        J, ends, acceleration, velocity, error, drift, kp, kd, q, dq, M, b, M_inv, threshold, null_kp, null_kd,
        posture, ddq, P, projected, tau,
    ):  # fmt: skip
        """The OSC torque (``controllers.osc``): each task's PD law on the reference with feed-forward
        minus the drift, a = ẍ_d + k_d (ẋ_d − J q̇) + k_p e − J̇q̇, resolved hierarchically (ddq, the
        final projector P, the projected Jacobians), τ = M ddq + b, plus the posture task's
        acceleration −k_d q̇ + k_p (posture − q) through M in the null space (Pᵀ M ·) when either gain
        is positive. ``M_inv``: its upper triangle is read and mirrored into the lower in place
        (Pinocchio's computeMinverse fills the upper one alone)."""
        m, n = J.shape
        for i in range(n):
            for j in range(i):
                M_inv[i, j] = M_inv[j, i]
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
