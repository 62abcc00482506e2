"""Every controller through the same checks: command shapes, zero error gives no correction, and
the lower-priority task leaves the higher one untouched."""

import dataclasses

import numpy as np
import pytest

from hmpc_cli.config import load_scenario
from hmpc_cli.controllers import RobotState, build_controller
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.runner import build_reference
from tests.conftest import small_scenario

KINDS = ["osc", "hierarchical_ik"]


@pytest.fixture
def built(write_scenario):
    def make(name, reference_change=None):
        config = load_scenario(write_scenario(small_scenario()))
        setup = build_robot_setup(config)
        reference, _, end_index = build_reference(config, setup)
        if reference_change is not None:
            reference = reference_change(reference)
        model = RobotModel.controller_model(setup)
        controller = build_controller(name, config, model, reference, setup.limits, end_index)
        state = RobotState(setup.initial_q.copy(), np.zeros(setup.n))
        controller.reset(state)
        return controller, state, model

    return make


@pytest.mark.parametrize("name", KINDS)
def test_command_shapes(built, name):
    controller, state, _ = built(name)
    command = controller.compute(0.0, state)
    if controller.mode == "torque":
        assert command.tau.shape == (6,) and np.all(np.isfinite(command.tau))
    else:
        assert command.q_ref.shape == command.dq_ref.shape == (6,)
        assert np.all(np.isfinite(command.q_ref))
    assert controller.last_stats.status == "ok"


@pytest.mark.parametrize("name", KINDS)
def test_zero_error_gives_no_correction(built, name):
    controller, state, model = built(name)
    command = controller.compute(0.0, state)  # at rest on the reference's first pose
    if controller.mode == "torque":
        np.testing.assert_allclose(command.tau, model.gravity(state.q), atol=1e-8)
    else:
        np.testing.assert_allclose(command.dq_ref, 0.0, atol=1e-10)
        np.testing.assert_allclose(command.q_ref, state.q, atol=1e-12)


def _rotate_reference(reference):
    from scipy.spatial.transform import Rotation

    extra = Rotation.from_rotvec([0.0, 0.2, 0.1]).as_matrix()
    return dataclasses.replace(reference, rotation=extra @ reference.rotation)


@pytest.mark.parametrize("name", KINDS)
def test_lower_task_leaves_the_higher_one_untouched(built, name):
    base, state, model = built(name)
    rotated, state2, _ = built(name, _rotate_reference)
    c1, c2 = base.compute(0.0, state), rotated.compute(0.0, state2)
    model.update(state.q, state.dq)
    J_pos = model.J[:3].copy()
    if base.mode == "torque":
        delta = c2.tau - c1.tau
        effect = J_pos @ np.linalg.solve(model.M, delta)  # task-1 acceleration caused by the change
    else:
        delta = c2.dq_ref - c1.dq_ref
        effect = J_pos @ delta
    assert np.abs(delta).max() > 1e-3  # the orientation error did change the command
    np.testing.assert_allclose(effect, 0.0, atol=1e-8 * max(1.0, np.abs(delta).max()))
