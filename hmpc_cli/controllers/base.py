"""The one controller interface, its command and per-step statistics, and the shared task stack.

Every controller is built once per run (construction allocates), then ``reset(state)`` and, at
every tick, ``compute(t, state) -> Command``. A command is either a joint torque (torque-controlled
robots) or a joint-position reference for the robot's joint-position loop (position-controlled
robots); ``Controller.mode`` says which. ``last_stats`` describes the last step (status, solver
iterations, solve time, fallback), so QP-based controllers report through the same channel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from hmpc_cli.config import TaskConfig
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.tasks import Task, make_task
from hmpc_cli.trajectories import Reference


def null_space_setting(value: float | None, default: float, model: RobotModel, stack: TaskStack) -> float:
    """A null-space posture setting as given, or, left open, ``default`` on an arm with more joints than
    task rows (a redundant arm, whose null space would drift) and 0 on any other."""
    if value is not None:
        return float(value)
    return default if model.n > stack.size else 0.0


@dataclass
class RobotState:
    q: np.ndarray
    dq: np.ndarray


@dataclass
class Command:
    """Torque mode: ``tau``. Position mode: ``q_ref``, ``dq_ref`` and ``ddq_ref`` for the joint loop."""

    tau: np.ndarray | None = None
    q_ref: np.ndarray | None = None
    dq_ref: np.ndarray | None = None
    ddq_ref: np.ndarray | None = None
    q_nominal: np.ndarray | None = None  # MPCs: the nominal's next joint position (for Fig. 6)


@dataclass
class StepStats:
    status: str = "ok"  # "ok" (no solver), a solver's status, or "fallback:<status>"
    iterations: int = 0
    solve_time_s: float = 0.0
    solver_failed: bool = False
    nominal_fallback: bool = False  # the QP failed and no solved plan was left: the nominal's command went out
    nominal_rollout: bool = False  # MPCs: the nominal was rolled out afresh this tick
    timings_s: dict[str, float] = field(default_factory=dict)


class Controller(Protocol):
    name: str
    mode: Literal["torque", "position"]
    last_stats: StepStats

    def reset(self, state: RobotState) -> None: ...

    def compute(self, t: float, state: RobotState) -> Command: ...


class TaskStack:
    """The tasks (``hmpc_cli.tasks.Task`` objects) in priority order, evaluated against the reference
    at a time index.

    After ``evaluate(k)`` (the model's kinematics updated first) ``errors[j]`` is e^(j) = desired −
    actual, ``jacobians[j]`` the task's Jacobian, and ``desired_velocity[j]``, ``desired_acceleration[j]``
    the reference's; ``update_drift()`` (the kinematics updated with q̇) fills ``drifts[j]`` = J̇q̇.
    The per-task arrays are views into stacked ones (``error``, ``velocity``, ``acceleration``,
    ``drift``: ``size`` rows; ``J``: size × joints; ``slices[j]`` task j's rows, priority order),
    overwritten by the next ``evaluate``; ``weights`` holds the MPC weight of every stacked row.
    ``posture``: the robot's posture [rad], a posture task's target unless it names one.
    """

    def __init__(
        self, tasks: list[TaskConfig], model: RobotModel, reference: Reference, posture: np.ndarray | None = None
    ) -> None:
        rest = np.zeros(model.n) if posture is None else np.asarray(posture, float)
        self.tasks: list[Task] = [make_task(t, rest) for t in tasks]
        self.model = model
        self.reference = reference
        self.kp = [t.kp for t in self.tasks]
        self.kd = [t.kd for t in self.tasks]
        self.stacked_kp = np.concatenate(self.kp) if tasks else np.zeros(0)
        self.stacked_kd = np.concatenate(self.kd) if tasks else np.zeros(0)
        ends = np.cumsum([t.dim for t in self.tasks]).tolist()
        self.slices = [slice(end - t.dim, end) for t, end in zip(self.tasks, ends)]
        self.size = ends[-1] if ends else 0
        self.weights = np.concatenate([np.full(t.dim, t.weight) for t in self.tasks]) if tasks else np.zeros(0)
        self.error = np.zeros(self.size)
        self.velocity = np.zeros(self.size)
        self.acceleration = np.zeros(self.size)
        self.drift = np.zeros(self.size)
        self.J = np.zeros((self.size, model.n))
        self.errors = [self.error[s] for s in self.slices]
        self.desired_velocity = [self.velocity[s] for s in self.slices]
        self.desired_acceleration = [self.acceleration[s] for s in self.slices]
        self.drifts = [self.drift[s] for s in self.slices]
        self.jacobians = [self.J[s] for s in self.slices]
        for task, J in zip(self.tasks, self.jacobians):  # written once, not every tick
            if task.constant_jacobian:
                task.jacobian(model, J)
        self._varying = [(task, J) for task, J in zip(self.tasks, self.jacobians) if not task.constant_jacobian]
        # the reference's time grid as Python floats (``index`` runs every tick)
        self._t0 = float(reference.t[0])
        self._dt = float(reference.t[1] - reference.t[0]) if len(reference.t) > 1 else 1.0
        self._last = len(reference.t) - 1

    def index(self, t: float) -> int:
        return min(max(round((t - self._t0) / self._dt), 0), self._last)

    def evaluate(self, k: int) -> None:
        """Task errors, desired derivatives and Jacobians at reference index k (model already updated)."""
        model, reference = self.model, self.reference
        for j, task in enumerate(self.tasks):
            task.evaluate(reference, k, model, self.errors[j], self.desired_velocity[j], self.desired_acceleration[j])
        for task, J in self._varying:
            task.jacobian(model, J)

    def update_drift(self) -> None:
        """Every task's J̇q̇ (the model's kinematics updated with q̇)."""
        for j, task in enumerate(self.tasks):
            task.drift(self.model, self.drifts[j])
