"""The dynamic MPC's state observer and delay predictor (hmpc_cli.controllers.estimation), each on its own."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.config import ObserverConfig
from hmpc_cli.controllers.estimation import DelayPredictor, StateObserver, model_step
from tests.conftest import CONFIGS

DT = 1e-3


@pytest.fixture(scope="module")
def model():
    from hmpc_cli.robots.model import RobotModel
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.scenario import load_scenario

    setup = build_robot_setup(load_scenario(CONFIGS / "ci" / "payload_short.yaml"))
    return RobotModel.controller_model(setup)


@pytest.fixture(scope="module")
def start(model):
    q = np.array([0.1, 0.4, -1.1, 0.2, -0.9, 0.3])
    return q, np.array([0.2, -0.1, 0.3, 0.0, 0.1, -0.2]), model.gravity(q)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_the_predictor_steps_the_model_under_every_torque_in_flight_oldest_first(model, start, delay):
    q, dq, hold = start
    predictor = DelayPredictor(model, DT, delay)
    predictor.reset(hold)
    sent = [hold + k for k in range(1, 6)]
    acting = [predictor.send(tau) for tau in sent]
    # the drive gets the holding torque for the first ``delay`` ticks, then each torque ``delay`` late
    expected = [hold] * delay + sent[: len(sent) - delay]
    assert all(np.array_equal(a, e) for a, e in zip(acting, expected))
    in_flight = sent[len(sent) - delay :]
    qp, dqp = predictor.predict(q, dq)
    qe, dqe = q, dq
    for tau in in_flight:  # one model step per torque still in flight, none skipped, in order
        qe, dqe = model_step(model, DT, qe, dqe, tau)
    np.testing.assert_array_equal(qp, qe)
    np.testing.assert_array_equal(dqp, dqe)
    if delay > 1:  # the order matters: the same torques reversed take the robot elsewhere
        qr, _ = q, dq
        for tau in reversed(in_flight):
            qr, _ = model_step(model, DT, qr, _, tau)
        assert np.abs(qr - qp).max() > 1e-12


def test_the_observer_stays_on_a_measurement_that_is_the_models_state(model, start):
    q, dq, hold = start
    observer = StateObserver(model, DT, ObserverConfig())
    estimate = observer.observe(q, dq, hold)
    for _ in range(20):
        q, dq = model_step(model, DT, q, dq, hold)
        estimate = observer.observe(q, dq, hold)
    np.testing.assert_allclose(estimate[0], q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(estimate[1], dq, rtol=0, atol=1e-9)


def test_the_observer_corrects_by_its_gains_shares_of_the_residual(model, start):
    """One tick from a known estimate: q̂ = q_pred + a r_q, q̂̇ = q̇_pred + b r_q̇ + (c / dt) r_q."""
    q, dq, hold = start
    config = ObserverConfig(position_gain=0.3, velocity_gain=0.1, position_to_velocity_gain=0.05, disturbance_gain=0)
    observer = StateObserver(model, DT, config)
    observer.observe(q, dq, hold)  # the first tick takes the measurement
    q_pred, dq_pred = model_step(model, DT, q, dq, hold)
    r_q, r_dq = np.full(6, 1e-4), np.full(6, -2e-3)
    q_hat, dq_hat = observer.observe(q_pred + r_q, dq_pred + r_dq, hold)
    np.testing.assert_allclose(q_hat, q_pred + 0.3 * r_q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dq_hat, dq_pred + 0.1 * r_dq + (0.05 / DT) * r_q, rtol=0, atol=1e-12)


def test_the_disturbance_estimate_converges_to_a_constant_torque_the_model_misses(model, start):
    q, dq, hold = start
    missing = np.array([3.0, -5.0, 2.0, 0.5, -0.4, 0.2])  # N m the plant has and the model does not
    observer = StateObserver(model, DT, ObserverConfig(disturbance_gain=0.02))
    observer.observe(q, dq, hold)
    for _ in range(600):
        q, dq = model_step(model, DT, q, dq, hold + missing)
        observer.observe(q, dq, hold)
    np.testing.assert_allclose(observer.disturbance, missing, rtol=0.02, atol=0.05)
