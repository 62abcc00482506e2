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

from hmpc_cli.config import HierarchicalIkConfig, KinematicMpcConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats, null_space_setting
from hmpc_cli.controllers.hierarchical_ik import HierarchicalIk
from hmpc_cli.controllers.kinematic_qp import FORMS, KinematicBounds, KinematicCost
from hmpc_cli.controllers.mpc import RecedingHorizon, fill_task_jacobians, per_joint
from hmpc_cli.qp import INFINITY, QpSolver
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference
from hmpc_cli.vectors import finite, max_abs_difference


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
        cost = KinematicCost(n, N, dt_s, self.w, self.Q_d, self.Q_a, self.Q_p, config.keep_residual, self.terminal_P)
        bounds = KinematicBounds(
            self.lower,
            self.upper,
            self.v_max,
            self.a_max,
            config.terminal_position_tolerance_rad,
            config.terminal_velocity_tolerance_rad_s,
        )
        self.form = FORMS[config.formulation](cost, bounds, self.q_nom, self.J_nom, self.residual_nom)
        self.qp = self.form.qp
        self.solver = QpSolver(self.qp, config.solver, **config.solver_settings)
        self.dq_ref_prev = np.zeros(n)
        self.q_cmd = np.zeros(n)

    # -- set-up ---------------------------------------------------------------------------------
    # -- nominal --------------------------------------------------------------------------------
    def _ik_stage(self, stage: int, k: int, q: np.ndarray) -> None:
        """Evaluate hierarchical IK at q for reference index k into nominal stage ``stage``."""
        k = min(k, self.reference_length - 1)
        dq, projected = self.ik.velocity_command(k, q)
        self.q_nom[stage] = q
        fill_task_jacobians(self.J_nom[stage], self.ik.stack, projected, self.full_jacobians)
        self.residual_nom[stage] = self.ik.stack.error  # the tasks' errors at the nominal: ρ_s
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
    def build_qp(self, i: int, q: np.ndarray, dq: np.ndarray):
        """Write the QP of tick i (measured state q, dq) from the current nominal."""
        return self.form.build(q, dq, self.terminal_box_active(i))

    def positions(self, x: np.ndarray) -> np.ndarray:
        """The planned positions x_1..x_N (N × n joint positions) of a QP solution."""
        return self.form.positions(x)

    def viable_velocity(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.form.viable_velocity(q)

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
        return max_abs_difference(self.q_nom[0], anchor[0])

    def _nominal_finite(self) -> bool:
        return finite(self.dq_nom_next)

    def _roll_out(self, i: int, anchor) -> None:
        self.rollout_fresh(i, anchor[0])

    def _build(self, i: int, anchor) -> None:
        self.build_qp(i, *anchor)

    def _plan_of(self, result, anchor) -> tuple[np.ndarray, ...]:
        return (self.positions(result.x),)

    def _nominal_first(self) -> tuple[np.ndarray, ...]:
        return (self.q_nom[1].copy(),)
