"""Hierarchical operational space control (the torque-controlled baseline).

Position task above orientation task, each a PD law on the reference with feed-forward
acceleration, resolved with dynamically consistent inverses through the truncated SVD
(``tasks.hierarchical_acceleration``), plus gravity/Coriolis compensation from the model:
tau = M ddq_cmd + b (+ optional joint damping in the remaining null space). It knows nothing of the
torque limits; the actuators clip what it demands, which is how it loses its hierarchy under a
heavy payload.
"""

from __future__ import annotations

import time

import numpy as np

from hmpc_cli.config import OscConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats, TaskStack
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.tasks import hierarchical_acceleration
from hmpc_cli.trajectories import Reference


class Osc:
    mode = "torque"

    def __init__(
        self, name: str, config: OscConfig, tasks: list[TaskConfig], model: RobotModel, reference: Reference
    ) -> None:
        self.name = name
        self.config = config
        self.model = model
        self.stack = TaskStack(tasks, model, reference)
        self.last_stats = StepStats()
        self.projected: list[np.ndarray] = []  # J^(j|pre) of the last compute_torque (MPC linearisation)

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
        jacobians = stack.jacobians
        targets = []
        for j, (J, drift) in enumerate(zip(jacobians, stack.drifts)):
            velocity_error = stack.desired_velocity[j] - J @ dq
            a = stack.desired_acceleration[j] + stack.kd[j] * velocity_error + stack.kp[j] * stack.errors[j]
            targets.append(a - drift)
        M_inv = np.linalg.inv(model.M)
        self.projected = []
        ddq, N = hierarchical_acceleration(jacobians, targets, M_inv, self.config.svd_threshold, self.projected)
        tau = model.M @ ddq + model.b
        if self.config.null_space_damping > 0:
            tau -= N.T @ (self.config.null_space_damping * dq)
        self.last_stats = StepStats(solve_time_s=time.perf_counter() - t0)
        return tau
