"""The compiled per-stage arithmetic of the MPCs' nominals (numba, ``cache=True``): the dynamic MPC's
discrete linear model of a stage from Pinocchio's ABA derivatives, and a stage's task cost (2 ĴᵀWĴ and
its linear term); the stage-wise QPs' builds; and the one-step QP's acceleration box. Each runs once a
tick (the nominal's for its new stage, N + 1 times for a fresh rollout); written in numpy they were
~10–20 small array operations of ~1 µs dispatch each. In a module of their
own, as ``riccati_kernels`` (numba's cache follows the source file); the maths is in the callers'
docstrings (``DynamicMpc._stage``, ``_stage_task_terms``)."""

from __future__ import annotations

import numpy as np

from hmpc_cli.qp.riccati_kernels import INFINITY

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

    @njit(cache=True, error_model="numpy")
    def kinematic_stagewise(
        J_nom, q_nom, residual_nom, w, Q_p, keep_residual, terminal_P, Q_d, lower, upper, v_max, a_max,
        braking, terminal, eq, ev, q, dq, dt, Q, qv, r, b, x0, lx, ux, lu, uu, centre, u_centre,
    ):  # fmt: skip
        """The kinematic MPC's stage-wise QP of a tick before recentring (``StagewiseForm.build`` of
        ``kinematic_qp``, which documents each term): the task costs of stages 1..N, the terminal
        cost-to-go (``terminal_P`` 2 × 2, or empty: none), the bounds (``a_max`` empty: no acceleration
        limits, else the first step's viable velocity and the increments' bounds), the terminal box
        (``terminal``), and the nominal's centre (x̄, ū) to recentre on."""
        N, n = q_nom.shape[0] - 1, q_nom.shape[1]
        for s in range(1, N + 1):
            task_cost(J_nom[s], w, q_nom[s], residual_nom[s], keep_residual, Q_p, Q[s, :n, :n], qv[s, :n])
            for i in range(n):
                qv[s, n + i] = 0.0
        qv[0, :] = 0.0
        v_nom = np.empty((N, n))
        for s in range(N):
            for i in range(n):
                v_nom[s, i] = (q_nom[s + 1, i] - q_nom[s, i]) / dt
        if terminal_P.size:  # ½ (z_N − ẑ_N)ᵀ (P ⊗ H_N) (z_N − ẑ_N); recentring leaves no linear term
            p11, p12, p22 = terminal_P[0, 0], terminal_P[0, 1], terminal_P[1, 1]
            H = Q[N, :n, :n].copy()
            for i in range(n):
                hq = 0.0
                hv = 0.0
                for j in range(n):
                    Q[N, i, j] += p11 * H[i, j]
                    Q[N, i, n + j] = p12 * H[i, j]
                    Q[N, n + i, j] = p12 * H[i, j]
                    Q[N, n + i, n + j] = p22 * H[i, j]
                    hq += H[i, j] * q_nom[N, j]
                    hv += H[i, j] * v_nom[N - 1, j]
                Q[N, n + i, n + i] += 2.0 * Q_d[i]
                qv[N, i] -= p11 * hq + p12 * hv
                qv[N, n + i] -= p12 * hq + p22 * hv
        r[:] = 0.0
        b[:] = 0.0
        for i in range(n):
            x0[i] = q[i]
            x0[n + i] = dq[i]
        for s in range(1, N + 1):
            for i in range(n):
                lx[s, i] = lower[i]
                ux[s, i] = upper[i]
                lx[s, n + i] = -v_max[i]
                ux[s, n + i] = v_max[i]
        limited = a_max.size > 0
        if limited:  # the first step's velocity from which each joint can still stop before its limits
            for i in range(n):
                a = braking * a_max[i]
                half = 0.5 * a * dt
                up = np.sqrt(half**2 + 2.0 * a * max(upper[i] - q[i], 0.0)) - half
                down = np.sqrt(half**2 + 2.0 * a * max(q[i] - lower[i], 0.0)) - half
                lx[1, n + i] = max(lx[1, n + i], -down)
                ux[1, n + i] = min(ux[1, n + i], up)
        if terminal:  # terminal box: x_N and its velocity v_{N−1}
            for i in range(n):
                lx[N, i] = max(lx[N, i], q_nom[N, i] - eq)
                ux[N, i] = min(ux[N, i], q_nom[N, i] + eq)
                lx[N, n + i] = max(lx[N, n + i], v_nom[N - 1, i] - ev)
                ux[N, n + i] = min(ux[N, n + i], v_nom[N - 1, i] + ev)
        if limited:  # the first increment may exceed the acceleration limit to get back within the velocity's
            for s in range(N):
                for i in range(n):
                    lu[s, i] = -a_max[i] * dt
                    uu[s, i] = a_max[i] * dt
            for i in range(n):
                lu[0, i] = min(lu[0, i], ux[1, n + i] - dq[i])
                uu[0, i] = max(uu[0, i], lx[1, n + i] - dq[i])
        for i in range(n):
            centre[0, i] = q[i]
            centre[0, n + i] = dq[i]
            u_centre[0, i] = v_nom[0, i] - dq[i]
        for s in range(1, N + 1):
            for i in range(n):
                centre[s, i] = q_nom[s, i]
                centre[s, n + i] = v_nom[s - 1, i]
        for s in range(1, N):
            for i in range(n):
                u_centre[s, i] = v_nom[s, i] - v_nom[s - 1, i]

    @njit(cache=True, error_model="numpy")
    def acceleration_box(q, dq, q_lo, q_hi, v_max, h, a_max, lo, hi) -> None:
        """The one-step QP's bounds on q̈ (``qp_osc.QpOsc._acceleration_box``, which gives the reasons),
        into lo and hi: the velocity bound v_max or what reaches the position limit in h, the velocity's
        own where those cross, q̈ what brings the velocity to its bound in h, within ±``a_max`` (empty:
        none; then lo ≤ hi kept). np.maximum / np.minimum as numpy's: a NaN propagates."""
        for i in range(q.size):
            v_lo = np.maximum(-v_max[i], (q_lo[i] - q[i]) / h)
            v_hi = np.minimum(v_max[i], (q_hi[i] - q[i]) / h)
            if v_lo > v_hi:
                v_lo = -v_max[i]
                v_hi = v_max[i]
            low = (v_lo - dq[i]) / h
            high = (v_hi - dq[i]) / h
            if a_max.size:
                low = np.maximum(low, -a_max[i])
                high = np.minimum(high, a_max[i])
                low = np.minimum(low, high)
            lo[i] = low
            hi[i] = high

    @njit(cache=True, error_model="numpy")
    def correction_rate_reference(u_hat, u_before, weight, out) -> None:
        """out_k = weight ∘ (û_k − û_{k−1}) for k = 0..N−1 (û: N × n, û_{−1} = ``u_before``)."""
        N, n = out.shape
        for i in range(n):
            out[0, i] = (u_hat[0, i] - u_before[i]) * weight[i]
        for k in range(1, N):
            for i in range(n):
                out[k, i] = (u_hat[k, i] - u_hat[k - 1, i]) * weight[i]

    @njit(cache=True, error_model="numpy")
    def dynamic_stagewise(
        P_q, lin_q, x_nom, u_nom, c, Q_d, Q_n, damping_target, rho, x0_now, tau_prev, state_lo, state_hi, u_max,
        R_diag, S_w, Q_v, Q_w, Q, qv, r, b, x0, lx, ux, lu, uu, x_bar,
    ):  # fmt: skip
        """The dynamic MPC's stage-wise QP of a tick (``StagewiseForm.build`` of ``dynamic_qp``, which
        documents each term), its A_k and B_k the nominal's own, written already recentred on the
        nominal: in the deviations from x̄ (its states and, with w = u_{k−1} when the state is wider
        than 2n, the torques before them; written into ``x_bar``) and ū (its torques), what
        ``StageQp.recentre`` makes of the plain terms (the scaled task costs and their linear terms,
        the damping towards ``damping_target`` (empty: rest), the pull to the nominal torque (Q_n), the
        correction-rate term's linear part (``rho``, empty: none), the state and input bounds) without
        its general pass: the cost's constant blocks are the form's diagonals (R = diag ``R_diag``,
        S_k's w block diag ``S_w``, Q_k's velocity block diag ``Q_v`` and, before stage N, its w block
        diag ``Q_w``; the task block c P_q), and b = 0: the nominal satisfies its own linear model
        (r_k = x̂_{k+1} − A_k x̂_k − B_k û_k; the w rows: w̄_{k+1} = û_k)."""
        N, n = r.shape[0], u_max.shape[0]
        nx = Q.shape[1]
        wide = nx > 2 * n
        for s in range(N + 1):
            for i in range(2 * n):
                x_bar[s, i] = x_nom[s, i]
        if wide:
            for i in range(n):
                x_bar[0, 2 * n + i] = tau_prev[i]
            for s in range(1, N + 1):
                for i in range(n):
                    x_bar[s, 2 * n + i] = u_nom[s - 1, i]
        for k in range(N):
            for i in range(nx):
                b[k, i] = 0.0
        for i in range(nx):
            qv[0, i] = 0.0
        for s in range(1, N + 1):
            for i in range(n):  # c P_q and its linear term, plus the task block's gradient at x̄
                acc = 0.0
                for j in range(n):
                    v = P_q[s, i, j] * c
                    Q[s, i, j] = v
                    acc += v * x_bar[s, j]
                qv[s, i] = lin_q[s, i] * c + acc
            for i in range(n):
                v = Q_v[i] * x_bar[s, n + i]
                if damping_target.size:
                    v += damping_target[s - 1, i] * (-2.0 * Q_d[i] * c)
                qv[s, n + i] = v
            if wide:
                for i in range(n):
                    qv[s, 2 * n + i] = Q_w[i] * x_bar[s, 2 * n + i] + S_w[i] * u_nom[s, i] if s < N else 0.0
        for k in range(N):
            for i in range(n):
                v = u_nom[k, i] * (-2.0 * Q_n[i] * c) + R_diag[i] * u_nom[k, i]
                if wide:
                    v += S_w[i] * x_bar[k, 2 * n + i]
                r[k, i] = v
        if rho.size:  # −ρ_kᵀ (u_k − w_k)
            for k in range(N):
                for i in range(n):
                    r[k, i] -= c * rho[k, i]
                    qv[k, 2 * n + i] += c * rho[k, i]
        for i in range(2 * n):
            x0[i] = x0_now[i] - x_bar[0, i]
        for i in range(2 * n, nx):
            x0[i] = 0.0  # w_0 is the torque applied at the last tick, its own centre
        for s in range(1, N + 1):
            for i in range(2 * n):
                lo = state_lo[s - 1, i]
                hi = state_hi[s - 1, i]
                lx[s, i] = lo - x_bar[s, i] if abs(lo) < INFINITY else lo
                ux[s, i] = hi - x_bar[s, i] if abs(hi) < INFINITY else hi
        for k in range(N):
            for i in range(n):
                lu[k, i] = -u_max[i] - u_nom[k, i] if u_max[i] < INFINITY else -u_max[i]
                uu[k, i] = u_max[i] - u_nom[k, i] if u_max[i] < INFINITY else u_max[i]
