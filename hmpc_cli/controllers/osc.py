"""Hierarchical operational space control (the torque-controlled baseline).

Position task above orientation task, each a PD law on the reference with feed-forward
acceleration, resolved with dynamically consistent inverses through the truncated SVD
(``tasks.hierarchical_acceleration``, compiled: ``tasks.Hierarchy``), plus gravity/Coriolis compensation from the model:
tau = M ddq_cmd + b + Nᵀ M (k_p (posture − q) − k_d q̇) (in the remaining null space, a posture task:
a deceleration at rate k_d = ``null_space_damping`` and, on a redundant arm by default, a stiffness
k_p = ``null_space_stiffness`` towards ``robot.posture_rad``, so the null space comes to rest where it
started instead of drifting). It knows nothing of the
torque limits; the actuators clip what it demands, which is how it loses its hierarchy under a
heavy payload.
"""

from __future__ import annotations

import time

import numpy as np

from hmpc_cli.config import OscConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats, TaskStack, null_space_setting
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.task_kernels import osc_torque
from hmpc_cli.tasks import Hierarchy
from hmpc_cli.trajectories import Reference


class Osc:
    mode = "torque"

    def __init__(
        self,
        name: str,
        config: OscConfig,
        tasks: list[TaskConfig],
        model: RobotModel,
        reference: Reference,
        posture: np.ndarray | None = None,
    ) -> None:
        self.name = name
        self.config = config
        self.model = model
        self.posture = np.zeros(model.n) if posture is None else np.asarray(posture, float)
        self.stack = TaskStack(tasks, model, reference, self.posture)
        kp = null_space_setting(config.null_space_stiffness, 100.0, model, self.stack)
        redundant = model.n > self.stack.size  # default damping: critical with the posture's stiffness
        kd = config.null_space_damping
        self.null_space_stiffness = kp
        self.null_space_damping = float(kd) if kd is not None else (2.0 * np.sqrt(kp) if redundant else 10.0)
        self.last_stats = StepStats()
        self.hierarchy = Hierarchy([t.dim for t in self.stack.tasks], model.n)
        self.projected = self.hierarchy.projected  # J^(j|pre) of the last compute_torque, stacked (MPC linearisation)
        self.mass_inverse = np.zeros((model.n, model.n))  # M⁻¹ at the last compute_torque's q (the kernel's)

    def reset(self, state: RobotState) -> None:
        self.last_stats = StepStats()

    def compute(self, t: float, state: RobotState) -> Command:
        return Command(tau=self.compute_torque(self.stack.index(t), state.q, state.dq))

    def compute_torque(self, k: int, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The OSC torque at reference index k and state (q, dq); also used for nominal rollouts."""
        t0 = time.perf_counter()
        model, stack = self.model, self.stack
        model.update(q, dq)
        stack.evaluate(k)
        stack.update_drift()
        # each task's PD law on the reference with feed-forward, minus the drift J̇q̇, resolved hierarchically;
        # τ = M q̈ + b and the posture task's acceleration through M in the null space: compiled
        # (``task_kernels.osc_torque``, which spells it out)
        h = self.hierarchy
        tau = np.empty(model.n)
        osc_torque(
            stack.J, h.ends, stack.acceleration, stack.velocity, stack.error, stack.drift, stack.stacked_kp,
            stack.stacked_kd, q, dq, model.M, model.b, float(self.config.svd_threshold), self.null_space_stiffness,
            self.null_space_damping, self.posture, self.mass_inverse, h.result, h.P_null, h.projected, tau,
        )  # fmt: skip
        self.last_stats = StepStats(solve_time_s=time.perf_counter() - t0)
        return tau
