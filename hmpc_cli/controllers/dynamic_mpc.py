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

Cost: Σ_{s=1..N} ‖ρ_s + Ĵ_s (q̂_s − q_s)‖²_W + (q̇_s − v_s)ᵀ Q_d (q̇_s − v_s) + (q_s − q̂_s)ᵀ Q_p (q_s − q̂_s)
+ Σ_{s=0..N−1} u_sᵀ Q_u u_s
+ (u_s − û_s)ᵀ Q_n (u_s − û_s) + (u_s − u_{s−1})ᵀ Q_r (u_s − u_{s−1})
+ (δu_s − δu_{s−1})ᵀ Q_c (δu_s − δu_{s−1}), δu = u − û, with v_s the nominal's velocity
(``damping_reference: nominal``, the default) or 0 (``rest``, the paper's), Q_c the rate of the
plan's correction of the nominal torque (``correction_rate_weight``: the plan may depart from OSC's
torque by any amount, not change that departure from one tick to the next; without it the plan,
re-made from the measurement every tick, is a feedback of near-deadbeat gain that one tick of delay
or a quantised encoder sets ringing between the torque limits), Ĵ_s the stacked task
Jacobians at the nominal (each task's own by default; the projected J^(j|pre) of the nominal OSC
with ``task_jacobians: projected``), ρ_s the nominal's task residual (kept only with
``keep_residual``), û the nominal's OSC torques, u_{−1} the torque applied at the last tick and
û_{−1} the nominal's torque then.
Q_p (``nominal_position_weight``, small) is not the paper's: the task rows see only the task space,
so on a redundant arm nothing else holds the plan's null space to the nominal's, and the plan's
self-motion, unstable under gravity, drifted away from the nominal's (which the nominal OSC damps).
Q_d is read, by default, on the paper's normalised-time velocity σ q̇ (eq. 14, σ = N dt): taken
on q̇ in rad/s, the paper's Q_d = 1e-4 outweighs Q_e = 10 so much that each plan slows the motion
noticeably and the lag compounds tick after tick (``normalized_time: false`` takes it literally).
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

from hmpc_cli.config import DynamicMpcConfig, JointImpedanceConfig, OscConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats
from hmpc_cli.controllers.dynamic_cost import DynamicCost, TickTerms
from hmpc_cli.controllers.dynamic_qp import FORMS
from hmpc_cli.controllers.estimation import DelayPredictor, StateObserver
from hmpc_cli.controllers.mpc import RecedingHorizon, box_about, fill_task_jacobians
from hmpc_cli.controllers.osc import Osc
from hmpc_cli.controllers.stage_kernels import correction_rate_reference, linear_stage, task_cost
from hmpc_cli.qp import INFINITY, QpData, QpSolver
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference
from hmpc_cli.vectors import finite, max_abs_difference


class Linearisation:
    """The nominal over stages 0..N and its discrete linear model: arrays of N + 1 stages (``x``, ``u``,
    ``A``, ``B``, ``r``, ``J``, ``residual``, ``P_q``, ``lin_q``) that move on by one stage per ``shift``.

    Each array is a window of N + 1 rows into a buffer of twice that many; a shift advances the window
    one row (the arrays are re-pointed: hold them across a shift and they are stale), and once it
    reaches the buffer's end its first N rows are copied back to the start, so a shift copies one stage
    on average instead of N (the nine arrays are ~108 KB at N = 40, n = 6: ~15 µs a tick). The new last
    stage holds whatever the buffer held there: the MPC writes it whole (``DynamicMpc._stage``)."""

    NAMES = ("x", "u", "A", "B", "r", "J", "residual", "P_q", "lin_q")  # the arrays (their shapes: __init__)

    def __init__(self, N: int, n: int, task_rows: int) -> None:
        self.stages = N + 1
        shapes = {
            "x": (2 * n,),
            "u": (n,),
            "A": (2 * n, 2 * n),
            "B": (2 * n, n),
            "r": (2 * n,),
            "J": (task_rows, n),
            "residual": (task_rows,),
            "P_q": (n, n),  # the stage's task cost: q-block of P and linear term
            "lin_q": (n,),
        }
        self._buffers = {name: np.zeros((2 * self.stages, *shapes[name])) for name in self.NAMES}
        self.offset = 0
        self._point()

    def _point(self) -> None:
        o, rows = self.offset, self.stages
        for name, buffer in self._buffers.items():
            setattr(self, name, buffer[o : o + rows])

    def shift(self) -> None:
        """Stage k + 1 becomes stage k; the last stage is left to be written."""
        rows = self.stages
        if self.offset + rows == 2 * rows:  # at the buffer's end: the window's later N stages to its start
            for buffer in self._buffers.values():
                buffer[: rows - 1] = buffer[self.offset + 1 :]
            self.offset = 0
        else:
            self.offset += 1
        self._point()


class DynamicMpc(RecedingHorizon):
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
        posture: np.ndarray | None = None,
    ) -> None:
        plan_shapes = (config.horizon, 2 * model.n), (config.horizon, model.n)  # states x_1..x_N, torques u_0..u_N−1
        self._setup_horizon(name, config, model.n, dt_s, end_index, *plan_shapes)
        self.model = model
        n, N = self.n, self.N
        nominal = OscConfig(
            svd_threshold=config.svd_threshold,
            null_space_damping=config.null_space_damping,
            null_space_stiffness=config.null_space_stiffness,
        )
        self.osc = Osc(f"{name}/nominal", nominal, tasks, model, reference, posture)
        self.reference_length = len(reference)
        self.lin = Linearisation(N, n, self.osc.stack.size)
        self.nominal_step = 0
        self.cost = DynamicCost.from_config(config, n, dt_s, self.osc.stack.weights)  # every weight, once
        self._two_Q_c = np.broadcast_to(2.0 * self.cost.Q_c, (n,)).astype(float)  # the rate reference's weight
        self._u_hat_prev: np.ndarray | None = None  # the nominal's torque at the last tick (û_{−1})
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
        self.x_lo_all = np.tile(self.x_lo, (N, 1))
        self.x_hi_all = np.tile(self.x_hi, (N, 1))
        # the QP, in the formulation asked for: from the cost model, the linearisation and the bounds
        self.form = FORMS[config.formulation](self.cost, self.lin, self.u_max, self.semi_implicit)
        self.qp = self.form.qp
        self.solver = QpSolver(self.qp, config.solver, tolerance=config.solver_tolerance, **config.solver_settings)
        self.delay = config.delay_compensation_steps or 0  # None (a config built in code): the robot's, 0
        self.predictor = DelayPredictor(model, dt_s, self.delay)  # the torques sent and not yet acting
        self.observer = StateObserver(model, dt_s, config.observer) if config.observer is not None else None
        self._acting = np.zeros(n)  # the torque acting over the present tick (the observer's input)
        self.anchor = np.zeros(2 * n)
        self._linearisation_s = 0.0  # the nominal's linearisation is timed apart (``_stage``)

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
        fill_task_jacobians(lin.J[s], self.osc.stack, self.osc.projected, self.full_jacobians)
        lin.residual[s] = self.osc.stack.error  # the tasks' errors, stacked
        self._stage_task_terms(s)
        t0 = time.perf_counter()
        ddq_dq, ddq_dv, M_inv = self.model.forward_dynamics_derivatives(q, dq, u)
        x_next = np.empty(2 * n)
        # A = I + dt [[0, I], [∂q̈/∂q, ∂q̈/∂q̇]], B = dt [0; M⁻¹]; semi-implicit (q_{k+1} = q_k + dt q̇_{k+1}):
        # the position rows are dt × the velocity rows plus [I, 0]; r = x_next − A x − B u
        linear_stage(ddq_dq, ddq_dv, M_inv, self.model.data.ddq, x, u, dt, self.semi_implicit, lin.A[s], lin.B[s],
                     lin.r[s], x_next)  # fmt: skip
        self._linearisation_s += time.perf_counter() - t0
        return x_next

    def rollout_fresh(self, i: int, x: np.ndarray) -> None:
        self.form.rolled_out()
        for s in range(self.N + 1):
            x = self._stage(s, i + s, x)
        self._x_after = x
        self.nominal_step = i

    def advance_nominal(self, i: int) -> None:
        while self.nominal_step < i:
            self.lin.shift()
            self.nominal_step += 1
            self._x_after = self._stage(self.N, self.nominal_step + self.N, self._x_after)
            self.form.shifted()

    # -- shared pieces ------------------------------------------------------------------------------
    def _stage_task_terms(self, s: int) -> None:
        """Stage s's q-block of P (2 ĴᵀWĴ) and the q part of the linear term, kept with the nominal
        (they depend on it alone, so a shifted nominal computes them for its new stage only)."""
        lin, cost = self.lin, self.cost
        task_cost(lin.J[s], cost.w, lin.x[s, : self.n], lin.residual[s], cost.keep_residual, cost.Q_p, lin.P_q[s],
                  lin.lin_q[s])  # fmt: skip

    def damping_target(self) -> np.ndarray | None:
        """The velocities Q_d damps stages 1..N towards: the nominal's (``damping_reference: nominal``),
        else None (rest)."""
        return self.lin.x[1 : self.N + 1, self.n :] if self.cost.damped_to_nominal else None

    def rate_reference(self) -> np.ndarray | None:
        """2 Q_c ρ_k per stage k = 0..N−1 (ρ_k = û_k − û_{k−1}, û_{−1} the nominal's torque at the last
        tick): the correction-rate term's linear part is −(this)ᵀ Δu_k; None without that term."""
        if not self.cost.correction_weighted:
            return None
        u_hat = self.lin.u[: self.N]
        before = self._u_hat_prev if self._u_hat_prev is not None else u_hat[0]
        rho = np.empty_like(u_hat)
        correction_rate_reference(u_hat, before, self._two_Q_c, rho)  # (four numpy calls: ~10 µs in the loop)
        return rho

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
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
        box_about(lo[-1], hi[-1], x_hat, eps)
        return lo, hi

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
        tick = TickTerms(self.tau_prev, *self.state_bounds(), self.damping_target(), self.rate_reference())
        self.form.build(x0, tick)
        return self.qp

    def unpack(
        self, delta: np.ndarray, x0: np.ndarray, G_delta: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(states x_1..x_N, torques u_0..u_{N-1}) of a QP solution δ (condensed: ``G_delta`` is
        G δ where the solver computed it, else None)."""
        return self.form.unpack(delta, x0, G_delta)

    # -- the controller interface -------------------------------------------------------------------
    def reset(self, state: RobotState) -> None:
        if self.observer is not None:
            self.observer.reset()
        # before the first command the drive holds the robot: the torques in flight are its gravity torque
        self.predictor.reset(np.clip(self.model.gravity(state.q), -self.tau_max, self.tau_max))
        self.anchor = np.concatenate([state.q, state.dq])
        self.rollout_fresh(0, self.anchor)
        self.tau_prev = np.clip(self.lin.u[0], -self.tau_max, self.tau_max)
        self._u_hat_prev = self.tau_prev.copy()
        self.plans.left = 0
        self.last_stats = StepStats()

    def compute(self, t: float, state: RobotState) -> Command:
        n = self.n
        if self.observer is not None:  # the estimate stands for the measurement from here on
            state = RobotState(*self.observer.observe(state.q, state.dq, self._acting))
        if self.delay:  # plan for the tick this torque will act at, from the state predicted for it
            q_pred, dq_pred = self.predictor.predict(state.q, state.dq)
            state = RobotState(q_pred, dq_pred)
            t = t + self.delay * self.dt
        i = self.osc.stack.index(t)
        measured = np.concatenate([state.q, state.dq])
        x0 = self.anchor if self.config.anchor == "command" else measured
        if max_abs_difference(x0[:n], state.q) > self.config.anchor_tolerance_rad:
            x0 = measured
        (x1, u0), stats = self._receding_step(i, x0)
        tau = u0 + self.kp * (x0[:n] - state.q) + self.kd * (x0[n:] - state.dq)
        tau = tau.clip(-self.tau_max, self.tau_max)  # (the method: np.clip's wrapper costs 3 µs a call)
        self.tau_prev = tau
        u_hat = self.lin.u[0]  # a blown-up nominal's is no reference for the next tick's correction
        self._u_hat_prev = u_hat.copy() if finite(u_hat) else tau.copy()
        if self.delay:  # the oldest torque in flight reaches the drive now; this one joins the queue
            self._acting = self.predictor.send(tau)
        else:
            self._acting = tau
        self.anchor = x1
        self.last_stats = stats
        return Command(tau=tau, q_nominal=self.lin.x[1, :n].copy())

    # -- the receding-horizon hooks (``RecedingHorizon``); the anchor is x0 = [q; q̇] ---------------
    def _nominal_drift(self, x0: np.ndarray) -> float:
        return max_abs_difference(self.lin.x[0, : self.n], x0[: self.n])

    def _nominal_finite(self) -> bool:
        return finite(self._x_after)

    def _roll_out(self, i: int, x0: np.ndarray) -> None:
        self.rollout_fresh(i, x0)

    def _build(self, i: int, x0: np.ndarray) -> None:
        self.build_qp(x0)
        self.last_x0 = x0

    def _plan_of(self, result, x0: np.ndarray) -> tuple[np.ndarray, ...]:
        return self.unpack(result.x, x0, result.Cx)  # new arrays: their rows serve as they are

    def _nominal_first(self) -> tuple[np.ndarray, ...]:
        return self.lin.x[1].copy(), np.clip(self.lin.u[0], -self.u_max, self.u_max)
