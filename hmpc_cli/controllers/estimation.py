"""What the dynamic MPC plans from, when the measurement is not the present state: a state observer
(noise, a plant the model misses) and a predictor over a known actuation delay.

Both step the controller's model as the simulator steps the plant (semi-implicit Euler, one tick):
``model_step``. The observer's gains are ``config.ObserverConfig``'s; the predictor holds the torques
sent and not yet acting, oldest first.
"""

from __future__ import annotations

import numpy as np

from hmpc_cli.config import ObserverConfig
from hmpc_cli.robots.model import RobotModel


def model_step(model: RobotModel, dt: float, q: np.ndarray, dq: np.ndarray, tau: np.ndarray):
    """One tick of the model under torque tau: the semi-implicit Euler step (the simulator's)."""
    dq = dq + dt * model.forward_dynamics(q, dq, tau)
    return q + dt * dq, dq


class StateObserver:
    """The estimate of the present state (``ObserverConfig``): the model's step from the last estimate
    under the torque that acted and the estimated disturbance, corrected by the measurement."""

    def __init__(self, model: RobotModel, dt: float, config: ObserverConfig) -> None:
        self.model, self.dt, self.config = model, dt, config
        self.estimate: tuple[np.ndarray, np.ndarray] | None = None  # (q, q̇); None: none yet
        self.disturbance = np.zeros(model.n)  # the joint torque [N m] the model misses, estimated

    def reset(self) -> None:
        self.estimate = None

    def observe(self, q: np.ndarray, dq: np.ndarray, acting: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimate at the present tick from the measurement (q, dq) and the torque ``acting`` over
        the last tick."""
        if self.estimate is None:  # the first tick: nothing predicted yet
            self.estimate = (q.copy(), dq.copy())
            self.disturbance = np.zeros(self.model.n)
            return self.estimate
        q_hat, dq_hat = self.estimate
        dt, obs = self.dt, self.config
        q_pred, dq_pred = model_step(self.model, dt, q_hat, dq_hat, acting + self.disturbance)
        r_q, r_dq = q - q_pred, dq - dq_pred
        if obs.disturbance_gain:  # the torque that explains the residual, taken in by a share per tick
            unexplained = self.model.mass_matrix(q_hat) @ (r_dq + r_q / dt) / dt
            self.disturbance = self.disturbance + obs.disturbance_gain * unexplained
        q_hat = q_pred + obs.position_gain * r_q
        dq_hat = dq_pred + obs.velocity_gain * r_dq + (obs.position_to_velocity_gain / dt) * r_q
        self.estimate = (q_hat, dq_hat)
        return self.estimate


class DelayPredictor:
    """A known actuation delay of ``delay`` ticks: the torques sent and not yet acting, and the state
    they will have taken the robot to when the next one acts."""

    def __init__(self, model: RobotModel, dt: float, delay: int) -> None:
        self.model, self.dt, self.delay = model, dt, delay
        self.in_flight: list[np.ndarray] = []

    def reset(self, holding: np.ndarray) -> None:
        """Before the first command the drive holds the robot: ``holding`` (its gravity torque) is in flight."""
        self.in_flight = [holding] * self.delay

    def predict(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state ``delay`` ticks ahead: the model's steps under the torques in flight, oldest first."""
        for tau in self.in_flight:
            q, dq = model_step(self.model, self.dt, q, dq, tau)
        return q, dq

    def send(self, tau: np.ndarray) -> np.ndarray:
        """``tau`` joins the queue; the oldest torque in flight reaches the drive now (returned)."""
        acting = self.in_flight[0]
        self.in_flight = [*self.in_flight[1:], tau]
        return acting
