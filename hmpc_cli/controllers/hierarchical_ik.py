"""Hierarchical inverse kinematics (paper eq. 8–10), the position-controlled baseline.

Each task's velocity target is the reference velocity plus gain × error (k^(j) e^(j) with the
task's ``kp``; ``kd`` is unused at the velocity level). The tasks are resolved in priority order
with projected Jacobians and truncated-SVD pseudo-inverses. By default the IK integrates its own
joint reference (the usual set-up for a robot with an embedded joint-position controller: task
errors are taken at the reference, the joint loop tracks it); ``integrate_reference: false`` takes
them at the measured q instead. The command to the joint loop is q_ref(t+dt), the commanded
velocity, and (if the loop uses it) the finite-difference acceleration of the commanded velocity.
On a redundant arm a posture task, k (posture − q) at the lowest priority (``null_space_gain``), keeps
the null space from drifting.
"""

from __future__ import annotations

import time

import numpy as np

from hmpc_cli.config import HierarchicalIkConfig, TaskConfig
from hmpc_cli.controllers.base import Command, RobotState, StepStats, TaskStack, null_space_setting
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.tasks import Hierarchy
from hmpc_cli.trajectories import Reference


class HierarchicalIk:
    mode = "position"

    def __init__(
        self,
        name: str,
        config: HierarchicalIkConfig,
        tasks: list[TaskConfig],
        model: RobotModel,
        reference: Reference,
        dt_s: float,
        posture: np.ndarray | None = None,
    ) -> None:
        self.name = name
        self.config = config
        self.model = model
        self.posture = np.zeros(model.n) if posture is None else np.asarray(posture, float)
        self.stack = TaskStack(tasks, model, reference, self.posture)
        self.null_space_gain = null_space_setting(config.null_space_gain, 10.0, model, self.stack)
        self.hierarchy = Hierarchy([t.dim for t in self.stack.tasks], model.n)
        self.dt = dt_s
        self.q_ref = np.zeros(model.n)
        self.dq_prev = np.zeros(model.n)
        self.last_stats = StepStats()

    def reset(self, state: RobotState) -> None:
        self.q_ref = state.q.copy()
        self.dq_prev = state.dq.copy()
        self.last_stats = StepStats()

    def velocity_command(self, k: int, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hierarchical IK joint velocity at reference index k from joint position q, and the
        projected Jacobians J^(j|pre), stacked (for the MPC's linearisation; overwritten by the next
        call)."""
        self.model.update_kinematics(q)
        stack = self.stack
        stack.evaluate(k)
        targets = stack.velocity + stack.stacked_kp * stack.error
        posture = self.null_space_gain * (self.posture - q) if self.null_space_gain else None
        dq, _ = self.hierarchy.velocity(stack.J, targets, self.config.svd_threshold, posture)
        return dq.copy(), self.hierarchy.projected

    def compute(self, t: float, state: RobotState) -> Command:
        t0 = time.perf_counter()
        base = self.q_ref if self.config.integrate_reference else state.q
        dq, _ = self.velocity_command(self.stack.index(t), base)
        q_next = base + dq * self.dt
        ddq = (dq - self.dq_prev) / self.dt
        self.q_ref = q_next
        self.dq_prev = dq
        self.last_stats = StepStats(solve_time_s=time.perf_counter() - t0)
        return Command(q_ref=q_next, dq_ref=dq, ddq_ref=ddq)
