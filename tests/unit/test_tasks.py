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
