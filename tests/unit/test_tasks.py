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


def test_the_one_row_height_task_is_driven_first():
    """A one-row task (the task point's height, one class and one schema entry): the stack sizes its
    rows, slices, gains, weights and Jacobian from it, and the OSC drives it as the top priority (its
    commanded acceleration met exactly) beside a 3-row orientation task."""
    from hmpc_cli.config import HeightTaskConfig, OrientationTaskConfig, OscConfig
    from hmpc_cli.controllers.osc import Osc
    from hmpc_cli.trajectories import PosePath

    model = _model("rs020n")
    q0 = np.array([0.1, 0.3, -1.2, 0.2, -0.8, 0.1])
    p0, R0 = model.pose(q0)
    reference = PosePath.from_poses(p0, R0, [(p0 + [0.0, 0.0, 0.05], R0, 1.0, 0.0)], 0.0).sample(np.arange(3) * 1e-3)
    tasks = [
        HeightTaskConfig(kind="height", kp=[100.0], kd=[20.0], mpc_weight=4.0),
        OrientationTaskConfig(kind="orientation", kp=[20.0] * 3, kd=[1.5] * 3, mpc_weight=10.0),
    ]
    osc = Osc("osc", OscConfig(), tasks, model, reference)
    stack = osc.stack
    assert stack.size == 4 and [s.stop - s.start for s in stack.slices] == [1, 3]
    model.update(q0, np.zeros(6))
    stack.evaluate(0)
    np.testing.assert_array_equal(stack.J, model.J[[2, 3, 4, 5]])  # its Jacobian: the frame's z row
    np.testing.assert_array_equal(stack.weights, [4.0, 10.0, 10.0, 10.0])
    q = q0 + 0.01  # off the reference: both tasks have an error
    dq = np.zeros(6)
    tau = osc.compute_torque(0, q, dq)
    assert stack.errors[0].shape == (1,) and abs(stack.errors[0][0]) > 1e-4
    model.update(q, dq)
    ddq = np.linalg.solve(model.M, tau - model.b)
    target = stack.acceleration[0] + 20.0 * (stack.velocity[0] - model.J[2] @ dq) + 100.0 * stack.error[0]
    assert model.J[2] @ ddq + model.dJdq[2] == pytest.approx(target, rel=1e-9, abs=1e-9)


POSTURE = {"kind": "posture", "kp": [30.0] * 6, "kd": [11.0] * 6, "mpc_weight": 0.01}


def test_a_posture_task_from_yaml_is_joint_space_and_replaces_the_built_in_posture(write_scenario):
    """issue 32: a posture task written in the file (joint space, the lowest priority) is the stack's
    last task, J = I, error = target − q; where one is given the controllers add no posture of their own."""
    from hmpc_cli.controllers.hierarchical_ik import HierarchicalIk
    from hmpc_cli.controllers.osc import Osc
    from hmpc_cli.robots.model import RobotModel
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.runner import build_reference
    from hmpc_cli.scenario import load_scenario
    from tests.conftest import small_scenario

    data = small_scenario()
    data["tasks"].append(dict(POSTURE, target_rad=[0.0, 0.5, -1.0, 0.0, -1.0, 0.0]))
    config = load_scenario(write_scenario(data))
    assert config.tasks[-1].kind == "posture"
    setup = build_robot_setup(config)
    reference, _, _ = build_reference(config, setup)
    model = RobotModel.controller_model(setup)
    osc = Osc("osc", config.controllers["osc"], config.tasks, model, reference, setup.initial_q)
    stack = osc.stack
    assert stack.size == 12 and stack.slices[-1] == slice(6, 12)
    q = np.array(setup.initial_q, float) + 0.05
    model.update(q, np.zeros(6))
    stack.evaluate(0)
    np.testing.assert_array_equal(stack.jacobians[-1], np.eye(6))
    np.testing.assert_allclose(stack.errors[-1], np.array(config.tasks[-1].target_rad) - q, rtol=0, atol=1e-15)
    assert osc.null_space_stiffness == 0.0  # the stack has as many rows as joints and more
    ik = HierarchicalIk("ik", config.controllers["hierarchical_ik"], config.tasks, model, reference, 1e-3)
    assert ik.null_space_gain == 0.0


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda t: t.insert(0, dict(POSTURE)), "the posture task is the lowest priority: it must come last"),
        (lambda t: t.append(dict(POSTURE, kp=[1.0, 2.0])), "tasks.2.kp: has 2 values, the robot has 6 joints"),
        (lambda t: t.append(dict(POSTURE, target_rad=[0.0])), "tasks.2.target_rad: has 1 values"),
        (
            lambda t: t.__setitem__(0, {"kind": "pose", "kp": [1] * 3, "kd": [1] * 3}),
            "tasks.0.kind: 'pose' is not one of",
        ),
        (lambda t: t.__setitem__(0, {"kp": [1] * 3, "kd": [1] * 3}), "tasks.0.kind: required key is missing"),
        (
            lambda t: t.__setitem__(0, {"kind": "height", "kp": [1] * 3, "kd": [1]}),
            "tasks.0.kp: list should have at most 1",
        ),
        (lambda t: t.append({"kind": "height", "kp": [1], "kd": [1]}), "a height task and a position task"),
        (lambda t: t[1].__setitem__("kpp", [1] * 3), "tasks.1.kpp: unknown key; did you mean 'kp'?"),
    ],
)
def test_bad_tasks_are_one_line_naming_the_task(write_scenario, change, message):
    from hmpc_cli.errors import ConfigError
    from hmpc_cli.scenario import load_scenario
    from tests.conftest import small_scenario

    data = small_scenario()
    change(data["tasks"])
    with pytest.raises(ConfigError) as info:
        load_scenario(write_scenario(data))
    assert message in str(info.value), str(info.value)


def _reference_velocity(jacobians, targets, threshold, null_velocity):
    """The resolution written in numpy, step by step as the docstring says (what the kernel replaced)."""
    n = jacobians[0].shape[1]
    dq, P_null, projected = np.zeros(n), np.eye(n), []
    for J, v in zip(jacobians, targets):
        J_pre = J @ P_null
        J_pre_pinv = truncated_pinv(J_pre, threshold)
        dq += J_pre_pinv @ (v - J @ dq)
        P_null = P_null - J_pre_pinv @ J_pre
        projected.append(J_pre)
    return dq + P_null @ null_velocity, projected


def _reference_acceleration(jacobians, targets, M_inv, threshold):
    n = M_inv.shape[0]
    ddq, P_null, projected = np.zeros(n), np.eye(n), []
    for J, a in zip(jacobians, targets):
        J_pre = J @ P_null
        X = M_inv @ J_pre.T
        J_bar = X @ truncated_inv_psd(J_pre @ X, threshold)
        ddq += J_bar @ (a - J @ ddq)
        P_null = P_null - J_bar @ J_pre
        projected.append(J_pre)
    return ddq, P_null, projected


@pytest.mark.parametrize("dims", [(3, 3), (3, 3, 6), (1, 3), (6,)])
def test_the_compiled_resolutions_are_the_numpy_ones_on_random_and_rank_deficient_stacks(dims):
    rng = np.random.default_rng(sum(dims))
    n = 6
    for trial in range(200):
        jacobians = [rng.normal(size=(d, n)) for d in dims]
        if trial % 2 and len(dims) > 1:  # a lower task repeating a row of the first: singular once projected
            jacobians[1][0] = jacobians[0][0]
        if trial % 5 == 0:  # the first task itself rank-deficient
            jacobians[0][-1] = 0.5 * jacobians[0][0]
        targets = [rng.normal(size=d) for d in dims]
        A = rng.normal(size=(n, n))
        M_inv = A @ A.T + 0.05 * np.eye(n)
        threshold = (1e-4, 1e-2, 0.3)[trial % 3]
        null = rng.normal(size=n)
        dq, projected = hierarchical_velocity(jacobians, targets, threshold, null)
        dq_ref, projected_ref = _reference_velocity(jacobians, targets, threshold, null)
        np.testing.assert_allclose(dq, dq_ref, rtol=1e-9, atol=1e-9)
        for P, P_ref in zip(projected, projected_ref):
            np.testing.assert_allclose(P, P_ref, atol=1e-10)
        ddq, P_null = hierarchical_acceleration(jacobians, targets, M_inv, threshold)
        ddq_ref, P_null_ref, _ = _reference_acceleration(jacobians, targets, M_inv, threshold)
        np.testing.assert_allclose(ddq, ddq_ref, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ddq_ref).max()))
        np.testing.assert_allclose(P_null, P_null_ref, atol=1e-9)


def test_a_hierarchy_reuses_its_arrays_and_the_ik_command_is_not_overwritten_by_the_next():
    from hmpc_cli.controllers import RobotState
    from hmpc_cli.tasks import Hierarchy
    from tests.conftest import CONFIGS, build_from_scenario

    rng = np.random.default_rng(3)
    J, targets = rng.normal(size=(6, 6)), rng.normal(size=6)
    hierarchy = Hierarchy([3, 3], 6)
    first, _ = hierarchy.velocity(J, targets, 1e-4)
    again, _ = hierarchy.velocity(J, 2 * targets, 1e-4)
    assert first is again  # the same array, overwritten: a caller that keeps it copies it
    # the IK keeps its last velocity (its acceleration command is the difference): a copy, not the array
    built = build_from_scenario(CONFIGS / "singularity.yaml", "hierarchical_ik")
    ik, state = built.controller, built.state
    ik.reset(state)
    commands = [ik.compute(t, RobotState(state.q, state.dq)) for t in (0.5, 0.501, 0.502)]
    assert np.abs(commands[2].ddq_ref).max() > 0.0
    np.testing.assert_allclose(commands[2].ddq_ref, (commands[2].dq_ref - commands[1].dq_ref) / 1e-3)


@pytest.mark.parametrize("shape", [(3, 6), (3, 7), (1, 6), (6, 6), (7, 7), (6, 3), (2, 2)])
def test_the_compiled_jacobi_decompositions_are_lapacks_to_rounding(shape):
    """The kernels' truncated pseudo-inverse (one-sided Jacobi) and truncated PSD inverse (Jacobi
    rotations) against LAPACK's SVD and eigh, wide and tall, rank-deficient, badly scaled, thresholds
    away from every singular value: equal to the condition number's rounding."""
    from hmpc_cli import task_kernels

    d, n = shape
    rng = np.random.default_rng(d * 10 + n)
    for trial in range(300):
        A = rng.standard_normal((d, n)) * 10.0 ** rng.uniform(-3, 2)
        if trial % 5 == 0 and d > 1:
            A[-1] = 0.5 * A[0] + A[1]  # rank-deficient
        if trial % 7 == 0:
            A[0] *= 1e-4  # one tiny row
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        threshold = 10 ** rng.uniform(-4, -1) * np.abs(A).max()
        keep = s > threshold
        if np.any(np.abs(s - threshold) < 1e-3 * threshold) or not keep.any():
            continue
        condition = s.max() / s[keep].min()
        pinv = np.empty((n, d))
        assert task_kernels._truncated_pinv(A, threshold, pinv)
        expected = (Vt[keep].T / s[keep]) @ U[:, keep].T
        assert np.abs(pinv - expected).max() <= 1e-13 * condition * np.abs(expected).max()
        S = A @ A.T
        inverse = np.empty((d, d))
        assert task_kernels._truncated_inv_psd(S, threshold**2, inverse)
        w, V = np.linalg.eigh(S)
        kept = w > threshold**2
        expected = (V[:, kept] / w[kept]) @ V[:, kept].T
        assert np.abs(inverse - expected).max() <= 1e-13 * condition**2 * np.abs(expected).max()
    zero = np.empty((n, d))
    assert task_kernels._truncated_pinv(np.zeros((d, n)), 1e-6, zero) and not zero.any()
