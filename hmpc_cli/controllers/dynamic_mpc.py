"""Dynamic MPC (paper Sec. III, eq. 11–26) for torque-controlled robots.

State x = [q; q̇], input u = joint torque. The nominal is the hierarchical OSC rolled out with the
model's forward dynamics, by the same Euler step as the linearisation. Along it the dynamics are
linearised with Pinocchio's analytical ABA derivatives and discretised, by default semi-implicitly
as the simulator integrates (q̇_{k+1} = q̇_k + dt q̈_k, q_{k+1} = q_k + dt q̇_{k+1}: the torque reaches
the position in the same step), or explicitly as the paper's eq. (19) (``discretization:
explicit``: A_k = I + dt ∂f/∂x, B_k = dt ∂f/∂u; the plan then sees each torque one tick late, and a
feedback MPC re-planning from the measured state rang at the sampling rate). Either way
r_k = x̂_{k+1} − A_k x̂_k − B_k û_k, so the model is exact on the nominal. A shifted nominal needs
fresh derivatives for its new last stage only.

Cost: Σ_{s=1..N} ‖ρ_s + Ĵ_s (q̂_s − q_s)‖²_W + q̇_sᵀ Q_d q̇_s + (q_s − q̂_s)ᵀ Q_p (q_s − q̂_s)
+ Σ_{s=0..N−1} u_sᵀ Q_u u_s
+ (u_s − û_s)ᵀ Q_n (u_s − û_s) + (u_s − u_{s−1})ᵀ Q_r (u_s − u_{s−1}), with Ĵ_s the stacked task
Jacobians at the nominal (each task's own by default; the projected J^(j|pre) of the nominal OSC
with ``task_jacobians: projected``), ρ_s the nominal's task residual (kept only with
``keep_residual``), û the nominal's OSC torques and u_{−1} the torque applied at the last tick.
Q_p (``nominal_position_weight``, small) is not the paper's: the task rows see only the task space,
so on a redundant arm nothing else holds the plan's null space to the nominal's, and the plan's
self-motion, unstable under gravity, drifted away from the nominal's (which the nominal OSC damps).
Q_d is read, by default, on the paper's normalised-time velocity σ q̇ (eq. 14, σ = N dt): taken
on q̇ in rad/s, the paper's Q_d = 1e-4 outweighs Q_e = 10 so much that each plan slows the motion
by ~10 % and the lag compounds tick after tick (``normalized_time: false`` takes it literally).
Constraints: dynamics, |u| ≤ ``torque_limit_margin`` × limit, joint position and velocity limits,
and the terminal box once the horizon reaches the end of the trajectory.

Two formulations of the same QP: ``sparse`` keeps x_{k+1} = A_k x_k + B_k u_k + r_k as stage-wise
equalities over z = [x_1..x_N, u_0..u_{N−1}] (banded KKT, time linear in N, fixed patterns, values
written in place); ``condensed`` eliminates the states as the paper's eq. (20)–(23) (dense in u).

Output: τ = u_0 + K_p (q_plan − q) + K_d (q̇_plan − q̇) (the joint impedance loop on the plan's
present state, gains ``joint_impedance``; zero with ``anchor: measured``, where the plan starts at
the measured state), clipped at the torque limits, so the demanded torque never exceeds them; a
``torque_limit_margin`` below 1 leaves the feedback room inside the limits. A tick whose QP is not
solved uses the previous plan's next torque (else the nominal's, clipped) and is counted.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import sparse

from hmpc_cli.config import DynamicMpcConfig, JointImpedanceConfig, OscConfig, TaskConfig
from hmpc_cli.controllers.base import Command, PlanBuffer, RobotState, StepStats, mark_fallback
from hmpc_cli.controllers.kinematic_mpc import per_joint
from hmpc_cli.controllers.osc import Osc
from hmpc_cli.qp import INFINITY, QpData, QpSolver, StageQp
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference


class Linearisation:
    """The nominal over stages 0..N and its discrete linear model, kept in arrays that shift."""

    def __init__(self, N: int, n: int, task_rows: int) -> None:
        self.x = np.zeros((N + 1, 2 * n))
        self.u = np.zeros((N + 1, n))
        self.A = np.zeros((N + 1, 2 * n, 2 * n))
        self.B = np.zeros((N + 1, 2 * n, n))
        self.r = np.zeros((N + 1, 2 * n))
        self.J = np.zeros((N + 1, task_rows, n))
        self.residual = np.zeros((N + 1, task_rows))
        self.P_q = np.zeros((N + 1, n, n))  # the stage's task cost: q-block of P and linear term
        self.lin_q = np.zeros((N + 1, n))

    def shift(self) -> None:
        for a in (self.x, self.u, self.A, self.B, self.r, self.J, self.residual, self.P_q, self.lin_q):
            a[:-1] = a[1:]


class SlidingWindow:
    """A matrix of N×N blocks that moves on by one block — loses its first block row and column,
    gains a last of each — without copying: it is a view into a buffer of ``CAPACITY`` times its
    size in each direction, whose window advances one block per shift and goes back to the
    buffer's start once it reaches the end (every (CAPACITY − 1)·N shifts). Entries of the buffer
    never written stay zero, so a block triangular matrix keeps its zero blocks when only its lower
    blocks are written; the buffer's pages are touched only as the window reaches them.

    Going back copies the window to the buffer's start (~0.1 ms for the condensed MPC's matrices
    at N = 20), unless the matrix is ``mirrored``: one whose block rows, once written, never change
    (G, the transitions) has each row that lies in the buffer's last N block rows written to its
    place after the wrap as well, as it is written (``mirror``), so going back is free."""

    CAPACITY = 4  # ≥ 3: the mirrored rows then lie outside every window before the wrap

    def __init__(self, blocks: int, row_block: int, col_block: int, mirrored: bool = False) -> None:
        self.blocks, self.row_block, self.col_block = blocks, row_block, col_block
        self.mirrored = mirrored
        size = self.CAPACITY * blocks
        self.buffer = np.zeros((size * row_block, size * col_block))
        self.end = (self.CAPACITY - 1) * blocks  # the last offset
        self.offset = 0
        self.view = self._view()

    def _view(self) -> np.ndarray:
        o, N = self.offset, self.blocks
        return self.buffer[o * self.row_block : (o + N) * self.row_block, o * self.col_block : (o + N) * self.col_block]

    def mirror(self, first: int = 0) -> None:
        """Copy the window's block rows from ``first`` on, where they lie in the buffer's last N block
        rows, to where the window finds them after the wrap (their blocks from column ``end`` on)."""
        o, N, end, rb, cb = self.offset, self.blocks, self.end, self.row_block, self.col_block
        top = max(o + first, end)
        if top < o + N:
            self.buffer[(top - end) * rb : (o + N - end) * rb, : (o + N - end) * cb] = self.buffer[
                top * rb : (o + N) * rb, end * cb : (o + N) * cb
            ]

    def shift(self) -> None:
        N = self.blocks
        if self.offset == self.end:  # at the end: back to the start (the regions do not overlap)
            if not self.mirrored:
                self.buffer[: N * self.row_block, : N * self.col_block] = self.view
            self.offset = 0
        self.offset += 1
        self.view = self._view()


class DynamicMpc:
    mode = "torque"

    def __init__(
        self,
        name: str,
        config: DynamicMpcConfig,
        tasks: list[TaskConfig],
        model: RobotModel,
        reference: Reference,
        limits: JointLimits,
        impedance: JointImpedanceConfig,
        dt_s: float,
        end_index: int,
    ) -> None:
        self.name = name
        self.config = config
        self.model = model
        self.dt = dt_s
        self.end_index = end_index
        self.n = n = model.n
        self.N = N = config.horizon
        nominal = OscConfig(svd_threshold=config.svd_threshold, null_space_damping=config.null_space_damping)
        self.osc = Osc(f"{name}/nominal", nominal, tasks, model, reference)
        self.reference_length = len(reference)
        self.w = np.repeat([t.mpc_weight for t in tasks], 3)
        self.lin = Linearisation(N, n, 3 * len(tasks))
        self.nominal_step = 0
        sigma = N * dt_s if config.normalized_time else 1.0
        self.Q_d = per_joint(config.damping_weight, n) * sigma**2
        self.Q_p = per_joint(config.nominal_position_weight, n)  # on q_s − q̂_s
        self._posture_weighted = bool(np.any(self.Q_p))
        self.Q_u = per_joint(config.torque_weight, n)
        self.Q_r = per_joint(config.torque_rate_weight, n)  # on u_k − u_{k−1}
        self.Q_n = per_joint(config.nominal_torque_weight, n)  # on u_k − û_k
        self.semi_implicit = config.discretization == "semi_implicit"
        self.full_jacobians = config.task_jacobians == "full"
        self.tau_prev = np.zeros(n)  # the torque applied at the last tick (u_{−1} of the rate term)
        self.kp = np.asarray(impedance.kp, float)
        self.kd = np.asarray(impedance.kd, float)
        self.tau_max = limits.torque_nm.copy()
        self.u_max = config.torque_limit_margin * limits.torque_nm
        self.x_lo = np.concatenate(
            [np.clip(limits.lower_rad, -INFINITY, INFINITY), -config.velocity_limit_margin * limits.velocity_rad_s]
        )
        self.x_hi = np.concatenate(
            [np.clip(limits.upper_rad, -INFINITY, INFINITY), config.velocity_limit_margin * limits.velocity_rad_s]
        )
        self._A_const = np.eye(2 * n)
        self._A_const[:n, n:] += dt_s * np.eye(n)
        self._dt_eye = dt_s * np.eye(n)
        # per-tick constants, tiled once
        self.P_dq_diag = np.tile(2.0 * self.Q_d, N)
        self.P_u_diag = np.tile(2.0 * (self.Q_u + self.Q_n), N)
        # the rate term Σ_k (u_k − u_{k−1})ᵀ Q_r (u_k − u_{k−1}), u_{−1} the last applied torque: its
        # Hessian has 4 Q_r on each stage's diagonal (two differences meet there), 2 Q_r on the last
        # stage's (one), and −2 Q_r between neighbours
        rate_diag = np.tile(4.0 * self.Q_r, N)
        rate_diag[-n:] = 2.0 * self.Q_r
        self.P_u_diag = self.P_u_diag + rate_diag
        self.P_u_off = np.tile(-2.0 * self.Q_r, max(N - 1, 0))  # between u_k and u_{k+1}
        self.u_max_all = np.tile(self.u_max, N)
        self.x_lo_all = np.tile(self.x_lo, (N, 1))
        self.x_hi_all = np.tile(self.x_hi, (N, 1))
        self.sqrt_w2 = np.sqrt(2.0 * self.w)
        self.sqrt_qd2 = np.sqrt(2.0 * self.Q_d)
        # the QP's objective is scaled by 1/dt² (``build_qp``); the condensed Hessian is kept scaled
        self.cost_scale = 1.0 / dt_s**2
        self._sqrt_w2_scaled = self.sqrt_w2 * np.sqrt(self.cost_scale)
        self._P_u_diag_scaled = self.P_u_diag * self.cost_scale
        self._P_u_off_scaled = self.P_u_off * self.cost_scale
        self._Q_u2_scaled = 2.0 * self.Q_u * self.cost_scale
        self._Q_r2_scaled = 2.0 * self.Q_r * self.cost_scale
        self._rate_weighted = bool(np.any(self.Q_r))
        # the paper's Q_u = 0 and no rate or deviation weight: no torque terms to add
        self._torque_weighted = bool(np.any(self.Q_u) or np.any(self.Q_n) or self._rate_weighted)
        if config.formulation == "sparse":
            self._setup_sparse()
        elif config.formulation == "stagewise":
            self._setup_stagewise()
        else:
            self._setup_condensed()
        self.solver = QpSolver(self.qp, config.solver, tolerance=config.solver_tolerance, **config.solver_settings)
        self.plans = PlanBuffer((N, 2 * n), (N, n))
        self.delay = config.delay_compensation_steps
        self._in_flight: list[np.ndarray] = []  # the torques sent and not yet acting (delay compensation)
        self.anchor = np.zeros(2 * n)
        self._linearisation_s = 0.0
        self.last_stats = StepStats()

    # -- nominal and linearisation ---------------------------------------------------------------
    def _stage(self, s: int, k: int, x: np.ndarray) -> np.ndarray:
        """OSC and the linear model at x for reference index k into stage s; returns the next
        nominal state (explicit Euler on the model)."""
        n, dt, lin = self.n, self.dt, self.lin
        k = min(k, self.reference_length - 1)
        q, dq = x[:n], x[n:]
        u = self.osc.compute_torque(k, q, dq)
        lin.x[s] = x
        lin.u[s] = u
        J = lin.J[s]
        if self.full_jacobians:
            J[:] = self.model.J[self.osc.stack.stacked_rows]
        else:
            for j, J_pre in enumerate(self.osc.projected):
                J[3 * j : 3 * j + 3] = J_pre
        lin.residual[s] = self.osc.stack.error  # the tasks' errors, stacked
        self._stage_task_terms(s)
        t0 = time.perf_counter()
        ddq_dq, ddq_dv, M_inv = self.model.forward_dynamics_derivatives(q, dq, u)
        ddq = self.model.data.ddq
        A = lin.A[s]
        A[:] = self._A_const  # I + dt [[0, I], [0, 0]]
        A[n:, :n] = dt * ddq_dq
        A[n:, n:] += dt * ddq_dv
        B = lin.B[s]
        B[n:] = dt * M_inv
        x_next = x.copy()
        x_next[n:] += dt * ddq
        if self.semi_implicit:  # q_{k+1} = q_k + dt q̇_{k+1}: the position rows are dt × the velocity rows
            A[:n] += dt * A[n:]
            A[:n, n:] -= self._dt_eye  # [I + dt² ∂q̈/∂q, dt I + dt² ∂q̈/∂q̇]
            B[:n] = dt * B[n:]
            x_next[:n] += dt * x_next[n:]
            lin.r[s] = x_next - A @ x - B @ u
        else:  # the upper half of B stays zero
            x_next[:n] += dt * dq
            lin.r[s] = x_next - A @ x
            lin.r[s, n:] -= B[n:] @ u
        self._linearisation_s += time.perf_counter() - t0
        return x_next

    def rollout_fresh(self, i: int, x: np.ndarray) -> None:
        self._G_valid = False
        self._pending_shifts = 0
        for s in range(self.N + 1):
            x = self._stage(s, i + s, x)
        self._x_after = x
        self.nominal_step = i

    def advance_nominal(self, i: int) -> None:
        while self.nominal_step < i:
            self.lin.shift()
            self.nominal_step += 1
            self._x_after = self._stage(self.N, self.nominal_step + self.N, self._x_after)
            self._pending_shifts += 1  # the condensed matrices follow when the QP is built

    # -- sparse QP: z = [x_1..x_N, u_0..u_{N-1}] ------------------------------------------------------
    def _setup_sparse(self) -> None:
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
        if self._rate_weighted:  # the rate term couples neighbouring stages' torques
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
        self.Pu_off_pos = qp.positions("P", u_idx[:-n], u_idx[n:]) if self._rate_weighted else None
        diag_q = (offsets[:, None] + np.arange(n)).ravel()
        self.Pq_diag_pos = qp.positions("P", diag_q, diag_q)

    def _build_sparse(self, x0: np.ndarray) -> None:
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
        P_q, lin_q = self._task_terms()
        qp.P_data[:] = 0.0
        qp.P_data[self.Pq_pos] = P_q[:, self.Pq_rows, self.Pq_cols]
        qp.P_data[self.Pdq_pos] = self.P_dq_diag
        qp.P_data[self.Pu_pos] = self.P_u_diag
        if self.Pu_off_pos is not None:
            qp.P_data[self.Pu_off_pos] = self.P_u_off
        qp.q[:] = 0.0
        qx = qp.q[:nx].reshape(N, 2 * n)
        qx[:, :n] = lin_q
        if self._torque_weighted:  # deviation from the nominal torques, and the rate from the last applied
            qu = qp.q[nx:].reshape(N, n)
            qu[:] = -2.0 * self.Q_n * lin.u[:N]
            qu[0] -= 2.0 * self.Q_r * self.tau_prev
        # bounds on z
        lo_x, hi_x = self._state_bounds()
        qp.lb[:nx] = lo_x.reshape(-1)
        qp.ub[:nx] = hi_x.reshape(-1)
        qp.lb[nx:] = -self.u_max_all
        qp.ub[nx:] = self.u_max_all

    # -- stage-wise QP (solver: riccati): per-stage matrices, the rate term as an augmented state ---------
    def _setup_stagewise(self) -> None:
        """The state of the stage-wise QP is x = [q; q̇] and, with a torque-rate weight, w = u_{k−1}
        (w_{k+1} = u_k, w_0 the torque applied at the last tick), so that (u_k − w_k)ᵀ Q_r (u_k − w_k)
        is a stage cost (its cross term in S). The constant parts are written once; each tick writes
        the nominal's A_k, B_k, r_k, the task blocks and the bounds (``_build_stagewise``)."""
        n, N, c = self.n, self.N, self.cost_scale
        nw = n if self._rate_weighted else 0
        self.nz = N * (3 * n + nw)
        qp = self.qp = StageQp(N, 2 * n + nw, n)
        qp.R[:] = np.diag(2.0 * (self.Q_u + self.Q_n + self.Q_r) * c)
        qp.Q[1:, n : 2 * n, n : 2 * n] = np.diag(2.0 * self.Q_d * c)
        if nw:
            qp.B[:, 2 * n :, :] = np.eye(n)  # w_{k+1} = u_k (A's w rows and columns stay zero)
            qp.S[:, :, 2 * n :] = np.diag(-2.0 * self.Q_r * c)
            qp.Q[1:N, 2 * n :, 2 * n :] = np.diag(2.0 * self.Q_r * c)  # x_N has no next torque
        self._stage_centre = np.zeros((N + 1, qp.nx))  # the nominal's x̄_k (and w̄_k), recentred on

    def _build_stagewise(self, x0: np.ndarray) -> None:
        """The QP in x and u, then recentred on the nominal (``StageQp.recentre``: its unknowns are
        the deviations from the nominal's states, torques and, for the rate term, previous torques,
        as the other formulations' δ)."""
        n, N, lin, qp, c = self.n, self.N, self.lin, self.qp, self.cost_scale
        qp.A[:, : 2 * n, : 2 * n] = lin.A[:N]
        qp.B[:, : 2 * n, :] = lin.B[:N]
        qp.b[:] = 0.0
        qp.b[:, : 2 * n] = lin.r[:N]
        P_q, lin_q = self._task_terms()
        np.multiply(P_q, c, out=qp.Q[1:, :n, :n])
        qp.q[:] = 0.0
        np.multiply(lin_q, c, out=qp.q[1:, :n])
        np.multiply(lin.u[:N], -2.0 * self.Q_n * c, out=qp.r)
        x_bar = self._stage_centre
        x_bar[:, : 2 * n] = lin.x
        qp.x0[: 2 * n] = x0
        if qp.nx > 2 * n:
            qp.x0[2 * n :] = self.tau_prev
            x_bar[0, 2 * n :] = self.tau_prev
            x_bar[1:, 2 * n :] = lin.u[:N]
        lo_x, hi_x = self._state_bounds()
        qp.lx[1:, : 2 * n] = lo_x
        qp.ux[1:, : 2 * n] = hi_x
        qp.lu[:] = -self.u_max
        qp.uu[:] = self.u_max
        qp.recentre(x_bar, lin.u[:N])
        self.z_bar = None

    # -- condensed QP: decision u_0..u_{N-1}, x = G u + h --------------------------------------------
    def _setup_condensed(self) -> None:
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
        self.task_rows = m = self.w.size
        rows = m + n + (n if self._posture_weighted else 0)
        self._F = np.zeros((N, rows, 2 * n))
        self._F[:, m : m + n, n:] = np.diag(self.sqrt_qd2 * np.sqrt(self.cost_scale))
        if self._posture_weighted:
            self._F[:, m + n :, :n] = np.diag(np.sqrt(2.0 * self.Q_p * self.cost_scale))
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
        F[:, : self.task_rows, :n] = lin.J[1 : N + 1] * self._sqrt_w2_scaled[None, :, None]
        TV = np.matmul(F, G.reshape(N, 2 * n, nu)).reshape(-1, nu)
        Pu = self.Pu
        np.matmul(TV.T, TV, out=Pu)
        diagonal = np.arange(nu)
        Pu[diagonal, diagonal] += self._P_u_diag_scaled
        if self._rate_weighted:
            off = diagonal[: nu - n]
            Pu[off, off + n] += self._P_u_off_scaled
            Pu[off + n, off] += self._P_u_off_scaled
        self._G_valid = True

    def _shift_condensed(self, back: int = 0) -> None:
        """G and its Hessian moved on by one stage after the nominal was (their windows advance, one
        new stage of products, instead of the O(N³) recursion): along a shifted nominal the condensed
        matrices are the old ones without their first stage and input, plus one new last stage,
        whose linearisation now sits ``back`` stages before the end when several shifts are pending."""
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
        F_last[: self.task_rows, :n] = lin.J[N - back] * self._sqrt_w2_scaled[:, None]
        TV_last = F_last @ G[nx - r :]
        Pu += np.matmul(TV_last.T, TV_last, out=self._outer)  # one buffer, reused: it stays in cache
        if self._torque_weighted:
            last = np.arange(nu - n, nu)
            Pu[last, last] += self._P_u_diag_scaled[last]
            if self._rate_weighted and N > 1:  # the old last stage gains its second difference
                before = last - n
                Pu[before, before] += self._Q_r2_scaled
                Pu[before, last] += self._P_u_off_scaled[-n:]
                Pu[last, before] += self._P_u_off_scaled[-n:]

    def _condense_free(self, x0: np.ndarray) -> None:
        """The states the nominal torques give from x0: the nominal's, plus the transitions of the
        deviation x0 − x̂_0 (the model is exact on the nominal, eq. 19)."""
        n, N = self.n, self.N
        delta0 = x0 - self.lin.x[0]
        np.matmul(self._T.view[:, : 2 * n], delta0, out=self.x_free.reshape(-1))
        self.x_free += self.lin.x[1 : N + 1]
        self._condensed_at = x0.copy()

    def _build_condensed(self, x0: np.ndarray) -> None:
        """The QP in the deviation δ from the nominal torques z̄: x_{1..N} = x_free + G δ, so the
        state rows are bounds minus x_free, and the gradient is Gᵀ (the state cost's gradient at
        x_free) + 2 Q_u z̄ — all scaled as the Hessian (``build_qp``)."""
        n, N, qp = self.n, self.N, self.qp
        self._condense(x0)
        self.z_bar = z_bar = self.lin.u[:N].reshape(-1).copy()
        xs = self.x_free
        P_q, lin_q = self._task_terms()
        g = np.empty((N, 2 * n))
        g[:, :n] = np.matmul(P_q, xs[:, :n, None])[:, :, 0] + lin_q
        g[:, n:] = 2.0 * self.Q_d * xs[:, n:]
        g *= self.cost_scale
        np.matmul(self.G.T, g.reshape(-1), out=qp.q)
        if self._torque_weighted:  # the torque terms' gradient at δ = 0 (the deviation term's is zero)
            u_bar = z_bar.reshape(N, n)
            grad = self._Q_u2_scaled * u_bar
            if self._rate_weighted:
                w = np.empty((N, n))
                w[0] = u_bar[0] - self.tau_prev
                np.subtract(u_bar[1:], u_bar[:-1], out=w[1:])
                w *= self._Q_r2_scaled
                grad += w
                grad[:-1] -= w[1:]
            qp.q += grad.reshape(-1)
        lo_x, hi_x = self._state_bounds()
        np.subtract(lo_x.reshape(-1), xs.reshape(-1), out=qp.l)
        np.subtract(hi_x.reshape(-1), xs.reshape(-1), out=qp.u)
        np.subtract(-self.u_max_all, z_bar, out=qp.lb)
        np.subtract(self.u_max_all, z_bar, out=qp.ub)
        qp.set_hessian_dense(self.Pu)
        qp.set_constraints_dense(self.G)

    # -- shared pieces ------------------------------------------------------------------------------
    def _stage_task_terms(self, s: int) -> None:
        """Stage s's q-block of P (2 ĴᵀWĴ) and the q part of the linear term, kept with the nominal
        (they depend on it alone, so a shifted nominal computes them for its new stage only)."""
        lin = self.lin
        J = lin.J[s]
        WJ = J * self.w[:, None]
        lin.P_q[s] = 2.0 * (J.T @ WJ)
        q_hat = lin.x[s, : self.n]
        target = J @ q_hat
        if self.config.keep_residual:
            target = target + lin.residual[s]
        lin.lin_q[s] = -2.0 * (WJ.T @ target)
        if self._posture_weighted:  # (q_s − q̂_s)ᵀ Q_p (q_s − q̂_s)
            lin.P_q[s].flat[:: self.n + 1] += 2.0 * self.Q_p  # its diagonal
            lin.lin_q[s] -= 2.0 * self.Q_p * q_hat

    def _task_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per stage s = 1..N: the q-block of P and the q part of the linear term."""
        return self.lin.P_q[1 : self.N + 1], self.lin.lin_q[1 : self.N + 1]

    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The state bounds of stages 1..N (the terminal box on the last when it is active): to be
        read only, as without the box they are the controller's own constant arrays."""
        N, n = self.N, self.n
        if not self.terminal_box_active(self.nominal_step):
            return self.x_lo_all, self.x_hi_all
        lo = self.x_lo_all.copy()
        hi = self.x_hi_all.copy()
        x_hat = self.lin.x[N]
        eps = np.concatenate(
            [
                np.full(n, self.config.terminal_position_tolerance_rad),
                np.full(n, self.config.terminal_velocity_tolerance_rad_s),
            ]
        )
        lo[-1] = np.maximum(lo[-1], x_hat - eps)
        hi[-1] = np.minimum(hi[-1], x_hat + eps)
        return lo, hi

    def terminal_box_active(self, i: int) -> bool:
        return i + self.N >= self.end_index

    @property
    def plan_x(self) -> np.ndarray:
        """The last solved plan's states x_1..x_N (moved on by any fallback since)."""
        return self.plans.arrays[0]

    @property
    def plan_u(self) -> np.ndarray:
        """The last solved plan's torques u_0..u_{N-1}."""
        return self.plans.arrays[1]

    def build_qp(self, x0: np.ndarray) -> QpData:
        """Write the QP for the present state x0 from the current nominal (no solve).

        The QP's unknown is the deviation δ = z − z̄ from the nominal z̄ (its states and OSC torques),
        and its objective is scaled by 1/dt²: neither changes the minimiser, but a torque acts on
        the positions only through dt², so with Q_u = 0 the Hessian is nearly singular in u and the
        solvers' own regularisation then pulls towards the nominal torque rather than towards zero,
        and the costs stay above the solvers' tolerances."""
        N, qp = self.N, self.qp
        if self.config.formulation == "condensed":
            self._build_condensed(x0)  # written in δ directly
            return qp
        if self.config.formulation == "stagewise":
            self._build_stagewise(x0)  # in x and u themselves (an interior point starts inside the box)
            return qp
        self._build_sparse(x0)
        self.z_bar = np.concatenate([self.lin.x[1 : N + 1].reshape(-1), self.lin.u[:N].reshape(-1)])
        qp.P_data *= self.cost_scale
        qp.q *= self.cost_scale
        qp.q += qp.hessian_times(self.z_bar)
        Cz = qp.constraints_times(self.z_bar)
        qp.l -= Cz
        qp.u -= Cz
        qp.lb -= self.z_bar
        qp.ub -= self.z_bar
        qp.u[qp.equality_rows] = qp.l[qp.equality_rows]  # keep equalities bit-identical
        return qp

    def unpack(
        self, delta: np.ndarray, x0: np.ndarray, G_delta: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(states x_1..x_N, torques u_0..u_{N-1}) of a QP solution δ (condensed: ``G_delta`` is
        G δ where the solver computed it, else None)."""
        n, N = self.n, self.N
        if self.config.formulation == "stagewise":  # δ of [x_1..x_N (with w), u_0..u_{N−1}]
            nx = self.qp.nx
            xs = delta[: N * nx].reshape(N, nx)[:, : 2 * n] + self._stage_centre[1:, : 2 * n]
            return xs, delta[N * nx :].reshape(N, n) + self.lin.u[:N]
        z = self.z_bar + delta
        if self.config.formulation == "sparse":
            return z[: 2 * n * N].reshape(N, 2 * n), z[2 * n * N :].reshape(N, n)
        if self._condensed_at is None or not (self._condensed_at == x0).all():
            self._condense(x0)
            G_delta = None  # of another condensing
        if G_delta is None:
            G_delta = self.G @ delta
        return self.x_free + G_delta.reshape(N, 2 * n), z.reshape(N, n)

    # -- the controller interface -------------------------------------------------------------------
    def _predicted(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state ``delay`` ticks ahead: the model's semi-implicit Euler step (the simulator's) under
        the torques still in flight, oldest first."""
        dt = self.dt
        for tau in self._in_flight:
            dq = dq + dt * self.model.forward_dynamics(q, dq, tau)
            q = q + dt * dq
        return q, dq

    def reset(self, state: RobotState) -> None:
        # before the first command the drive holds the robot: the torques in flight are its gravity torque
        self._in_flight = [np.clip(self.model.gravity(state.q), -self.tau_max, self.tau_max)] * self.delay
        self.anchor = np.concatenate([state.q, state.dq])
        self.rollout_fresh(0, self.anchor)
        self.tau_prev = np.clip(self.lin.u[0], -self.tau_max, self.tau_max)
        self.plans.left = 0
        self.last_stats = StepStats()

    def compute(self, t: float, state: RobotState) -> Command:
        n = self.n
        if self.delay:  # plan for the tick this torque will act at, from the state predicted for it
            q_pred, dq_pred = self._predicted(state.q, state.dq)
            state = RobotState(q_pred, dq_pred)
            t = t + self.delay * self.dt
        i = self.osc.stack.index(t)
        measured = np.concatenate([state.q, state.dq])
        x0 = self.anchor if self.config.anchor == "command" else measured
        if np.abs(x0[:n] - state.q).max() > self.config.anchor_tolerance_rad:
            x0 = measured
        t0 = time.perf_counter()
        self._linearisation_s = 0.0
        rolled = self.config.nominal == "fresh"
        if not rolled:
            self.advance_nominal(i)
            drift = np.abs(self.lin.x[0, :n] - x0[:n]).max()
            # a nominal gone non-finite (NaN drift, or its newest state) is rolled out afresh as well
            rolled = not (drift <= self.config.reanchor_tolerance_rad and np.isfinite(self._x_after).all())
        if rolled:
            self.rollout_fresh(i, x0)
        t1 = time.perf_counter()
        self.build_qp(x0)
        self.last_x0 = x0
        t2 = time.perf_counter()
        result = self.solver.solve()
        t3 = time.perf_counter()
        stats = StepStats(status=result.status, iterations=result.iterations, solve_time_s=result.solve_time_s)
        stats.nominal_rollout = rolled
        if result.solved:
            xs, us = self.unpack(result.x, x0, result.Cx)  # new arrays: their rows serve as they are
            self.plans.store(xs, us)
            x1, u0 = xs[0], us[0]
        else:
            used_plan = self.plans.advance()
            if used_plan:
                x1, u0 = self.plans.first()
            else:
                u0 = np.clip(self.lin.u[0], -self.u_max, self.u_max)
                x1 = self.lin.x[1].copy()
            mark_fallback(stats, used_plan)
        tau = u0 + self.kp * (x0[:n] - state.q) + self.kd * (x0[n:] - state.dq)
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        self.tau_prev = tau
        if self.delay:
            self._in_flight = [*self._in_flight[1:], tau]
        self.anchor = x1
        stats.timings_s = {
            "nominal": t1 - t0 - self._linearisation_s,
            "linearization": self._linearisation_s,
            "build": t2 - t1,
            "solve": t3 - t2,
        }
        self.last_stats = stats
        return Command(tau=tau, q_nominal=self.lin.x[1, :n].copy())
