"""The compiled per-stage arithmetic of the MPCs' nominals (numba, ``cache=True``): the dynamic MPC's
discrete linear model of a stage from Pinocchio's ABA derivatives, and a stage's task cost (2 ĴᵀWĴ and
its linear term). Each runs once a tick for the nominal's new stage (N + 1 times for a fresh rollout);
written in numpy they were ~20 small array operations of ~1 µs dispatch each. In a module of their
own, as ``riccati_kernels`` (numba's cache follows the source file); the maths is in the callers'
docstrings (``DynamicMpc._stage``, ``_stage_task_terms``)."""

from __future__ import annotations

import numpy as np

try:  # numba is a core dependency
    from numba import njit
except ImportError:  # pragma: no cover - exercised only on an incomplete install
    njit = None

if njit is not None:

    @njit(cache=True, error_model="numpy")
    def linear_stage(ddq_dq, ddq_dv, M_inv, ddq, x, u, dt, semi_implicit, A, B, r, x_next) -> None:
        """The stage's A (2n × 2n), B (2n × n), r (2n) and next state x_next from q̈ and its derivatives
        at (x, u): explicit Euler on the velocity, and on the position with the old velocity (explicit)
        or the new one (semi-implicit: q_{k+1} = q_k + dt q̇_{k+1}); r = x_next − A x − B u."""
        n = u.size
        for i in range(2 * n):
            for j in range(2 * n):
                A[i, j] = 0.0
            for j in range(n):
                B[i, j] = 0.0
        for i in range(n):
            for j in range(n):
                A[n + i, j] = dt * ddq_dq[i, j]
                A[n + i, n + j] = dt * ddq_dv[i, j]
                B[n + i, j] = dt * M_inv[i, j]
            A[i, i] = 1.0
            A[n + i, n + i] += 1.0
            x_next[i] = x[i]
            x_next[n + i] = x[n + i] + dt * ddq[i]
        if semi_implicit:  # the position rows are dt × the velocity rows, plus [I, 0]
            for i in range(n):
                for j in range(2 * n):
                    A[i, j] += dt * A[n + i, j]
                for j in range(n):
                    B[i, j] = dt * B[n + i, j]
                x_next[i] += dt * x_next[n + i]
        else:
            for i in range(n):
                A[i, n + i] += dt
                x_next[i] += dt * x[n + i]
        for i in range(2 * n):
            acc = 0.0
            for j in range(2 * n):
                acc += A[i, j] * x[j]
            for j in range(n):
                acc += B[i, j] * u[j]
            r[i] = x_next[i] - acc

    @njit(cache=True, error_model="numpy")
    def task_cost(J, w, q_hat, residual, keep_residual, Q_p, P, lin) -> None:
        """P = 2 Jᵀ W J (+ 2 Q_p on the diagonal) and lin = −2 (W J)ᵀ (J q̂ + ρ) (− 2 Q_p q̂): a stage's
        task cost in its positions q, ‖J (q − q̂) − ρ‖²_W + ‖q − q̂‖²_{Q_p} up to a constant (ρ: the
        residual, kept or not)."""
        m, n = J.shape
        target = np.empty(m)
        for a in range(m):
            acc = 0.0
            for k in range(n):
                acc += J[a, k] * q_hat[k]
            target[a] = w[a] * (acc + residual[a] if keep_residual else acc)
        for i in range(n):
            for j in range(i, n):
                acc = 0.0
                for a in range(m):
                    acc += J[a, i] * w[a] * J[a, j]
                P[i, j] = 2.0 * acc
                P[j, i] = 2.0 * acc
            acc = 0.0
            for a in range(m):
                acc += J[a, i] * target[a]
            lin[i] = -2.0 * acc
            P[i, i] += 2.0 * Q_p[i]
            lin[i] -= 2.0 * Q_p[i] * q_hat[i]
