"""A nonlinear MPC peer on Crocoddyl (``kind: crocoddyl_mpc``; the optional extra ``crocoddyl``): the
same tasks as costs over the same horizon and dt, the rigid-body dynamics of the controllers' model
(Pinocchio, free forward dynamics, Crocoddyl's symplectic Euler: the plant's semi-implicit step), the
torque limits as Box-FDDP's control bounds (issue 34). What linearising along a nominal gives up
against solving the nonlinear problem is the distance between this and the dynamic MPC.

Each stage s of the horizon (the state x_s = (q_s, q̇_s) at t + s dt) costs

    ½ Σ_task w_task ‖e_task(q_s; reference at t + s dt)‖²            (position: the task point's world
                                                                       position; orientation: log(R_dᵀ R);
                                                                       height: its z; posture: q − target)
    + ½ task_velocity_weight w_task ‖ė_task‖² (the task frame's velocity against the reference's)
    + ½ velocity_weight ‖q̇_s‖² + ½ torque_weight ‖u_s − g(q_s)‖²   (running stages)

with w_task each task's ``mpc_weight`` times ``task_weight_scale``, the last stage's tasks times
``terminal_weight`` (and dt: Crocoddyl integrates the running costs over dt, not the terminal one). The
velocity term damps the motion, as the dynamic MPC's Q_d with ``damping_reference: rest``; on a redundant
arm a posture cost (``posture_weight``) holds the null space, as the other controllers' posture task.

Every tick the problem's start is the measured state and its window moves on by one stage (Crocoddyl's
``circularAppend``: the stage that leaves takes the new last reference and comes back at the end), the
previous solution shifted by one stage is the warm start, and ``iterations`` Box-FDDP iterations run (1: a
real-time iteration). The first control goes out, clipped at the limits. A solve that returns non-finite
numbers is a failure: the previous plan's next control goes out (the plan moved on by a stage), counted
as a fallback; the solver's own non-convergence within the iteration budget is not a failure (it is what
a real-time iteration is).
"""

from __future__ import annotations

import time

import numpy as np

from hmpc_cli.config import CrocoddylMpcConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats
from hmpc_cli.errors import ConfigError
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import JointLimits
from hmpc_cli.trajectories import Reference

EXTRA = "crocoddyl"  # pip install -c constraints.txt -e ".[crocoddyl]"
MISSING = (
    f"kind: crocoddyl_mpc needs Crocoddyl, the optional extra '{EXTRA}': "
    f'pip install -c constraints.txt -e ".[{EXTRA}]"'
)


def require_crocoddyl():
    """Crocoddyl, or one line that names the extra to install."""
    try:
        import crocoddyl
    except ImportError:
        raise ConfigError(MISSING) from None
    return crocoddyl


class CrocoddylMpc:
    mode = "torque"

    def __init__(
        self,
        name: str,
        config: CrocoddylMpcConfig,
        tasks: list[TaskConfig],
        model: RobotModel,
        reference: Reference,
        limits: JointLimits,
        dt_s: float,
        posture: np.ndarray | None = None,
    ) -> None:
        croc = self.croc = require_crocoddyl()
        self.name = name
        self.config = config
        self.model = model
        self.reference = reference
        self.dt = dt_s
        self.n = n = model.n
        self.N = config.horizon
        self.posture = np.zeros(n) if posture is None else np.asarray(posture, float)
        self.tasks = list(tasks)
        rows = sum({"position": 3, "orientation": 3, "height": 1}.get(t.kind, n) for t in self.tasks)
        if config.posture_weight is not None:
            self.posture_weight = float(config.posture_weight)
        elif n > rows and not any(t.kind == "posture" for t in self.tasks):
            self.posture_weight = 1e-3 * config.task_weight_scale * min(t.mpc_weight for t in self.tasks)
        else:
            self.posture_weight = 0.0
        self.tau_max = limits.torque_nm.copy()
        self.u_max = config.torque_limit_margin * limits.torque_nm
        import pinocchio

        self._pin = pinocchio
        self._world = pinocchio.ReferenceFrame.LOCAL_WORLD_ALIGNED
        velocity_tasks = [i for i, t in enumerate(tasks) if t.kind != "posture"]
        self._velocity_costs = (
            {f"task{i}_velocity" for i in velocity_tasks} if config.task_velocity_weight > 0 else set()
        )
        self.state = croc.StateMultibody(model.model)
        self.actuation = croc.ActuationModelFull(self.state)
        self._t0 = float(reference.t[0])
        self._last = len(reference.t) - 1
        self._k0 = 0  # the reference index of the problem's first stage
        self._check_build(model)
        running = [self._stage(k, terminal=False) for k in range(self.N)]
        self.problem = croc.ShootingProblem(np.zeros(2 * n), running, self._stage(self.N, terminal=True))
        # one thread: OpenMP's workers spin, and a run's controllers are simulated side by side on the cores
        # (measured: 20 ms a tick instead of 1.2 with two runs on two cores)
        self.problem.nthreads = 1
        self.solver = croc.SolverBoxFDDP(self.problem)
        self.solver.th_stop = config.stopping_tolerance
        self.xs: list[np.ndarray] | None = None
        self.us: list[np.ndarray] | None = None
        self.last_stats = StepStats()

    def _check_build(self, model: RobotModel) -> None:
        """Crocoddyl's forward dynamics against Pinocchio's at one state: its wheels link Pinocchio without
        a version, and built on another one they compute garbage (crocoddyl 3.2.1 on pin 4.1.0: ABA's
        output 9e-310, then a segfault in the solver)."""
        n = self.n
        q = np.asarray(self.posture, float)
        dq = np.linspace(-0.1, 0.1, n)
        tau = model.gravity(q) + 0.5
        action = self.croc.DifferentialActionModelFreeFwdDynamics(
            self.state, self.actuation, self.croc.CostModelSum(self.state, self.actuation.nu)
        )
        data = action.createData()
        action.calc(data, np.concatenate([q, dq]), tau)
        expected = self._pin.aba(model.model, model.model.createData(), q, dq, tau)
        if not np.allclose(data.xout, expected, rtol=1e-9, atol=1e-9):
            raise ConfigError(
                f"crocoddyl {getattr(self.croc, '__version__', '?')} does not compute pinocchio "
                f"{self._pin.__version__}'s dynamics (built on another version): install the pins of "
                'constraints.txt (pip install -c constraints.txt -e ".[crocoddyl]")'
            )

    # -- the problem ------------------------------------------------------------------------------
    def _stage(self, k: int, terminal: bool):
        """The action model of a stage whose reference index is k (its costs' references set)."""
        croc, cfg, state = self.croc, self.config, self.state
        nu = self.actuation.nu
        costs = croc.CostModelSum(state, nu)
        # a running stage's cost is integrated over dt by Crocoddyl; the terminal one is not: times dt here
        scale = cfg.task_weight_scale * (cfg.terminal_weight * self.dt if terminal else 1.0)
        frame = self.model.frame_id
        for i, task in enumerate(self.tasks):
            weight = scale * task.mpc_weight
            if task.kind == "position":
                residual = croc.ResidualModelFrameTranslation(state, frame, np.zeros(3), nu)
                cost = croc.CostModelResidual(state, residual)
            elif task.kind == "height":
                residual = croc.ResidualModelFrameTranslation(state, frame, np.zeros(3), nu)
                activation = croc.ActivationModelWeightedQuad(np.array([0.0, 0.0, 1.0]))
                cost = croc.CostModelResidual(state, activation, residual)
            elif task.kind == "orientation":
                residual = croc.ResidualModelFrameRotation(state, frame, np.eye(3), nu)
                cost = croc.CostModelResidual(state, residual)
            else:  # posture: the joint positions towards its target (the robot's posture by default)
                target = self.posture if task.target_rad is None else np.asarray(task.target_rad, float)
                x_ref = np.concatenate([target, np.zeros(self.n)])
                weights = np.concatenate([np.ones(self.n), np.zeros(self.n)])
                activation = croc.ActivationModelWeightedQuad(weights)
                residual = croc.ResidualModelState(state, x_ref, nu)
                cost = croc.CostModelResidual(state, activation, residual)
            costs.addCost(f"task{i}", cost, weight)
            if f"task{i}_velocity" in self._velocity_costs:  # its velocity error: task-space damping
                rows = {"position": [1, 1, 1, 0, 0, 0], "height": [0, 0, 1, 0, 0, 0]}.get(task.kind, [0, 0, 0, 1, 1, 1])
                activation = croc.ActivationModelWeightedQuad(np.array(rows, float))
                residual = croc.ResidualModelFrameVelocity(state, frame, self._pin.Motion.Zero(), self._world, nu)
                cost = croc.CostModelResidual(state, activation, residual)
                costs.addCost(f"task{i}_velocity", cost, weight * cfg.task_velocity_weight)
        if self.posture_weight > 0:
            x_ref = np.concatenate([self.posture, np.zeros(self.n)])
            activation = croc.ActivationModelWeightedQuad(np.concatenate([np.ones(self.n), np.zeros(self.n)]))
            residual = croc.ResidualModelState(state, x_ref, nu)
            weight = self.posture_weight * (cfg.terminal_weight * self.dt if terminal else 1.0)
            costs.addCost("posture", croc.CostModelResidual(state, activation, residual), weight)
        if not terminal:
            if cfg.velocity_weight > 0:
                weights = np.concatenate([np.zeros(self.n), np.ones(self.n)])
                activation = croc.ActivationModelWeightedQuad(weights)
                residual = croc.ResidualModelState(state, np.zeros(2 * self.n), nu)
                costs.addCost("velocity", croc.CostModelResidual(state, activation, residual), cfg.velocity_weight)
            if cfg.torque_weight > 0:
                residual = croc.ResidualModelControlGrav(state, nu)
                costs.addCost("torque", croc.CostModelResidual(state, residual), cfg.torque_weight)
        dynamics = croc.DifferentialActionModelFreeFwdDynamics(state, self.actuation, costs)
        if not terminal:
            dynamics.u_lb = -self.u_max
            dynamics.u_ub = self.u_max
        action = croc.IntegratedActionModelEuler(dynamics, 0.0 if terminal else self.dt)
        self._set_references(action, k)
        return action

    def _set_references(self, action, k: int) -> None:
        """The stage's task references at reference index k (clamped to the path's end)."""
        k = min(max(k, 0), self._last)
        costs = action.differential.costs.costs
        for i, task in enumerate(self.tasks):
            if task.kind in ("position", "height"):
                costs[f"task{i}"].cost.residual.reference = self.reference.position[k]
            elif task.kind == "orientation":
                costs[f"task{i}"].cost.residual.reference = self.reference.rotation[k]
            if f"task{i}_velocity" in self._velocity_costs:
                twist = self._pin.Motion(self.reference.velocity[k], self.reference.angular_velocity[k])
                costs[f"task{i}_velocity"].cost.residual.reference = twist

    def _move_to(self, k: int) -> None:
        """Make the problem's first stage the one of reference index k: the window moves on stage by
        stage (the stage that leaves comes back at the end with the new last reference); a jump of more
        than the horizon sets every stage afresh."""
        steps = k - self._k0
        if steps == 0:
            return
        problem = self.problem
        if 0 < steps <= self.N:
            for j in range(steps):
                model, data = problem.runningModels[0], problem.runningDatas[0]
                self._set_references(model, self._k0 + self.N + j)
                problem.circularAppend(model, data)
        else:
            for s, model in enumerate(problem.runningModels):
                self._set_references(model, k + s)
        self._set_references(problem.terminalModel, k + self.N)
        self._k0 = k

    # -- one tick ---------------------------------------------------------------------------------
    def reset(self, state: RobotState) -> None:
        self.last_stats = StepStats()
        self.xs = self.us = None

    def compute(self, t: float, state: RobotState) -> Command:
        k = min(max(round((t - self._t0) / self.dt), 0), self._last)
        return Command(tau=self.compute_torque(k, state.q, state.dq))

    def compute_torque(self, k: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        x0 = np.concatenate([q, dq])
        moved = k - self._k0
        self._move_to(k)
        self.problem.x0 = x0
        if self.xs is None or moved < 0 or moved > self.N:  # cold: at rest where the robot is, gravity held
            xs = [x0.copy() for _ in range(self.N + 1)]
            us = list(self.problem.quasiStatic(xs[:-1]))
        else:  # the last plan moved on by the ticks since, its end repeated
            xs = self.xs[moved:] + [self.xs[-1]] * moved
            us = self.us[moved:] + [self.us[-1]] * moved
            xs[0] = x0
        t1 = time.perf_counter()
        self.solver.solve(xs, us, self.config.iterations, False, self.config.initial_regularisation)
        t2 = time.perf_counter()
        stats = StepStats(status="ok", iterations=int(self.solver.iter), solve_time_s=t2 - t1)
        u0 = np.array(self.solver.us[0])
        if np.isfinite(u0).all() and np.isfinite(self.solver.cost):
            self.xs = [np.array(x) for x in self.solver.xs]
            self.us = [np.array(u) for u in self.solver.us]
        else:  # the previous plan's next control, or gravity where there is none
            stats.solver_failed = True
            stats.status = "fallback_plan:non_finite"
            if us and np.isfinite(us[0]).all():
                u0 = np.array(us[0])
            else:
                stats.nominal_fallback = True
                stats.status = "fallback_nominal:non_finite"
                u0 = self.model.gravity(q)
            self.xs = self.us = None
        tau = u0.clip(-self.tau_max, self.tau_max)
        stats.timings_s = {"build": t1 - t0, "solve": t2 - t1}
        self.last_stats = stats
        return tau
