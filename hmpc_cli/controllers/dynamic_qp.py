"""The dynamic MPC's QP in its three formulations, one class each behind one interface (``Form``).

- ``SparseForm``: z = [x_1..x_N, u_0..u_{N−1}], the dynamics x_{k+1} = A_k x_k + B_k u_k + r_k as
  stage-wise equality rows (banded KKT, time linear in N, fixed patterns, values written in place);
- ``CondensedForm``: the states eliminated as the paper's eq. (20)–(23), x_{1..N} = x_free + G δ,
  dense in the torques; G and its Hessian move on by one stage with the nominal (``SlidingWindow``)
  instead of being re-condensed;
- ``StagewiseForm``: per-stage matrices for the riccati solver (``hmpc_cli.qp.StageQp``), the torque-
  rate term as an augmented state.

Each poses the same problem in the deviation δ from the nominal (its states and OSC torques), its
objective scaled by 1/dt² (``DynamicMpc.build_qp``), from the controller's nominal, weights and bounds
(``mpc``: the ``DynamicMpc`` it serves). ``build(x0)`` writes this tick's values, ``unpack`` turns a
solution into (states x_1..x_N, torques u_0..u_{N−1}); ``rolled_out`` and ``shifted`` hear of the
nominal's changes (the condensed form keeps its matrices along the nominal).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from hmpc_cli.controllers.dynamic_cost import DynamicCost, TickTerms
from hmpc_cli.controllers.sliding_window import SlidingWindow
from hmpc_cli.controllers.stage_kernels import dynamic_stagewise
from hmpc_cli.qp import QpData, StageQp


class Form:
    """The interface (module docstring). ``qp``: the QP data the solver reads; ``nz``: its unknowns.
    Built from the cost model, the linearisation along the nominal (``lin``: shared with the MPC,
    which writes it), the torque bound and the discretisation; owns its buffers."""

    def __init__(self, cost: DynamicCost, lin, u_max: np.ndarray, semi_implicit: bool) -> None:
        self.cost = cost
        self.lin = lin
        self.n, self.N = cost.n, cost.N
        self.u_max = u_max
        self.u_max_all = np.tile(u_max, cost.N)
        self.semi_implicit = semi_implicit
        self.z_bar: np.ndarray | None = None
        self._setup()

    def _setup(self) -> None:
        raise NotImplementedError

    def build(self, x0: np.ndarray, tick: TickTerms) -> None:
        raise NotImplementedError

    def unpack(self, delta: np.ndarray, x0: np.ndarray, G_delta: np.ndarray | None = None):
        raise NotImplementedError

    def task_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per stage s = 1..N: the q-block of P and the q part of the linear term (the nominal's)."""
        return self.lin.P_q[1 : self.N + 1], self.lin.lin_q[1 : self.N + 1]

    def rolled_out(self) -> None:
        """The nominal was rolled out afresh."""

    def shifted(self) -> None:
        """The nominal moved on by one stage."""


class SparseForm(Form):
    """z = [x_1..x_N, u_0..u_{N−1}] with the dynamics as equality rows."""

    def _setup(self) -> None:
        cost = self.cost
        n, N = self.n, self.N
        nx, nu = 2 * n * N, n * N
        self.nz = nx + nu
        eyeN = sparse.identity(N, format="csc")
        sub = sparse.diags([np.ones(N - 1)], [-1], shape=(N, N), format="csc")
        dyn_x = sparse.kron(eyeN, np.eye(2 * n)) + sparse.kron(sub, np.ones((2 * n, 2 * n)))
        b_rows = 2 * n if self.semi_implicit else n  # explicit Euler: B's upper half is zero
        self.B_rows = slice(2 * n - b_rows, 2 * n)
        dyn_u = sparse.kron(eyeN, np.vstack([np.zeros((2 * n - b_rows, n)), np.ones((b_rows, n))]))
        C_pattern = sparse.hstack([dyn_x, dyn_u], format="csc")  # the bounds on z are the QP's lb/ub
        C_pattern.data[:] = 1.0
        q_block = np.zeros((2 * n, 2 * n))
        q_block[:n, :n] = 1.0
        u_block = sparse.identity(nu)
        if cost.rate_weighted:  # the rate term couples neighbouring stages' torques
            u_block = u_block + sparse.kron(sub + sub.T, np.eye(n))
        P_pattern = sparse.block_diag([sparse.kron(eyeN, q_block) + sparse.identity(nx), u_block], format="csc")
        self.qp = QpData(P_pattern, C_pattern)
        qp = self.qp
        qp.set_stage_shift([(0, N, 2 * n), (nx, N, n)], [])
        # constant entries: the identity of x_{k+1} in the dynamics rows
        qp.C_data[:] = 0.0
        rows = np.arange(nx)
        qp.C_data[qp.positions("C", rows, rows)] = 1.0
        # maps for the stage blocks: −A_k at (row block k, x_k) for k ≥ 1, −B_k's lower half at (k, u_k)
        r2, c2 = np.meshgrid(np.arange(2 * n), np.arange(2 * n), indexing="ij")
        self.A_pos = np.array(
            [qp.positions("C", (2 * n * k + r2).ravel(), (2 * n * (k - 1) + c2).ravel()) for k in range(1, N)]
        ).reshape(max(N - 1, 0), 2 * n, 2 * n)
        rb, cb = np.meshgrid(np.arange(b_rows), np.arange(n), indexing="ij")
        first = 2 * n - b_rows
        self.B_pos = np.array(
            [qp.positions("C", (2 * n * k + first + rb).ravel(), (nx + n * k + cb).ravel()) for k in range(N)]
        ).reshape(N, b_rows, n)
        # P: task blocks on the q part of each x_s, diagonals on q̇ and u
        iu, ju = np.triu_indices(n)
        offsets = np.arange(N) * 2 * n
        self.Pq_rows, self.Pq_cols = iu, ju
        self.Pq_pos = qp.positions("P", (offsets[:, None] + iu).ravel(), (offsets[:, None] + ju).ravel()).reshape(
            N, iu.size
        )
        dq_idx = (offsets[:, None] + n + np.arange(n)).ravel()
        self.Pdq_pos = qp.positions("P", dq_idx, dq_idx)
        u_idx = nx + np.arange(nu)
        self.Pu_pos = qp.positions("P", u_idx, u_idx)
        self.Pu_off_pos = qp.positions("P", u_idx[:-n], u_idx[n:]) if cost.rate_weighted else None
        diag_q = (offsets[:, None] + np.arange(n)).ravel()
        self.Pq_diag_pos = qp.positions("P", diag_q, diag_q)

    def _write(self, x0: np.ndarray, tick: TickTerms) -> None:
        cost = self.cost
        n, N, lin, qp = self.n, self.N, self.lin, self.qp
        nx = 2 * n * N
        # dynamics: x_1 − B_0 u_0 = A_0 x_0 + r_0;  x_{k+1} − A_k x_k − B_k u_k = r_k
        if N > 1:
            qp.C_data[self.A_pos] = -lin.A[1:N]
        qp.C_data[self.B_pos] = -lin.B[:N, self.B_rows]
        rhs = lin.r[:N].copy()
        rhs[0] += lin.A[0] @ x0
        qp.l[:nx] = rhs.reshape(-1)
        qp.u[:nx] = qp.l[:nx]
        # cost
        P_q, lin_q = self.task_terms()
        qp.P_data[:] = 0.0
        qp.P_data[self.Pq_pos] = P_q[:, self.Pq_rows, self.Pq_cols]
        qp.P_data[self.Pdq_pos] = cost.P_dq_diag
        qp.P_data[self.Pu_pos] = cost.P_u_diag
        if self.Pu_off_pos is not None:
            qp.P_data[self.Pu_off_pos] = cost.P_u_off
        qp.q[:] = 0.0
        qx = qp.q[:nx].reshape(N, 2 * n)
        qx[:, :n] = lin_q
        target = tick.damping_target
        if target is not None:
            qx[:, n:] = -2.0 * cost.Q_d * target
        if cost.torque_weighted:  # deviation from the nominal torques, and the rate from the last applied
            qu = qp.q[nx:].reshape(N, n)
            qu[:] = -2.0 * cost.Q_n * lin.u[:N]
            qu[0] -= 2.0 * cost.Q_r * tick.tau_prev
            rho = tick.rate_reference
            if rho is not None:  # −ρ_kᵀ (u_k − u_{k−1})
                qu -= rho
                qu[:-1] += rho[1:]
        # bounds on z
        lo_x, hi_x = tick.state_lo, tick.state_hi
        qp.lb[:nx] = lo_x.reshape(-1)
        qp.ub[:nx] = hi_x.reshape(-1)
        qp.lb[nx:] = -self.u_max_all
        qp.ub[nx:] = self.u_max_all

    def build(self, x0: np.ndarray, tick: TickTerms) -> None:
        """The QP in z, then moved to the deviation δ = z − z̄ from the nominal z̄ and scaled."""
        cost, N, qp = self.cost, self.N, self.qp
        self._write(x0, tick)
        self.z_bar = np.concatenate([self.lin.x[1 : N + 1].reshape(-1), self.lin.u[:N].reshape(-1)])
        qp.P_data *= cost.cost_scale
        qp.q *= cost.cost_scale
        qp.q += qp.hessian_times(self.z_bar)
        Cz = qp.constraints_times(self.z_bar)
        qp.l -= Cz
        qp.u -= Cz
        qp.lb -= self.z_bar
        qp.ub -= self.z_bar
        qp.u[qp.equality_rows] = qp.l[qp.equality_rows]  # keep equalities bit-identical

    def unpack(self, delta: np.ndarray, x0: np.ndarray, G_delta: np.ndarray | None = None):
        n, N = self.n, self.N
        z = self.z_bar + delta
        return z[: 2 * n * N].reshape(N, 2 * n), z[2 * n * N :].reshape(N, n)


class StagewiseForm(Form):
    """Per-stage matrices for riccati, written in x and u themselves (an interior point starts inside
    the box) and recentred on the nominal."""

    def _setup(self) -> None:
        """The state of the stage-wise QP is x = [q; q̇] and, with a torque-rate weight, w = u_{k−1}
        (w_{k+1} = u_k, w_0 the torque applied at the last tick), so that (u_k − w_k)ᵀ Q_r (u_k − w_k)
        is a stage cost (its cross term in S). The constant parts are written once; each tick writes
        the nominal's A_k, B_k, r_k, the task blocks and the bounds (``build``)."""
        cost = self.cost
        n, N, c = self.n, self.N, cost.cost_scale
        nw = n if cost.rate_weighted else 0
        self.nz = N * (3 * n + nw)
        qp = self.qp = StageQp(N, 2 * n + nw, n, nw)  # A and B: the [q; q̇] rows; w_{k+1} = u_k
        # A_k and B_k are the nominal's stages 0..N−1 as they are (views of the linearisation's windows,
        # re-pointed by each build as the nominal shifts; nothing downstream writes them), not copied
        qp.A, qp.B = self.lin.A[:N], self.lin.B[:N]

        # the constant blocks, diagonal (the build's kernel recentres with these very vectors)
        def diagonal(value) -> np.ndarray:
            return np.broadcast_to(np.asarray(value, float), (n,)).copy()

        self._R_diag = diagonal(2.0 * (cost.Q_u + cost.Q_n + cost.Q_r) * c)
        self._Q_v = diagonal(2.0 * cost.Q_d * c)
        self._S_w = diagonal(-2.0 * cost.Q_r * c) if nw else np.zeros(n)
        self._Q_w = diagonal(2.0 * cost.Q_r * c) if nw else np.zeros(n)
        qp.R[:] = np.diag(self._R_diag)
        qp.Q[1:, n : 2 * n, n : 2 * n] = np.diag(self._Q_v)
        if nw:
            qp.S[:, :, 2 * n :] = np.diag(self._S_w)
            qp.Q[1:N, 2 * n :, 2 * n :] = np.diag(self._Q_w)  # x_N has no next torque
        self._stage_centre = np.zeros((N + 1, qp.nx))  # the nominal's x̄_k (and w̄_k), recentred on
        self._Q_d = np.broadcast_to(np.asarray(cost.Q_d, float), (n,)).copy()
        self._Q_n = np.broadcast_to(np.asarray(cost.Q_n, float), (n,)).copy()
        self._none = np.zeros((0, 0))  # an absent damping target or rate reference

    def build(self, x0: np.ndarray, tick: TickTerms) -> None:
        """The QP in x and u recentred on the nominal (as ``StageQp.recentre`` would make it: its
        unknowns are the deviations from the nominal's states, torques and, for the rate term,
        previous torques, as the other formulations' δ), written so at once."""
        cost, N, lin, qp = self.cost, self.N, self.lin, self.qp
        # compiled (``stage_kernels.dynamic_stagewise``), term by term: the task blocks c P_q and c lin_q
        # on stages 1..N; −2 c Q_d v̂ (damping to the nominal's velocity); r_k = −2 c Q_n û_k; −c ρ_k on u_k
        # and +c ρ_k on w_k (the rate term); x̄ = the nominal's states (w̄: the torques before them, w̄_0 =
        # u_{−1}); the state bounds and |u_k| ≤ u_max; then each in the deviations from x̄ and û
        target = tick.damping_target
        rho = tick.rate_reference
        qp.A, qp.B = lin.A[:N], lin.B[:N]  # (the linearisation's windows move as it shifts)
        dynamic_stagewise(
            lin.P_q, lin.lin_q, lin.x, lin.u, cost.cost_scale, self._Q_d, self._Q_n,
            self._none if target is None else np.ascontiguousarray(target), self._none if rho is None else rho,
            x0, tick.tau_prev, tick.state_lo, tick.state_hi, self.u_max, self._R_diag, self._S_w, self._Q_v,
            self._Q_w, qp.Q, qp.q, qp.r, qp.b, qp.x0, qp.lx, qp.ux, qp.lu, qp.uu, self._stage_centre,
        )  # fmt: skip
        self.z_bar = None

    def unpack(self, delta: np.ndarray, x0: np.ndarray, G_delta: np.ndarray | None = None):
        """δ of [x_1..x_N (with w), u_0..u_{N−1}], recentred back."""
        n, N, nx = self.n, self.N, self.qp.nx
        xs = delta[: N * nx].reshape(N, nx)[:, : 2 * n] + self._stage_centre[1:, : 2 * n]
        return xs, delta[N * nx :].reshape(N, n) + self.lin.u[:N]


class CondensedForm(Form):
    """Decision δ (the torques' deviation), x_{1..N} = x_free + G δ."""

    def _setup(self) -> None:
        cost = self.cost
        n, N = self.n, self.N
        nx, nu = 2 * n * N, n * N
        self.nz = nu
        # full patterns; G and the Hessian are sliding windows handed to the QP by reference
        self.qp = QpData(sparse.csc_matrix(np.ones((nu, nu))), sparse.csc_matrix(np.ones((nx, nu))))
        self.qp.set_stage_shift([(0, N, n)], [(0, N, 2 * n)])
        self._G = SlidingWindow(N, 2 * n, n, mirrored=True)
        self._P = SlidingWindow(N, n, n)
        self._T = SlidingWindow(N, 2 * n, 2 * n, mirrored=True)  # T_kj = A_k ⋯ A_j (j ≤ k): the transitions
        self.x_free = np.zeros((N, 2 * n))
        self.task_rows = t = cost.w.size
        rows = t + n + (n if cost.posture_weighted else 0)
        self._F = np.zeros((N, rows, 2 * n))
        self._F[:, t : t + n, n:] = np.diag(cost.sqrt_qd2 * np.sqrt(cost.cost_scale))
        if cost.posture_weighted:
            self._F[:, t + n :, :n] = np.diag(np.sqrt(2.0 * cost.Q_p * cost.cost_scale))
        self._outer = np.zeros((nu, nu))
        self._condensed_at: np.ndarray | None = None
        self._G_valid = False
        self._pending_shifts = 0

    def _condense(self, x0: np.ndarray) -> None:
        """G and the free response of x_{1..N} = x_free + G δ (eq. 20–22, in the deviation δ from the
        nominal torques) at the present state x0."""
        p = self._pending_shifts
        if self._G_valid and p < self.N:
            for j in range(1, p + 1):  # the j-th shift's new last stage is now p − j stages back
                self._shift_condensed(p - j)
        else:
            self._condense_matrices()
        self._pending_shifts = 0
        self._condense_free(x0)

    @property
    def G(self) -> np.ndarray:
        """x_{1..N} = x_free + G δ: the condensed dynamics (a view; valid until the next shift)."""
        return self._G.view

    @property
    def Pu(self) -> np.ndarray:
        """The condensed Hessian ΣₛGₛᵀFₛᵀFₛGₛ + 2Q_u, scaled as the QP's objective (``build_qp``); a view."""
        return self._P.view

    def _condense_matrices(self) -> None:
        """G by forward recursion over the stages (only the block lower triangle is written; the
        rest of G stays zero), and the Hessian it makes."""
        cost = self.cost
        n, N, lin = self.n, self.N, self.lin
        nu = n * N
        G, T, r = self.G, self._T.view, 2 * n
        G[:] = 0.0
        T[:] = 0.0
        for k in range(N):
            rows = slice(r * k, r * (k + 1))
            if k > 0:
                prev = slice(r * (k - 1), r * k)
                G[rows, : n * k] = lin.A[k] @ G[prev, : n * k]
                T[rows, : r * k] = lin.A[k] @ T[prev, : r * k]
            G[rows, n * k : n * (k + 1)] = lin.B[k]
            T[rows, r * k : r * (k + 1)] = lin.A[k]
        self._G.mirror()
        self._T.mirror()
        # Σ_s ‖√(2W) Ĵ_s q_s‖² + ‖√(2Q_d) q̇_s‖² with x_s = rows of G u + h: P = (FG)ᵀ(FG) + 2Q_u
        F = self._F  # per stage blockdiag(√(2W) Ĵ_s, √(2Q_d)) · √scale: the cost's square root on x_s
        F[:, : self.task_rows, :n] = lin.J[1 : N + 1] * cost.sqrt_w2_scaled[None, :, None]
        TV = np.matmul(F, G.reshape(N, 2 * n, nu)).reshape(-1, nu)
        Pu = self.Pu
        np.matmul(TV.T, TV, out=Pu)
        diagonal = np.arange(nu)
        Pu[diagonal, diagonal] += cost.P_u_diag_scaled
        if cost.rate_weighted:
            off = diagonal[: nu - n]
            Pu[off, off + n] += cost.P_u_off_scaled
            Pu[off + n, off] += cost.P_u_off_scaled
        self._G_valid = True

    def _shift_condensed(self, back: int = 0) -> None:
        """G and its Hessian moved on by one stage after the nominal was (their windows advance, one
        new stage of products, instead of the O(N³) recursion): along a shifted nominal the condensed
        matrices are the old ones without their first stage and input, plus one new last stage,
        whose linearisation now sits ``back`` stages before the end when several shifts are pending."""
        cost = self.cost
        n, N, lin = self.n, self.N, self.lin
        nu = n * N
        r = 2 * n
        nx = r * N
        for window in (self._G, self._P, self._T):  # the new last block column of G and T is zero
            window.shift()  # above their last block row (never written)
        G, Pu, T = self.G, self.Pu, self._T.view
        A_last = lin.A[N - 1 - back]
        if N > 1:
            np.matmul(A_last, G[nx - 2 * r : nx - r, : nu - n], out=G[nx - r :, : nu - n])
            np.matmul(A_last, T[nx - 2 * r : nx - r, : nx - r], out=T[nx - r :, : nx - r])
        G[nx - r :, nu - n :] = lin.B[N - 1 - back]
        T[nx - r :, nx - r :] = A_last
        self._G.mirror(N - 1)
        self._T.mirror(N - 1)
        Pu[nu - n :, :] = 0.0
        Pu[:, nu - n :] = 0.0
        F_last = self._F[-1]
        F_last[: self.task_rows, :n] = lin.J[N - back] * cost.sqrt_w2_scaled[:, None]
        TV_last = F_last @ G[nx - r :]
        Pu += np.matmul(TV_last.T, TV_last, out=self._outer)  # one buffer, reused: it stays in cache
        if cost.torque_weighted:
            last = np.arange(nu - n, nu)
            Pu[last, last] += cost.P_u_diag_scaled[last]
            if cost.rate_weighted and N > 1:  # the old last stage gains its second difference
                before = last - n
                Pu[before, before] += cost.Q_r2_scaled
                Pu[before, last] += cost.P_u_off_scaled[-n:]
                Pu[last, before] += cost.P_u_off_scaled[-n:]

    def _condense_free(self, x0: np.ndarray) -> None:
        """The states the nominal torques give from x0: the nominal's, plus the transitions of the
        deviation x0 − x̂_0 (the model is exact on the nominal, eq. 19)."""
        n, N = self.n, self.N
        delta0 = x0 - self.lin.x[0]
        np.matmul(self._T.view[:, : 2 * n], delta0, out=self.x_free.reshape(-1))
        self.x_free += self.lin.x[1 : N + 1]
        self._condensed_at = x0.copy()

    def build(self, x0: np.ndarray, tick: TickTerms) -> None:
        """The QP in the deviation δ from the nominal torques z̄: x_{1..N} = x_free + G δ, so the
        state rows are bounds minus x_free, and the gradient is Gᵀ (the state cost's gradient at
        x_free) + 2 Q_u z̄ — all scaled as the Hessian (``build_qp``)."""
        cost = self.cost
        n, N, qp = self.n, self.N, self.qp
        self._condense(x0)
        self.z_bar = z_bar = self.lin.u[:N].reshape(-1).copy()
        xs = self.x_free
        P_q, lin_q = self.task_terms()
        g = np.empty((N, 2 * n))
        g[:, :n] = np.matmul(P_q, xs[:, :n, None])[:, :, 0] + lin_q
        target = tick.damping_target
        g[:, n:] = 2.0 * cost.Q_d * (xs[:, n:] if target is None else xs[:, n:] - target)
        g *= cost.cost_scale
        np.matmul(self.G.T, g.reshape(-1), out=qp.q)
        if cost.torque_weighted:  # the torque terms' gradient at δ = 0 (the deviation term's is zero)
            u_bar = z_bar.reshape(N, n)
            grad = cost.Q_u2_scaled * u_bar
            if cost.rate_weighted:
                w = np.empty((N, n))
                w[0] = u_bar[0] - tick.tau_prev
                np.subtract(u_bar[1:], u_bar[:-1], out=w[1:])
                w *= cost.Q_r2_scaled
                rho = tick.rate_reference
                if rho is not None:
                    w -= cost.cost_scale * rho
                grad += w
                grad[:-1] -= w[1:]
            qp.q += grad.reshape(-1)
        lo_x, hi_x = tick.state_lo, tick.state_hi
        np.subtract(lo_x.reshape(-1), xs.reshape(-1), out=qp.l)
        np.subtract(hi_x.reshape(-1), xs.reshape(-1), out=qp.u)
        np.subtract(-self.u_max_all, z_bar, out=qp.lb)
        np.subtract(self.u_max_all, z_bar, out=qp.ub)
        qp.set_hessian_dense(self.Pu)
        qp.set_constraints_dense(self.G)

    def unpack(self, delta: np.ndarray, x0: np.ndarray, G_delta: np.ndarray | None = None):
        """``G_delta``: G δ where the solver computed it, else None."""
        N, n = self.N, self.n
        z = self.z_bar + delta
        if self._condensed_at is None or not (self._condensed_at == x0).all():
            self._condense(x0)
            G_delta = None  # of another condensing
        if G_delta is None:
            G_delta = self.G @ delta
        return self.x_free + G_delta.reshape(N, 2 * n), z.reshape(N, n)

    def rolled_out(self) -> None:
        self._G_valid = False
        self._pending_shifts = 0

    def shifted(self) -> None:
        self._pending_shifts += 1  # the condensed matrices follow when the QP is built


FORMS = {"sparse": SparseForm, "condensed": CondensedForm, "stagewise": StagewiseForm}
