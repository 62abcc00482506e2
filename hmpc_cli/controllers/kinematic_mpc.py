"""Kinematic MPC (paper Sec. II, eq. 1–7) for position-controlled robots.

Decision: the joint positions x_s = q_{i+s}, s = 1..N, of the next N ticks. The measured state
fixes q_i and q_{i−1} = q_i − dt q̇_i, so the finite-difference velocity (x_s − x_{s−1})/dt and
acceleration (x_s − 2x_{s−1} + x_{s−2})/dt² are affine in x (eq. 1, 3). Cost, per stage:

    ‖ρ_s + Ĵ_s (q̂_s − x_s)‖²_W  +  ‖q̇_s‖²_{Q_d}  +  ‖q̈_s‖²_{Q_a}

with q̂ the nominal (hierarchical IK rolled out along the reference), Ĵ_s the stacked projected
Jacobians J^(j|pre) of the nominal at stage s (the hierarchy carries into the MPC; each task's own
Jacobian with ``task_jacobians: full``), W one weight per task (``mpc_weight``), and ρ_s the
nominal's own task error, kept only with ``keep_residual`` (the paper's eq. 5 drops it). Q_d is read,
by default, on the normalised-time velocity σ q̇, σ = N dt, as the dynamic MPC reads it
(``normalized_time``): on q̇ in rad/s the paper's Q_d outweighs Q_e on millimetre errors and drags
every plan behind its nominal. Constraints: joint position limits and finite-difference velocity limits
(times ``velocity_limit_margin``) on every stage, and, once the horizon reaches the end of the
trajectory, the terminal box |x_N − q̂_N| ≤ ε_q, |q̇_N − q̂̇_N| ≤ ε_v on the last stage.

``formulation: stagewise`` (for ``solver: riccati``) poses the same problem stage-wise: state
z_k = (q_k, v_{k−1}), input the finite-difference velocity v_k = (q_{k+1} − q_k)/dt, so that
q_{k+1} = q_k + dt v_k, the velocity limits are boxes on the inputs, the acceleration
(v_k − v_{k−1})/dt is a stage cost with a cross term, and the terminal box bounds x_N and v_{N−1};
z_0 = (q_i, q̇_i) is what the measured state fixes.

The QP's patterns are fixed at construction (P block-banded: dense n×n diagonal blocks plus the
diagonal couplings of the damping and acceleration terms; C = [I; difference]); each tick writes
only values. The first planned position goes to the joint-position loop. A step whose QP is not
solved falls back to the previous plan shifted by one step, else to the nominal, and is counted.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from hmpc_cli.config import HierarchicalIkConfig, KinematicMpcConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats, null_space_setting
from hmpc_cli.controllers.hierarchical_ik import HierarchicalIk
from hmpc_cli.controllers.mpc import RecedingHorizon, per_joint
from hmpc_cli.qp import INFINITY, QpData, QpSolver, StageQp
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference


def reconvergence_value(bandwidth_rad_s: float, dt_s: float) -> np.ndarray:
    """The cost-to-go P (2 × 2, on (δq, δv) with δv the velocity of the last step) of a double
    integrator brought back to zero at ``bandwidth_rad_s`` by the LQR with stage cost δq² + a²/ω⁴ per
    tick (its gains: ω² and √2 ω, critically damped): the terminal cost per unit of a task's weight."""
    from scipy.linalg import solve_discrete_are

    w, dt = bandwidth_rad_s, dt_s
    A = np.array([[1.0, dt], [0.0, 1.0]])  # z = (q_k, v_{k−1}), input q̈_k
    B = np.array([[dt * dt], [dt]])
    return solve_discrete_are(A, B, np.diag([1.0, 0.0]), np.array([[w**-4]]))


class KinematicMpc(RecedingHorizon):
    mode = "position"
    VIABLE_BRAKING = 0.9  # share of the acceleration limit the position limits' braking bound assumes

    def __init__(
        self,
        name: str,
        config: KinematicMpcConfig,
        tasks: list[TaskConfig],
        model: RobotModel,
        reference: Reference,
        limits: JointLimits,
        dt_s: float,
        end_index: int,
        posture: np.ndarray | None = None,
    ) -> None:
        self._setup_horizon(name, config, model.n, dt_s, end_index, (config.horizon, model.n))
        n, N = self.n, self.N
        nominal = HierarchicalIkConfig(svd_threshold=config.svd_threshold, null_space_gain=config.null_space_gain)
        self.ik = HierarchicalIk(f"{name}/nominal", nominal, tasks, model, reference, dt_s, posture)
        self.reference_length = len(reference)
        task_rows = self.ik.stack.size
        self.w = self.ik.stack.weights  # Q_e of every stacked task row
        # nominal over stages 0..N (stage 0 = now): positions, stacked projected Jacobians, residuals
        self.q_nom = np.zeros((N + 1, n))
        self.J_nom = np.zeros((N + 1, task_rows, n))
        self.residual_nom = np.zeros((N + 1, task_rows))
        self.dq_nom_next = np.zeros(n)  # the IK velocity leaving the last stage
        self.nominal_step = 0  # tick index the nominal's stage 0 belongs to
        sigma = N * dt_s if config.normalized_time else 1.0
        self.Q_d = per_joint(config.damping_weight, n) * sigma**2
        self.full_jacobians = config.task_jacobians == "full"
        self.Q_a = per_joint(config.acceleration_weight, n)
        # on x_s − q̂_s: the plan follows its nominal where the tasks leave it free (a redundant arm's null space)
        Q_p = config.nominal_position_weight  # default: on a redundant arm only, as the posture tasks
        self.Q_p = per_joint(Q_p if Q_p is not None else null_space_setting(None, 1e-3, model, self.ik.stack), n)
        self.lower = np.clip(limits.lower_rad, -INFINITY, INFINITY)
        self.upper = np.clip(limits.upper_rad, -INFINITY, INFINITY)
        self.v_max = config.velocity_limit_margin * limits.velocity_rad_s
        accel = limits.acceleration_rad_s2 if config.acceleration_limits else None
        # no acceleration limits (none known, or switched off): no rows, no bounds
        self.a_max = None if accel is None else np.minimum(config.acceleration_limit_margin * accel, INFINITY)
        bandwidth = config.terminal_bandwidth_rad_s
        self.terminal_P = reconvergence_value(bandwidth, dt_s) if bandwidth > 0 else None
        self.stagewise = config.formulation == "stagewise"
        if self.stagewise:
            self._setup_stagewise()
        else:
            self._setup_qp()
        self.solver = QpSolver(self.qp, config.solver, **config.solver_settings)
        self.dq_ref_prev = np.zeros(n)
        self.q_cmd = np.zeros(n)

    # -- set-up ---------------------------------------------------------------------------------
    def _setup_qp(self) -> None:
        n, N, dt = self.n, self.N, self.dt
        eye = sparse.identity(N, format="csc")
        sub = sparse.diags([np.ones(N - 1)], [-1], shape=(N, N), format="csc")
        sub2 = sparse.diags([np.ones(N - 2)], [-2], shape=(N, N), format="csc") if N > 2 else sparse.csc_matrix((N, N))
        In = sparse.identity(n, format="csc")
        self.D = sparse.kron(eye - sub, In, format="csc") / dt  # velocity = D x + d0
        self.S = sparse.kron(eye - 2 * sub + sub2, In, format="csc") / dt**2  # acceleration = S x + a0
        Qd = sparse.diags(np.tile(self.Q_d, N))
        Qa = sparse.diags(np.tile(self.Q_a, N))
        P_const = sparse.triu(2 * (self.D.T @ Qd @ self.D + self.S.T @ Qa @ self.S), format="coo")
        blocks = eye.copy()
        if self.terminal_P is not None and N > 1:  # the terminal cost couples x_{N−1} and x_N densely
            blocks = blocks + sparse.csc_matrix(([1.0, 1.0], ([N - 2, N - 1], [N - 1, N - 2])), shape=(N, N))
        block_pattern = sparse.kron(blocks, np.ones((n, n)), format="csc")
        band = sparse.kron(eye + sub + sub.T + sub2 + sub2.T, In, format="csc")
        P_pattern = sparse.csc_matrix(block_pattern + band)
        P_pattern.data[:] = 1.0
        # C is constant: the velocity rows x_s − x_{s−1} and, with acceleration limits, the acceleration
        # rows x_s − 2x_{s−1} + x_{s−2} (positions are the bounds)
        rows = [dt * self.D] if self.a_max is None else [dt * self.D, dt**2 * self.S]
        C_pattern = sparse.csc_matrix(sparse.vstack(rows))
        C_pattern.sort_indices()
        self.qp = QpData(P_pattern, C_pattern)
        self.qp.set_stage_shift([(0, N, n)], [(b * N * n, N, n) for b in range(len(rows))])
        self.qp.C_data[:] = C_pattern.data
        self.qp.P_data[:] = 0.0
        np.add.at(self.qp.P_data, self.qp.positions("P", P_const.row, P_const.col), P_const.data)
        self.P_const_data = self.qp.P_data.copy()
        iu, ju = np.triu_indices(n)
        offsets = np.arange(N) * n
        self.block_rows, self.block_cols = iu, ju
        block_r = (offsets[:, None] + iu[None, :]).ravel()
        block_c = (offsets[:, None] + ju[None, :]).ravel()
        self.block_index = self.qp.positions("P", block_r, block_c).reshape(N, iu.size)
        if self.terminal_P is not None:
            # z_N = (x_N, (x_N − x_{N−1})/dt): the terminal cost's Hessian on (x_{N−1}, x_N) is c ⊗ H_N
            (p11, p12), (_, p22) = self.terminal_P
            self.c_last = p11 + 2.0 * p12 / dt + p22 / dt**2
            self.c_cross = -(p12 / dt + p22 / dt**2)
            self.c_prev = p22 / dt**2
            if N > 1:
                r, c = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
                rows, cols = (N - 2) * n + r.ravel(), (N - 1) * n + c.ravel()
                self.cross_index = self.qp.positions("P", rows, cols)
        # per-tick constants: bounds, and the heads of D and S that meet the known past
        self.head = h = min(2, N) * n
        self.D_head = self.D[:n, :n].T.toarray()
        self.S_head = self.S[:h, :h].T.toarray()
        self.Q_a_head = np.tile(self.Q_a, min(2, N))
        self.lo_x, self.hi_x = np.tile(self.lower, N), np.tile(self.upper, N)
        self.lo_v, self.hi_v = np.tile(-self.v_max * dt, N), np.tile(self.v_max * dt, N)
        if self.a_max is not None:
            self.lo_a, self.hi_a = np.tile(-self.a_max * dt**2, N), np.tile(self.a_max * dt**2, N)

    def _setup_stagewise(self) -> None:
        n, N, dt = self.n, self.N, self.dt
        qp = self.qp = StageQp(N, 2 * n, n)
        eye = np.eye(n)
        # z_k = (q_k, v_{k−1}), u_k = v_k − v_{k−1} = dt q̈_k: v_k = v_{k−1} + u_k, q_{k+1} = q_k + dt v_k
        qp.A[:, :n, :n] = eye
        qp.A[:, :n, n:] = dt * eye
        qp.A[:, n:, n:] = eye
        qp.B[:, :n] = dt * eye
        qp.B[:, n:] = eye
        qp.R[:] = np.diag(2.0 * self.Q_a / dt**2)  # Q_a ‖u_k / dt‖²
        qp.Q[1:, n:, n:] = np.diag(2.0 * self.Q_d)  # Q_d ‖v_k‖², v_k the v-part of z_{k+1}
        if self.a_max is not None:
            self._u_max = self.a_max * dt
        self._stage_centre = np.zeros((N + 1, 2 * n))
        self._stage_u_centre = np.zeros((N, n))

    def _task_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per stage s = 1..N the task cost's Hessian 2ĴᵀWĴ (N × n × n) and linear term (N × n) in x_s, with
        the pull towards the nominal's joint positions (Q_p) added."""
        J = self.J_nom[1:]  # (N, m, n); batched products (einsum takes twice as long at these sizes)
        WJ = J * self.w[None, :, None]
        target = np.matmul(J, self.q_nom[1:, :, None])  # (N, m, 1)
        if self.config.keep_residual:
            target += self.residual_nom[1:, :, None]
        WJ_T = WJ.transpose(0, 2, 1)
        H, lin = 2.0 * np.matmul(WJ_T, J), -2.0 * np.matmul(WJ_T, target)[:, :, 0]
        if self.Q_p.any():  # Q_p ‖x_s − q̂_s‖²
            H[:, np.arange(self.n), np.arange(self.n)] += 2.0 * self.Q_p
            lin -= 2.0 * self.Q_p * self.q_nom[1:]
        return H, lin

    def _build_stagewise(self, i: int, q: np.ndarray, dq: np.ndarray) -> StageQp:
        """The stage-wise QP of tick i, recentred on the nominal (its positions and their finite
        differences), as the dynamic MPC's."""
        n, N, dt, qp = self.n, self.N, self.dt, self.qp
        H, lin = self._task_terms()
        qp.Q[1:, :n, :n] = H
        qp.q[:] = 0.0
        qp.q[1:, :n] = lin
        if self.terminal_P is not None:  # ½ (z_N − ẑ_N)ᵀ (P ⊗ H_N) (z_N − ẑ_N); recentring leaves no linear term
            (p11, p12), (_, p22) = self.terminal_P
            H_N = H[-1]
            qp.Q[N, :n, :n] += p11 * H_N
            qp.Q[N, :n, n:] = p12 * H_N
            qp.Q[N, n:, :n] = p12 * H_N
            qp.Q[N, n:, n:] = np.diag(2.0 * self.Q_d) + p22 * H_N
            Hq, Hv = H_N @ self.q_nom[N], H_N @ ((self.q_nom[N] - self.q_nom[N - 1]) / dt)
            qp.q[N, :n] -= p11 * Hq + p12 * Hv
            qp.q[N, n:] -= p12 * Hq + p22 * Hv
        v_nom = np.diff(self.q_nom, axis=0) / dt  # (N, n): the nominal's v_0..v_{N−1}
        qp.r[:] = 0.0
        qp.b[:] = 0.0
        qp.x0[:n], qp.x0[n:] = q, dq
        qp.lx[1:, :n], qp.ux[1:, :n] = self.lower, self.upper
        qp.lx[1:, n:], qp.ux[1:, n:] = -self.v_max, self.v_max
        if self.a_max is not None:
            v_lo, v_hi = self.viable_velocity(q)
            np.maximum(qp.lx[1, n:], v_lo, out=qp.lx[1, n:])
            np.minimum(qp.ux[1, n:], v_hi, out=qp.ux[1, n:])
        if i + N >= self.end_index:  # terminal box: x_N and its velocity v_{N−1}
            eq, ev = self.config.terminal_position_tolerance_rad, self.config.terminal_velocity_tolerance_rad_s
            qp.lx[N, :n] = np.maximum(qp.lx[N, :n], self.q_nom[N] - eq)
            qp.ux[N, :n] = np.minimum(qp.ux[N, :n], self.q_nom[N] + eq)
            qp.lx[N, n:] = np.maximum(qp.lx[N, n:], v_nom[N - 1] - ev)
            qp.ux[N, n:] = np.minimum(qp.ux[N, n:], v_nom[N - 1] + ev)
        if self.a_max is not None:
            qp.lu[:], qp.uu[:] = -self._u_max, self._u_max
            # a present velocity beyond its limit: the first increment may exceed the acceleration
            # limit, just enough to get back within the velocity limit (as the sparse form's first row)
            np.minimum(qp.lu[0], qp.ux[1, n:] - dq, out=qp.lu[0])
            np.maximum(qp.uu[0], qp.lx[1, n:] - dq, out=qp.uu[0])
        centre = self._stage_centre
        centre[0, :n], centre[0, n:] = q, dq
        centre[1:, :n] = self.q_nom[1:]
        centre[1:, n:] = v_nom
        u_centre = self._stage_u_centre
        u_centre[0] = v_nom[0] - dq
        u_centre[1:] = np.diff(v_nom, axis=0)
        qp.recentre(centre, self._stage_u_centre)
        return qp

    # -- nominal --------------------------------------------------------------------------------
    def _ik_stage(self, stage: int, k: int, q: np.ndarray) -> None:
        """Evaluate hierarchical IK at q for reference index k into nominal stage ``stage``."""
        k = min(k, self.reference_length - 1)
        dq, projected = self.ik.velocity_command(k, q)
        self.q_nom[stage] = q
        J, residual, stack = self.J_nom[stage], self.residual_nom[stage], self.ik.stack
        if self.full_jacobians:
            J[:] = stack.J
        else:
            for rows, J_pre in zip(stack.slices, projected):
                J[rows] = J_pre
        residual[:] = stack.error  # the tasks' errors at the nominal: ρ_s
        self.dq_nom_next = dq

    def rollout_fresh(self, i: int, q: np.ndarray) -> None:
        """Hierarchical IK rolled out over the horizon from q at tick i (N + 1 IK evaluations)."""
        self._ik_stage(0, i, q)
        for s in range(1, self.N + 1):
            self._ik_stage(s, i + s, self.q_nom[s - 1] + self.dt * self.dq_nom_next)
        self.nominal_step = i

    def advance_nominal(self, i: int) -> None:
        """Shift the nominal to tick i and extend it (one IK evaluation per tick)."""
        while self.nominal_step < i:
            self.q_nom[:-1] = self.q_nom[1:]
            self.J_nom[:-1] = self.J_nom[1:]
            self.residual_nom[:-1] = self.residual_nom[1:]
            self.nominal_step += 1
            last = self.q_nom[-2] + self.dt * self.dq_nom_next
            self._ik_stage(self.N, self.nominal_step + self.N, last)

    # -- QP -------------------------------------------------------------------------------------
    def build_qp(self, i: int, q: np.ndarray, dq: np.ndarray) -> QpData:
        """Write the QP of tick i (measured state q, dq) into ``self.qp`` from the current nominal."""
        if self.stagewise:
            return self._build_stagewise(i, q, dq)
        n, N, dt = self.n, self.N, self.dt
        qp = self.qp
        H, lin = self._task_terms()
        qp.P_data[:] = self.P_const_data
        qp.P_data[self.block_index] += H[:, self.block_rows, self.block_cols]
        lin = lin.reshape(-1)
        if self.terminal_P is not None:
            self._terminal_sparse(H[-1], lin, q)
        # known past: x_0 = q, x_{-1} = q − dt dq enter the first one or two stages
        q_prev = q - dt * dq
        h = self.head
        a0 = np.zeros(h)
        a0[:n] = (-2.0 * q + q_prev) / dt**2
        if N > 1:
            a0[n : 2 * n] = q / dt**2
        # D and S reach the known past only through their first one and two block rows
        lin[:n] += 2.0 * (self.D_head @ (self.Q_d * (-q / dt)))
        lin[:h] += 2.0 * (self.S_head @ (self.Q_a_head * a0))
        qp.q[:] = lin
        lo_x, hi_x = qp.lb, qp.ub
        lo_x[:] = self.lo_x
        hi_x[:] = self.hi_x
        Nn = N * n
        lo_v, hi_v = qp.l[:Nn], qp.u[:Nn]
        lo_v[:] = self.lo_v
        hi_v[:] = self.hi_v
        if self.a_max is not None:
            v_lo, v_hi = self.viable_velocity(q)
            lo_v[:n] = np.maximum(lo_v[:n], v_lo * dt)
            hi_v[:n] = np.minimum(hi_v[:n], v_hi * dt)
        lo_v[:n] += q
        hi_v[:n] += q
        if i + N >= self.end_index:  # terminal box on the last stage
            eq, ev = self.config.terminal_position_tolerance_rad, self.config.terminal_velocity_tolerance_rad_s
            last = slice(n * (N - 1), n * N)
            q_hat = self.q_nom[N]
            v_hat = (self.q_nom[N] - self.q_nom[N - 1]) / dt
            lo_x[last] = np.maximum(lo_x[last], q_hat - eq)
            hi_x[last] = np.minimum(hi_x[last], q_hat + eq)
            lo_v[last] = np.maximum(lo_v[last], (v_hat - ev) * dt)
            hi_v[last] = np.minimum(hi_v[last], (v_hat + ev) * dt)
        if self.a_max is not None:  # dt² q̈_s = x_s − 2x_{s−1} + x_{s−2}, the known past moved to the bounds
            lo_a, hi_a = qp.l[Nn:], qp.u[Nn:]
            lo_a[:] = self.lo_a
            hi_a[:] = self.hi_a
            past = dt**2 * a0  # the known past's part of the first two stages' rows
            lo_a[:h] -= past
            hi_a[:h] -= past
            # the first row bounds x_1 alone, as the first velocity row does: a present velocity beyond
            # its (margined) limit may be braked harder than the acceleration limit, just enough to get
            # back within the velocity limit (else no plan exists)
            np.minimum(lo_a[:n], hi_v[:n], out=lo_a[:n])
            np.maximum(hi_a[:n], lo_v[:n], out=hi_a[:n])
        self._recentre_sparse()
        return qp

    def viable_velocity(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The first step's velocity bounds from which each joint can still stop before its position
        limits braking at its (margined) acceleration limit a: with v applied for a tick and then taken
        down by a dt a tick, the joint travels v²/(2a) + v dt/2, so v ≤ √((a dt/2)² + 2a d) − a dt/2 for
        the distance d left. The bound is exact for the discrete steps (travel(v) = v dt +
        travel(v − a dt)): a plan that meets it can meet it again next tick, so the QP never becomes
        infeasible in front of a limit, as it did when a joint ran at its velocity limit into one. The
        braking assumed is ``VIABLE_BRAKING`` of the limit: braking at the limit itself leaves a plan
        riding the bound a single point to choose from, which rounding makes infeasible."""
        a = self.VIABLE_BRAKING * self.a_max
        half = 0.5 * a * self.dt
        up = np.sqrt(half**2 + 2.0 * a * np.maximum(self.upper - q, 0.0)) - half
        down = np.sqrt(half**2 + 2.0 * a * np.maximum(q - self.lower, 0.0)) - half
        return -down, up

    def _terminal_sparse(self, H_N: np.ndarray, lin: np.ndarray, q: np.ndarray) -> None:
        """Add the terminal cost ½ (y − ŷ)ᵀ (c ⊗ H_N) (y − ŷ), y = (x_{N−1}, x_N) and ŷ the nominal's, to the
        sparse QP (x_0 = q is known when N = 1)."""
        n, N, qp = self.n, self.N, self.qp
        q_last, q_prev = self.q_nom[N], self.q_nom[N - 1]
        tri = H_N[self.block_rows, self.block_cols]
        qp.P_data[self.block_index[N - 1]] += self.c_last * tri
        if N > 1:
            qp.P_data[self.block_index[N - 2]] += self.c_prev * tri
            qp.P_data[self.cross_index] += self.c_cross * H_N.ravel()
            lin[-2 * n : -n] -= H_N @ (self.c_prev * q_prev + self.c_cross * q_last)
        else:
            lin[-n:] += self.c_cross * (H_N @ q)  # x_0 = q: its cross term is linear in x_1
        lin[-n:] -= H_N @ (self.c_cross * q_prev + self.c_last * q_last)

    def _recentre_sparse(self) -> None:
        """Pose the sparse QP in the deviations δ = x − q̂ from the nominal's positions (the same
        minimiser, shifted; the cost's constant dropped), as the stage-wise form is: its gradients and
        bounds are then of the size of the correction, and an interior point's tolerances mean what they
        say (in positions of ~1 rad, Clarabel's plan at rest was 1e-6 rad off the nominal with the
        acceleration rows' bounds of ~1e-5 rad about it)."""
        qp, centre = self.qp, self.q_nom[1:].reshape(-1)
        qp.q += qp.hessian_times(centre)
        Cx = qp.C @ centre
        for lo, hi, shift in ((qp.lb, qp.ub, centre), (qp.l, qp.u, Cx)):
            lo -= np.where(lo > -INFINITY, shift, 0.0)
            hi -= np.where(hi < INFINITY, shift, 0.0)

    def positions(self, x: np.ndarray) -> np.ndarray:
        """The planned positions x_1..x_N (N × n) of a QP solution."""
        n, N = self.n, self.N
        if self.stagewise:  # δ of [z_1..z_N, u_0..u_{N−1}]: the q-parts, recentred back
            return x[: 2 * n * N].reshape(N, 2 * n)[:, :n] + self._stage_centre[1:, :n]
        return x.reshape(N, n) + self.q_nom[1:]  # δ, recentred back

    @property
    def plan(self) -> np.ndarray:
        """The last solved plan (N × n joint positions), moved on by any fallback since."""
        return self.plans.arrays[0]

    # -- the controller interface -----------------------------------------------------------------
    def reset(self, state: RobotState) -> None:
        self.rollout_fresh(0, state.q)
        self.plans.left = 0
        self.dq_ref_prev = state.dq.copy()
        self.q_cmd = state.q.copy()
        self.last_stats = StepStats()

    def compute(self, t: float, state: RobotState) -> Command:
        i = self.ik.stack.index(t)
        if self.config.anchor == "measured":
            q, dq = state.q, state.dq
        else:
            q, dq = self.q_cmd, self.dq_ref_prev
        (x1,), stats = self._receding_step(i, (q, dq))
        dq_ref = (x1 - q) / self.dt
        ddq_ref = (dq_ref - self.dq_ref_prev) / self.dt
        self.dq_ref_prev = dq_ref
        self.q_cmd = x1
        self.last_stats = stats
        return Command(q_ref=x1, dq_ref=dq_ref, ddq_ref=ddq_ref, q_nominal=self.q_nom[1].copy())

    # -- the receding-horizon hooks (``RecedingHorizon``); the anchor is (q, q̇) --------------------
    def _nominal_drift(self, anchor) -> float:
        return np.abs(self.q_nom[0] - anchor[0]).max()

    def _nominal_finite(self) -> bool:
        return bool(np.isfinite(self.dq_nom_next).all())

    def _roll_out(self, i: int, anchor) -> None:
        self.rollout_fresh(i, anchor[0])

    def _build(self, i: int, anchor) -> None:
        self.build_qp(i, *anchor)

    def _plan_of(self, result, anchor) -> tuple[np.ndarray, ...]:
        return (self.positions(result.x),)

    def _nominal_first(self) -> tuple[np.ndarray, ...]:
        return (self.q_nom[1].copy(),)
