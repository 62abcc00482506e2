"""A one-step QP controller (``kind: qp_osc``): OSC's tasks and hierarchy, solved every tick as QPs in
the joint accelerations under the torque limits: task-space inverse dynamics (TSID-style), what a
Pinocchio user runs instead of OSC where the limits matter, and the baseline that tells the horizon's
worth from the torque limits' (issue 34).

Each tick, at the measured state (the model's M, b, task Jacobians and drifts):

- every task's acceleration target is OSC's, a_j = ẍ_d + k_d (ẋ_d − J q̇) + k_p e − J̇q̇;
- the rigid-body dynamics τ = M q̈ + b is the QP's equality constraint, eliminated exactly: the torque is
  the accelerations' affine image, and the torque limits (times ``torque_limit_margin``) are the QP's first
  rows. The joint limits are one-step bounds on q̈, as dampers of time constant h = ``limit_horizon_s``
  (q̈ at most what brings the velocity to its bound in h; that bound v_max times ``velocity_limit_margin``,
  or what brings the position to its limit in h; h = dt: the next tick's velocity and position within
  their limits), with ``acceleration_limits`` the robot's acceleration limits;
- ``lexicographic`` (strict priority): one QP per task in priority order, then the null-space posture
  task (OSC's: q̈ = k_p (posture − q) − k_d q̇ where either gain is positive). Each QP is in what the tasks
  above leave free, so that their task accelerations stay as solved: a task that the limits cut short
  keeps what it got and hands only its null space on. In the coordinates v = Lᵀ q̈ (M = L Lᵀ) the
  dynamically consistent inverses are plain ones, so the free set is v ∈ v_prev + range(N), N an
  orthogonal projector, and level j solves min ½‖A_j y − r_j‖² + ε‖y‖² with A_j = J_j L⁻ᵀ N, its
  singular directions with σ² ≤ ``svd_threshold`` left out as OSC's truncated SVD leaves them (they go to
  the tasks below, N ← N − V Vᵀ over the directions kept). The posture level is min ½‖Lᵀ(q̈ − q̈_post)‖²
  in what is left: OSC's Pᵀ M q̈_post. Where no limit binds, the torque is therefore OSC's (to ε);
- ``weighted``: one QP, Σ_j ρ^j ‖J_j q̈ − a_j‖² + ρ^T ‖Lᵀ(q̈ − q̈_post)‖², ρ = ``weight_ratio``.

A QP that fails is handled, never sent: the first level is solved again without the joint-limit rows
(the torque box alone is always feasible), a later level keeps the levels above it, and where even the
relaxed first level fails OSC's torque clipped at the limits goes out; each is counted as a solver
failure (``StepStats``), the last as a fallback to the nominal.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import sparse
from scipy.linalg import solve_triangular

from hmpc_cli.config import OscConfig, QpOscConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats
from hmpc_cli.controllers.mpc import warm_up
from hmpc_cli.controllers.osc import Osc
from hmpc_cli.controllers.stage_kernels import acceleration_box
from hmpc_cli.qp import INFINITY, QpData, QpResult, QpSolver
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference
from hmpc_cli.vectors import finite

REGULARISATION = 1e-10  # ε of every level, relative to its largest σ² (a unique, minimum-norm solution)
SLACK = 1e-7  # a lower level's bounds widened by this share of their range: the solution above is on them
UNCONSTRAINED = "Unconstrained"  # the status of a level (or a tick) whose unconstrained optimum kept every bound
# limit_horizon_s's default, in ticks: hmpc run configs/ci/payload_short.yaml with h = 1, 5, 10, 50 ms gave
# the largest torque step 0.31, 0.063, 0.037, 0.030 of a limit and sum|e_ori| 184, 184, 186, 529 rad
LIMIT_HORIZON_TICKS = 10


class _Level:
    """One QP of the hierarchy: n unknowns y (q̈ = q̈_prev + L⁻ᵀ N y), 2n dense rows (the torque's
    increment L N y, the acceleration's L⁻ᵀ N y)."""

    def __init__(self, n: int, config: QpOscConfig) -> None:
        self.qp = QpData(sparse.csc_matrix(np.triu(np.ones((n, n)))), sparse.csc_matrix(np.ones((2 * n, n))))
        self.H = np.zeros((n, n))
        self.C = np.zeros((2 * n, n))
        tolerance = config.solver_tolerance if config.solver == "clarabel" else None
        self.solver = QpSolver(self.qp, config.solver, tolerance=tolerance, **config.solver_settings)

    def solve(self, H, g, C, l, u, free=None):  # noqa: E741 - the QP's names
        """The QP's solution; ``free``: its unconstrained minimiser where known (else computed), taken
        without a solver call where it is feasible (then it is the QP's solution)."""
        t0 = time.perf_counter()
        if free is None:
            try:
                free = np.linalg.solve(H, -g)
            except np.linalg.LinAlgError:
                free = None
        if free is not None:
            Cy = C @ free
            if np.all(Cy >= l) and np.all(Cy <= u) and finite(Cy):
                return QpResult(free, UNCONSTRAINED, True, 0, time.perf_counter() - t0)
        qp = self.qp
        self.H[:] = H
        self.C[:] = C
        qp.set_hessian_dense(self.H)
        qp.set_constraints_dense(self.C)
        qp.q[:] = g
        qp.l[:] = l
        qp.u[:] = u
        return self.solver.solve()


class QpOsc:
    mode = "torque"

    def __init__(
        self,
        name: str,
        config: QpOscConfig,
        tasks: list[TaskConfig],
        model: RobotModel,
        reference: Reference,
        limits: JointLimits,
        dt_s: float,
        posture: np.ndarray | None = None,
    ) -> None:
        self.name = name
        self.config = config
        self.model = model
        self.dt = dt_s
        n = self.n = model.n
        nominal = OscConfig(
            svd_threshold=config.svd_threshold,
            null_space_damping=config.null_space_damping,
            null_space_stiffness=config.null_space_stiffness,
        )
        self.osc = Osc(f"{name}/osc", nominal, tasks, model, reference, posture)  # targets, fallback, posture
        self.stack = self.osc.stack
        self.lexicographic = config.hierarchy == "lexicographic"
        self.with_posture = self.osc.null_space_stiffness > 0.0 or self.osc.null_space_damping > 0.0
        count = len(self.stack.tasks) + int(self.with_posture) if self.lexicographic else 1
        self.levels = [_Level(n, config) for _ in range(count)]
        self.tau_max = limits.torque_nm.copy()
        self.tau_box = config.torque_limit_margin * limits.torque_nm
        self.v_max = config.velocity_limit_margin * limits.velocity_rad_s
        self.q_lo = np.clip(limits.lower_rad, -INFINITY, INFINITY)
        self.q_hi = np.clip(limits.upper_rad, -INFINITY, INFINITY)
        accelerations = limits.acceleration_rad_s2 if config.acceleration_limits else None
        self.a_max = None if accelerations is None else np.asarray(accelerations, float)
        self._a_max = np.zeros(0) if self.a_max is None else self.a_max  # (the kernel's: empty for none)
        horizon = config.limit_horizon_s
        self.h = float(horizon) if horizon is not None else LIMIT_HORIZON_TICKS * dt_s
        self.identity = np.eye(n)
        self.last_stats = StepStats()
        warm_up()  # the acceleration box's kernel (stage_kernels) compiled or loaded before any timed step

    def reset(self, state: RobotState) -> None:
        self.last_stats = StepStats()

    def compute(self, t: float, state: RobotState) -> Command:
        return Command(tau=self.compute_torque(self.stack.index(t), state.q, state.dq))

    # -- one tick ----------------------------------------------------------------------------------
    def _acceleration_box(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The one-step bounds on q̈, as dampers of time constant h (``limit_horizon_s``): the velocity
        bound is v_max, or where the position limit is nearer, what reaches that limit in h, (q_max − q) / h;
        q̈ at most what brings the velocity to its bound in h, (v_bound − q̇) / h. A bound that arrives
        so is met smoothly: it falls at −q̈ / h a second, where with h = dt (the plain one-step bounds:
        the next tick's velocity and position within their limits) it takes a joint's whole acceleration
        away in one tick, a torque step. The acceleration limits if asked for. Where the position bounds
        would cross (a joint past a limit) the velocity's hold."""
        lo, hi = np.empty(self.n), np.empty(self.n)  # compiled (stage_kernels; in numpy ~10 calls, ~10 µs)
        acceleration_box(q, dq, self.q_lo, self.q_hi, self.v_max, self.h, self._a_max, lo, hi)
        return lo, hi  # (with acceleration limits, a velocity past its limit brakes at the acceleration limit)

    def tick_inputs(self, k: int, q: np.ndarray, dq: np.ndarray) -> tuple:
        """What a tick's QPs are made of, at reference index k and state (q, dq): OSC's torque, the
        stacked task Jacobian and acceleration targets, M = L Lᵀ's L and L⁻ᵀ, the posture's q̈, q̈'s box."""
        tau_osc = self.osc.compute_torque(k, q, dq)  # the model and every task updated at (q, dq)
        return (tau_osc, *self._qp_parts(q, dq), *self._acceleration_box(q, dq))

    def _qp_parts(self, q: np.ndarray, dq: np.ndarray) -> tuple:
        """The task Jacobian and targets, L and L⁻ᵀ, the posture's q̈ (the model and the tasks updated)."""
        stack = self.stack
        J = stack.J
        a = stack.acceleration + stack.stacked_kd * (stack.velocity - J @ dq) + stack.stacked_kp * stack.error
        a -= stack.drift
        L = np.linalg.cholesky(self.model.M)
        L_inv_T = solve_triangular(L, self.identity, lower=True).T
        a_post = -self.osc.null_space_damping * dq
        if self.osc.null_space_stiffness:
            a_post += self.osc.null_space_stiffness * (self.osc.posture - q)
        return J, a, L, L_inv_T, a_post

    def compute_torque(self, k: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        model = self.model
        tau_osc = self.osc.compute_torque(k, q, dq)  # the model and every task updated at (q, dq)
        lo_a, hi_a = self._acceleration_box(q, dq)
        t1 = time.perf_counter()
        if self.lexicographic:  # OSC's torque, where it keeps every limit, is the hierarchy's optimum
            ddq_osc = self.osc.mass_inverse @ (tau_osc - model.b)  # (np.linalg.solve: ~8 µs more a tick)
            if np.all(np.abs(tau_osc) <= self.tau_box) and np.all(ddq_osc >= lo_a) and np.all(ddq_osc <= hi_a):
                self.last_stats = StepStats(status=UNCONSTRAINED)
                self.last_stats.timings_s = {"nominal": t1 - t0, "solve": 0.0, "build": time.perf_counter() - t1}
                return tau_osc
        tau, stats = self.solve_levels(tau_osc, *self._qp_parts(q, dq), lo_a, hi_a)
        build = time.perf_counter() - t1 - stats.solve_time_s
        stats.timings_s = {"nominal": t1 - t0, "solve": stats.solve_time_s, "build": build}
        self.last_stats = stats
        return tau

    def solve_levels(self, tau_osc, J, a, L, L_inv_T, a_post, lo_a, hi_a) -> tuple[np.ndarray, StepStats]:
        """The hierarchy's QPs (``compute_torque`` calls them where OSC's torque breaks a limit): the
        torque, clipped at the limits (it is within them to the solver's tolerance), and the stats."""
        model, n = self.model, self.n
        ddq = np.zeros(n)
        tau = model.b.copy()  # M q̈ + b of the accelerations so far
        N = self.identity.copy()
        stats = StepStats()
        relaxed = False
        solver_status = None
        for j, level in enumerate(self.levels):
            W = L_inv_T @ N  # q̈'s increment per y
            H, g, kept, free = self._objective(j, J, a, W, N, L, a_post, ddq)
            C = np.vstack([L @ N, W])
            lower = np.concatenate([-self.tau_box - tau, lo_a - ddq])
            upper = np.concatenate([self.tau_box - tau, hi_a - ddq])
            if j:  # the levels above sit on their bounds, to their solver's tolerance: their solution (y = 0)
                room = SLACK * np.concatenate([self.tau_box, 1.0 + hi_a - lo_a])  # is kept feasible, with room
                np.minimum(lower, 0.0, out=lower)
                np.maximum(upper, 0.0, out=upper)
                lower -= room
                upper += room
            if relaxed:  # the first level went without the joint-limit rows: so do the rest
                lower[n:], upper[n:] = -INFINITY, INFINITY
            result = level.solve(H, g, C, lower, upper, free)
            stats.solve_time_s += result.solve_time_s
            stats.iterations += result.iterations
            if not result.solved and j == 0:  # the joint-limit rows off: the torque box alone is feasible
                lower[n:], upper[n:] = -INFINITY, INFINITY
                failed = result.status
                result = level.solve(H, g, C, lower, upper)
                stats.solve_time_s += result.solve_time_s
                stats.iterations += result.iterations
                if result.solved:
                    relaxed = True
                    stats.solver_failed = True
                    stats.status = f"fallback_relaxed:{failed}"
            if not result.solved:
                stats.solver_failed = True
                if j == 0:  # nothing solved: OSC's torque, clipped as the drive would
                    stats.nominal_fallback = True
                    stats.status = f"fallback_nominal:{result.status}"
                    return tau_osc.clip(-self.tau_max, self.tau_max), stats
                stats.status = f"fallback_level{j}:{result.status}"  # the levels above stand
                break
            if result.status != UNCONSTRAINED:
                solver_status = result.status
            y = result.x
            ddq += W @ y
            tau += L @ (N @ y)
            if kept is not None:
                N -= kept @ kept.T
        if stats.status == "ok":  # the last status a solver gave (a level it solved), else the shortcut's
            stats.status = solver_status or result.status
        tau = model.M @ ddq + model.b
        return tau.clip(-self.tau_max, self.tau_max), stats

    def _objective(self, j, J, a, W, N, L, a_post, ddq):
        """Level j's Hessian, gradient, (lexicographic) the directions it keeps for itself, and its
        unconstrained minimiser where it is known in closed form (lexicographic; else None)."""
        stack, n = self.stack, self.n
        if not self.lexicographic:  # one QP: every task weighted, the posture last (and the regularisation)
            H = np.zeros((n, n))
            g = np.zeros(n)
            rho = 1.0
            for rows in stack.slices:
                A = J[rows] @ W
                H += rho * (A.T @ A)
                g -= rho * (A.T @ a[rows])
                rho *= self.config.weight_ratio
            H += rho * self.identity
            g -= rho * (L.T @ a_post)
            return H, g, None, None
        if j == len(stack.tasks):  # the posture task in what the tasks leave: min ½‖N y − Lᵀ(q̈_post − q̈)‖²
            free = N @ (L.T @ (a_post - ddq))  # its minimum-norm minimiser
            return N + REGULARISATION * self.identity, -free, None, free
        rows = stack.slices[j]
        A = J[rows] @ W
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        keep = s * s > self.config.svd_threshold
        U, s, V = U[:, keep], s[keep], Vt[keep].T
        r = a[rows] - J[rows] @ ddq
        A_kept = (U * s) @ V.T
        scale = s[0] * s[0] if s.size else 1.0
        H = A_kept.T @ A_kept + REGULARISATION * scale * self.identity
        free = V @ ((U.T @ r) / s)  # the minimum-norm minimiser, A_kept⁺ r: OSC's step
        return H, -(A_kept.T @ r), V, free
