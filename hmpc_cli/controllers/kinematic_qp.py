"""The kinematic MPC's QP in its two formulations, one class each behind one interface
(``KinematicForm``), built from the cost model (``KinematicCost``), the bounds (``KinematicBounds``)
and the nominal's arrays (positions, task Jacobians and residuals over stages 0..N, which the MPC
shifts in place):

- ``SparseForm``: the positions x_1..x_N as the unknowns (P block-banded, C the velocity and, with
  acceleration limits, acceleration difference rows), posed in the deviation from the nominal;
- ``StagewiseForm``: z_k = (q_k, v_{k−1}) and the velocity increment as the input, for riccati.

``build(q, dq, terminal)`` writes a tick's values from the measured state; ``positions`` turns a
solution into the planned positions. The controller's docstring (``kinematic_mpc``) gives the problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from hmpc_cli.controllers.mpc import box_about
from hmpc_cli.controllers.stage_kernels import kinematic_stagewise
from hmpc_cli.qp import INFINITY, QpData, StageQp


@dataclass
class KinematicCost:
    """The kinematic MPC's weights, built once from its config: Q_e per task row (``w``), Q_d (in the
    horizon's normalised time by default), Q_a, Q_p on the nominal's joints, and the terminal cost-to-go
    (``terminal_P``, 2 × 2 per unit of a task's weight; None: no terminal cost)."""

    n: int
    N: int
    dt: float
    w: np.ndarray
    Q_d: np.ndarray
    Q_a: np.ndarray
    Q_p: np.ndarray
    keep_residual: bool
    terminal_P: np.ndarray | None  # noqa: N815 - the P of the Riccati equation


@dataclass
class KinematicBounds:
    """Joint position limits [rad], the (margined) velocity and acceleration limits [rad/s, rad/s²;
    ``a_max`` None: no acceleration rows] and the terminal box's tolerances."""

    lower: np.ndarray
    upper: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray | None
    position_tolerance_rad: float
    velocity_tolerance_rad_s: float


class KinematicForm:
    """The interface (module docstring). ``qp``: the QP data the solver reads."""

    VIABLE_BRAKING = 0.9  # share of the acceleration limit the position limits' braking bound assumes

    def __init__(
        self, cost: KinematicCost, bounds: KinematicBounds, q_nom: np.ndarray, J_nom: np.ndarray, residual_nom
    ) -> None:
        self.cost, self.bounds = cost, bounds
        self.n, self.N, self.dt = cost.n, cost.N, cost.dt
        self.w, self.Q_d, self.Q_a, self.Q_p, self.terminal_P = cost.w, cost.Q_d, cost.Q_a, cost.Q_p, cost.terminal_P
        self.lower, self.upper, self.v_max, self.a_max = bounds.lower, bounds.upper, bounds.v_max, bounds.a_max
        self.q_nom, self.J_nom, self.residual_nom = q_nom, J_nom, residual_nom  # the MPC's, shifted in place
        self._setup()

    def _setup(self) -> None:
        raise NotImplementedError

    def build(self, q: np.ndarray, dq: np.ndarray, terminal: bool):
        raise NotImplementedError

    def positions(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _task_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per stage s = 1..N the task cost's Hessian 2ĴᵀWĴ (N × n × n) and linear term (N × n) in x_s, with
        the pull towards the nominal's joint positions (Q_p) added."""
        J = self.J_nom[1:]  # (N, m, n); batched products (einsum takes twice as long at these sizes)
        WJ = J * self.w[None, :, None]
        target = np.matmul(J, self.q_nom[1:, :, None])  # (N, m, 1)
        if self.cost.keep_residual:
            target += self.residual_nom[1:, :, None]
        WJ_T = WJ.transpose(0, 2, 1)
        H, lin = 2.0 * np.matmul(WJ_T, J), -2.0 * np.matmul(WJ_T, target)[:, :, 0]
        if self.Q_p.any():  # Q_p ‖x_s − q̂_s‖²
            H[:, np.arange(self.n), np.arange(self.n)] += 2.0 * self.Q_p
            lin -= 2.0 * self.Q_p * self.q_nom[1:]
        return H, lin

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


class SparseForm(KinematicForm):
    """The positions as the unknowns, in the deviation from the nominal."""

    def _setup(self) -> None:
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

    def build(self, q: np.ndarray, dq: np.ndarray, terminal: bool) -> QpData:
        """Write the QP of a tick (measured state q, dq; ``terminal``: the terminal box is on) from the
        current nominal."""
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
        if terminal:  # terminal box on the last stage
            eq, ev = self.bounds.position_tolerance_rad, self.bounds.velocity_tolerance_rad_s
            last = slice(n * (N - 1), n * N)
            q_hat = self.q_nom[N]
            v_hat = (self.q_nom[N] - self.q_nom[N - 1]) / dt
            box_about(lo_x[last], hi_x[last], q_hat, eq)
            box_about(lo_v[last], hi_v[last], v_hat, ev, dt)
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
        say (posed in positions of about a radian, Clarabel's plan at rest sat off the nominal by a
        sizeable share of the acceleration rows' bounds about it)."""
        qp, centre = self.qp, self.q_nom[1:].reshape(-1)
        qp.q += qp.hessian_times(centre)
        Cx = qp.C @ centre
        for lo, hi, shift in ((qp.lb, qp.ub, centre), (qp.l, qp.u, Cx)):
            lo -= np.where(lo > -INFINITY, shift, 0.0)
            hi -= np.where(hi < INFINITY, shift, 0.0)

    def positions(self, x: np.ndarray) -> np.ndarray:
        """The planned positions x_1..x_N (N × n): δ, recentred back."""
        return x.reshape(self.N, self.n) + self.q_nom[1:]


class StagewiseForm(KinematicForm):
    """Per-stage matrices for riccati, recentred on the nominal."""

    def _setup(self) -> None:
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
        self._terminal_P = np.zeros((0, 0)) if self.terminal_P is None else np.asarray(self.terminal_P, float)
        self._a_max = np.zeros(0) if self.a_max is None else np.asarray(self.a_max, float)
        self._stage_centre = np.zeros((N + 1, 2 * n))
        self._stage_u_centre = np.zeros((N, n))

    def build(self, q: np.ndarray, dq: np.ndarray, terminal: bool) -> StageQp:
        """The stage-wise QP of tick i, recentred on the nominal (its positions and their finite
        differences), as the dynamic MPC's. Compiled (``stage_kernels.kinematic_stagewise``); each term:

        - stages 1..N: the task cost 2ĴᵀWĴ and its linear term (``_task_terms``) on q_s, Q_d on v_{s−1};
        - the terminal cost-to-go ½ (z_N − ẑ_N)ᵀ (P ⊗ H_N) (z_N − ẑ_N) on z_N = (q_N, v_{N−1}), H_N the last
          stage's task Hessian (its linear part cancels once recentred);
        - bounds: positions and velocities; with acceleration limits the first step's viable velocity
          (``viable_velocity``) and the increments' |u_k| ≤ a_max dt, the first one widened just enough
          to bring a present velocity beyond its limit back within it (as the sparse form's first row);
        - the terminal box about the nominal's x_N and v_{N−1};
        - the centre: the nominal's positions, their differences v̂ and the differences' increments."""
        dt, qp, cost, bounds = self.dt, self.qp, self.cost, self.bounds
        kinematic_stagewise(
            self.J_nom, self.q_nom, self.residual_nom, self.w, self.Q_p, cost.keep_residual, self._terminal_P,
            self.Q_d, self.lower, self.upper, self.v_max, self._a_max, self.VIABLE_BRAKING, terminal,
            bounds.position_tolerance_rad, bounds.velocity_tolerance_rad_s, q, dq, dt,
            qp.Q, qp.q, qp.r, qp.b, qp.x0, qp.lx, qp.ux, qp.lu, qp.uu, self._stage_centre, self._stage_u_centre,
        )  # fmt: skip
        qp.recentre(self._stage_centre, self._stage_u_centre)
        return qp

    def positions(self, x: np.ndarray) -> np.ndarray:
        """The planned positions x_1..x_N (N × n): δ of [z_1..z_N, u_0..u_{N−1}], the q-parts recentred back."""
        n, N = self.n, self.N
        return x[: 2 * n * N].reshape(N, 2 * n)[:, :n] + self._stage_centre[1:, :n]


FORMS = {"sparse": SparseForm, "stagewise": StagewiseForm}
