"""What both MPCs share (controllers/mpc.py) and the joint-position loop: the fallback plan, the tick
it runs out at, the terminal box; fast tests for faults the closed-loop tests alone used to catch."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.controllers import RobotState
from hmpc_cli.controllers.mpc import PlanBuffer, box_about
from hmpc_cli.qp import QpResult, QpSolver
from tests.conftest import CONFIGS, build_from_scenario


def test_a_stored_plan_moves_on_one_stage_per_advance_until_one_is_left():
    stages = np.arange(4.0)[:, None] * np.ones((4, 2))
    plans = PlanBuffer((4, 2))
    plans.store(stages)
    for k in range(1, 4):
        assert plans.advance() and np.array_equal(plans.first()[0], stages[k])
    assert not plans.advance() and plans.left == 0  # its last stage was used: nothing left to move on to


def test_after_one_solved_tick_the_plan_carries_n_minus_1_failed_ticks_then_the_nominal(monkeypatch):
    built = build_from_scenario(CONFIGS / "singularity.yaml", "kinematic_mpc")
    mpc, state = built.controller, built.state
    N = mpc.N
    command = mpc.compute(0.0, state)
    assert not mpc.last_stats.solver_failed
    failed = QpResult(np.full(mpc.qp.n, np.nan), "MaxIterations", False, 1, 0.0)
    monkeypatch.setattr(QpSolver, "solve", lambda self: failed)
    used_plan = []
    for k in range(1, N + 2):
        state = RobotState(command.q_ref.copy(), command.dq_ref.copy())
        command = mpc.compute(k * mpc.dt, state)
        stats = mpc.last_stats
        assert stats.solver_failed and np.isfinite(command.q_ref).all()
        used_plan.append(not stats.nominal_fallback)
    assert used_plan == [True] * (N - 1) + [False, False]  # the plan's N stages: the first went out when solved


def test_the_box_about_a_centre_narrows_and_never_widens():
    lo, hi = np.array([-1.0, 0.0, -5.0]), np.array([1.0, 0.5, 5.0])
    box_about(lo, hi, np.array([0.9, 0.0, 0.0]), 0.2)
    np.testing.assert_array_equal(lo, [0.7, 0.0, -0.2])
    np.testing.assert_array_equal(hi, [1.0, 0.2, 0.2])
    lo, hi = np.zeros(1) - 1, np.ones(1)
    box_about(lo, hi, np.array([2.0]), 0.1, scale=0.5)  # velocities as per-tick differences
    np.testing.assert_allclose([lo[0], hi[0]], [0.95, 1.0])


def test_the_joint_position_loop_asks_nothing_of_a_robot_on_its_reference_now():
    """Controllers send the position for the next tick; the loop compares with the reference now
    (q_ref − dt dq_ref): a robot exactly there, at the commanded velocity, gets the torque that holds
    that motion (no acceleration), not a one-tick lead's kp dt dq_ref."""
    from hmpc_cli.config import PositionLoopConfig
    from hmpc_cli.controllers.base import Command
    from hmpc_cli.controllers.lowlevel import JointPositionLoop

    built = build_from_scenario(CONFIGS / "singularity.yaml", "hierarchical_ik")
    model, dt = built.controller.model, 1e-3
    loop = JointPositionLoop(PositionLoopConfig(feedforward_acceleration=False), model, dt)
    q, dq = built.state.q + 0.1, np.full(model.n, 0.3)
    command = Command(q_ref=q + dt * dq, dq_ref=dq, ddq_ref=np.zeros(model.n))
    tau = loop.torque(command, RobotState(q, dq))
    np.testing.assert_allclose(tau, model.inverse_dynamics(q, dq, np.zeros(model.n)), rtol=0, atol=1e-9)


@pytest.mark.parametrize("sigma", [0.2, 0.05])
def test_the_truncated_svd_compares_singular_values_not_their_squares(sigma):
    from hmpc_cli.tasks import truncated_pinv

    threshold = 0.1  # 0.2 is kept (its square, 0.04, is below the threshold); 0.05 and 0.01 are dropped
    P = truncated_pinv(np.diag([1.0, sigma, 0.01]), threshold)
    np.testing.assert_allclose(P, np.diag([1.0, 1.0 / sigma if sigma > threshold else 0.0, 0.0]), rtol=1e-14)
