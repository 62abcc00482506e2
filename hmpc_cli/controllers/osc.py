"""Hierarchical operational space control (the torque-controlled baseline).

Position task above orientation task, each a PD law on the reference with feed-forward
acceleration, resolved with dynamically consistent inverses through the truncated SVD
(``tasks.hierarchical_acceleration``), plus gravity/Coriolis compensation from the model:
tau = M ddq_cmd + b − Nᵀ M k q̇ (a deceleration at rate k = ``null_space_damping`` in the remaining
null space, so a redundant arm's null space comes to rest). It knows nothing of the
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
        rows = stack.stacked_rows
        J = model.J[rows]  # the tasks' rows, stacked in priority order
        # each task's PD law on the reference with feed-forward, minus the drift J̇q̇ (all tasks at once)
        targets = (
            stack.acceleration
            + stack.stacked_kd * (stack.velocity - J @ dq)
            + stack.stacked_kp * stack.error
            - model.dJdq[rows]
        )
        self.projected = []
        damping = self.config.null_space_damping > 0
        ddq, P_null = hierarchical_acceleration(
            [J[s] for s in stack.slices],
            [targets[s] for s in stack.slices],
            model.inverse_mass_matrix(q),
            self.config.svd_threshold,
            self.projected,
            null_space=damping,
        )
        tau = model.M @ ddq + model.b
        if damping:  # a joint-space deceleration k q̇, as torque through the inertia, in the null space
            tau -= P_null.T @ (model.M @ (self.config.null_space_damping * dq))
        self.last_stats = StepStats(solve_time_s=time.perf_counter() - t0)
        return tau
