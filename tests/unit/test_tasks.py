import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hmpc_cli.tasks import (
    hierarchical_acceleration,
    hierarchical_velocity,
    orientation_error,
    truncated_inv_psd,
    truncated_pinv,
)
from tests.unit.test_robots import _model

SINGULAR_Q = np.array([0.3, 0.2, -1.0, 0.4, 0.0, 0.1])  # RS020N with q5 = 0 exactly


def test_orientation_error_is_the_world_rotation_vector():
    R = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    w = np.array([0.05, -0.02, 0.03])
    R_d = Rotation.from_rotvec(w).as_matrix() @ R
    np.testing.assert_allclose(orientation_error(R_d, R), w, atol=1e-12)


def test_truncated_pinv_matches_pinv_when_well_conditioned():
    A = np.random.default_rng(1).normal(size=(3, 6))
    np.testing.assert_allclose(truncated_pinv(A, 1e-6), np.linalg.pinv(A), atol=1e-12)


def test_truncated_pinv_drops_small_singular_values():
    A = np.diag([1.0, 1e-5, 0.0])
    P = truncated_pinv(A, 1e-3)
    np.testing.assert_allclose(P, np.diag([1.0, 0.0, 0.0]))
    S = np.diag([2.0, 1e-6])
    np.testing.assert_allclose(truncated_inv_psd(S, 1e-4), np.diag([0.5, 0.0]))


def _tasks_at(q, dq=None):
    model = _model("rs020n")
    if dq is None:
        model.update_kinematics(q)
    else:
        model.update(q, dq)
    return model, [model.J[:3].copy(), model.J[3:].copy()]


def test_ik_lower_task_acts_in_the_higher_tasks_null_space():
    q = np.array([0.4, 0.3, -1.2, 0.5, -0.8, 0.2])
    _, (J1, J2) = _tasks_at(q)
    v1, v2 = np.array([0.1, -0.2, 0.05]), np.array([0.5, 0.1, -0.3])
    dq1, _ = hierarchical_velocity([J1], [v1], 1e-3)
    dq12, projected = hierarchical_velocity([J1, J2], [v1, v2], 1e-3)
    np.testing.assert_allclose(J1 @ (dq12 - dq1), 0.0, atol=1e-10)
    np.testing.assert_allclose(J1 @ dq12, v1, atol=1e-10)  # the higher task is met exactly
    assert np.abs(dq12 - dq1).max() > 1e-3  # and the lower one really did something
    assert projected[1].shape == (3, 6)


def test_osc_lower_task_acts_in_the_higher_tasks_dynamic_null_space():
    q = np.array([0.4, 0.3, -1.2, 0.5, -0.8, 0.2])
    dq = np.array([0.2, -0.1, 0.3, 0.0, 0.4, -0.2])
    model, (J1, J2) = _tasks_at(q, dq)
    M_inv = np.linalg.inv(model.M)
    a1, a2 = np.array([1.0, -0.5, 0.2]), np.array([2.0, 0.3, -1.0])
    ddq1, _ = hierarchical_acceleration([J1], [a1], M_inv, 1e-6)
    ddq12, _ = hierarchical_acceleration([J1, J2], [a1, a2], M_inv, 1e-6)
    np.testing.assert_allclose(J1 @ ddq12, a1, atol=1e-9)
    np.testing.assert_allclose(J1 @ (ddq12 - ddq1), 0.0, atol=1e-9)
    # the torque of the lower task lies in the range of N1ᵀ: it produces no task-1 acceleration
    tau2 = model.M @ (ddq12 - ddq1)
    np.testing.assert_allclose(J1 @ M_inv @ tau2, 0.0, atol=1e-9)


@pytest.mark.parametrize("threshold", [1e-2, 1e-4])
def test_commands_stay_finite_at_an_exact_singularity(threshold):
    _, (J1, J2) = _tasks_at(SINGULAR_Q)
    assert np.linalg.matrix_rank(np.vstack([J1, J2]), tol=1e-9) == 5
    v1, v2 = np.array([0.1, 0.0, -0.1]), np.array([0.3, -0.4, 0.2])
    dq, _ = hierarchical_velocity([J1, J2], [v1, v2], threshold)
    assert np.all(np.isfinite(dq)) and np.abs(dq).max() < 1e3
    model, (J1, J2) = _tasks_at(SINGULAR_Q, np.zeros(6))
    ddq, N = hierarchical_acceleration([J1, J2], [v1, v2], np.linalg.inv(model.M), threshold)
    assert np.all(np.isfinite(ddq)) and np.abs(ddq).max() < 1e4
    np.testing.assert_allclose(N @ N, N, atol=1e-8)  # still a projector


def test_non_finite_input_gives_nan_for_the_callers_checks_not_an_exception():
    from hmpc_cli.tasks import truncated_inv_psd

    bad = np.full((3, 6), np.nan)
    assert np.isnan(truncated_pinv(bad, 1e-3)).all() and truncated_pinv(bad, 1e-3).shape == (6, 3)
    assert np.isnan(truncated_inv_psd(np.full((3, 3), np.inf), 1e-3)).all()


def test_a_new_kind_of_task_is_one_class(monkeypatch):
    """A one-row task (the task point's height) is a subclass with its rows and evaluate: the stack
    sizes its rows, slices, gains and weights from it, and the OSC drives it as the top priority
    (its commanded acceleration met exactly) beside a 3-row orientation task."""
    from types import SimpleNamespace

    from hmpc_cli.config import OscConfig
    from hmpc_cli.controllers.osc import Osc
    from hmpc_cli.tasks import TASK_KINDS, Task
    from hmpc_cli.trajectories import PosePath

    class HeightTask(Task):
        rows = np.array([2])

        def evaluate(self, reference, k, model, error, velocity, acceleration):
            error[:] = reference.position[k, 2] - model.position[2]
            velocity[:] = reference.velocity[k, 2]
            acceleration[:] = reference.acceleration[k, 2]

    monkeypatch.setitem(TASK_KINDS, "height", HeightTask)
    model = _model("rs020n")
    q0 = np.array([0.1, 0.3, -1.2, 0.2, -0.8, 0.1])
    p0, R0 = model.pose(q0)
    reference = PosePath.from_poses(p0, R0, [(p0 + [0.0, 0.0, 0.05], R0, 1.0, 0.0)], 0.0).sample(np.arange(3) * 1e-3)
    tasks = [
        SimpleNamespace(kind="height", kp=[100.0], kd=[20.0], mpc_weight=4.0),
        SimpleNamespace(kind="orientation", kp=[20.0] * 3, kd=[1.5] * 3, mpc_weight=10.0),
    ]
    osc = Osc("osc", OscConfig(), tasks, model, reference)
    stack = osc.stack
    assert stack.size == 4 and [s.stop - s.start for s in stack.slices] == [1, 3]
    np.testing.assert_array_equal(stack.stacked_rows, [2, 3, 4, 5])
    np.testing.assert_array_equal(stack.weights, [4.0, 10.0, 10.0, 10.0])
    q = q0 + 0.01  # off the reference: both tasks have an error
    dq = np.zeros(6)
    tau = osc.compute_torque(0, q, dq)
    assert stack.errors[0].shape == (1,) and abs(stack.errors[0][0]) > 1e-4
    model.update(q, dq)
    ddq = np.linalg.solve(model.M, tau - model.b)
    target = stack.acceleration[0] + 20.0 * (stack.velocity[0] - model.J[2] @ dq) + 100.0 * stack.error[0]
    assert model.J[2] @ ddq + model.dJdq[2] == pytest.approx(target, rel=1e-9, abs=1e-9)
