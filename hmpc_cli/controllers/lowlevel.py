"""Low-level loops that turn a controller's command into joint torque.

``JointPositionLoop`` stands in for a position-controlled robot's embedded joint controller:
computed torque on the controller's model, tau = M(q) (a_ff + kp (q_ref(t) − q) + kd (dq_ref − dq)) +
b(q, dq) (one RNEA call), with kp = ω², kd = 2ζω per joint (critically damped by default), a_ff the
reference acceleration when enabled. Controllers send the position to reach at the next tick,
q_ref(t + dt); the loop compares the measured q with the reference now, q_ref(t + dt) − dt dq_ref, so
the loop adds no one-tick lead (which would make it overshoot the commanded velocity by kp dt / kd).
The actuators still saturate in the simulator.
"""

from __future__ import annotations

import numpy as np

from hmpc_cli.config import PositionLoopConfig
from hmpc_cli.controllers.base import Command, RobotState
from hmpc_cli.robots.model import RobotModel


class JointPositionLoop:
    def __init__(self, config: PositionLoopConfig, model: RobotModel, dt_s: float) -> None:
        self.model = model
        self.dt = dt_s
        w, zeta = config.natural_frequency_rad_s, config.damping_ratio
        self.kp = w * w
        self.kd = 2.0 * zeta * w
        self.feedforward = config.feedforward_acceleration

    def torque(self, command: Command, state: RobotState) -> np.ndarray:
        # q_ref is the position to reach at the next tick; the reference *now* is one step behind it
        q_now = command.q_ref - self.dt * command.dq_ref
        a = self.kp * (q_now - state.q) + self.kd * (command.dq_ref - state.dq)
        if self.feedforward and command.ddq_ref is not None:
            a = a + command.ddq_ref
        return self.model.inverse_dynamics(state.q, state.dq, a)


def to_torque(command: Command, state: RobotState, loop: JointPositionLoop | None) -> np.ndarray:
    if command.tau is not None:
        return command.tau
    if loop is None:
        raise ValueError("a position command needs a joint-position loop")
    return loop.torque(command, state)
