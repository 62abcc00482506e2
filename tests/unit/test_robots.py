"""Robot models: the shipped URDFs, the facts, and Pinocchio against PyBullet."""

import numpy as np
import pytest

from hmpc_cli.robots.catalog import BUILTIN, builtin_urdf_path, generate_urdf
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.scenario import load_scenario
from hmpc_cli.simulator import Simulator
from tests.conftest import CONFIGS

HALF_PI = np.pi / 2


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_shipped_urdf_is_what_the_generator_writes(name):
    assert builtin_urdf_path(name).read_text() == generate_urdf(BUILTIN[name]), (
        "regenerate with: python -m hmpc_cli.robots.catalog"
    )


def _model(name):
    return RobotModel(builtin_urdf_path(name).read_text(), tuple(BUILTIN[name].joint_names), "link6", np.zeros(3))


def test_rs020n_forward_kinematics_matches_the_facts():
    model = _model("rs020n")
    p_up, _ = model.pose(np.zeros(6))
    assert p_up[2] == pytest.approx(2.135, abs=1e-9)
    p_start, R_start = model.pose(np.array([0, 0, -HALF_PI, 0, -HALF_PI, HALF_PI]))
    np.testing.assert_allclose(p_start, [0.0, 0.955, 1.140], atol=1e-3)
    p_end, _ = model.pose(np.array([HALF_PI, 0, -HALF_PI, 0, np.pi / 4, HALF_PI]))
    np.testing.assert_allclose(p_end, [1.022, 0.0, 1.302], atol=1e-3)


def test_rs020n_wrist_axes_are_collinear_at_q5_zero():
    model = _model("rs020n")
    q = np.array([0.3, 0.2, -1.0, 0.4, 0.0, 0.1])
    model.update_kinematics(q)
    J = model.J.copy()
    # joints 4 and 6 rotate about the same world axis through the same point: equal Jacobian columns
    np.testing.assert_allclose(J[:, 3], J[:, 5], atol=1e-9)
    assert np.linalg.matrix_rank(J, tol=1e-9) == 5


def test_rs007n_reach_matches_the_facts():
    model = _model("rs007n")
    p, _ = model.pose(np.zeros(6))
    assert p[2] == pytest.approx(0.36 + 0.355 + 0.0925 + 0.2825 + 0.078, abs=1e-12)


@pytest.fixture(scope="module")
def payload_setup():
    return build_robot_setup(load_scenario(CONFIGS / "payload.yaml"))


def test_payload_is_part_of_the_model(payload_setup):
    with_payload = RobotModel.plant_model(payload_setup)
    bare = _model("rs007n")
    q = payload_setup.initial_q
    extra = with_payload.gravity(q) - bare.gravity(q)
    assert np.abs(extra).max() > 10.0  # 12 kg on the flange


def test_pinocchio_and_pybullet_agree_with_payload(payload_setup):
    model = RobotModel.plant_model(payload_setup)
    rng = np.random.default_rng(7)
    lo, hi = payload_setup.limits.lower_rad, payload_setup.limits.upper_rad
    with Simulator(payload_setup, 1e-3) as sim:
        for _ in range(10):
            q = rng.uniform(lo, hi)
            dq = rng.uniform(-3, 3, 6)
            ddq = rng.uniform(-5, 5, 6)
            M_pin, M_pb = model.mass_matrix(q), sim.mass_matrix(q)
            assert np.abs(M_pin - M_pb).max() <= 1e-8 * np.abs(M_pin).max()
            g_pin, g_pb = model.gravity(q), sim.inverse_dynamics(q, 0 * dq, 0 * ddq)
            assert np.abs(g_pin - g_pb).max() <= 1e-8 * np.abs(g_pin).max()
            c_pin = model.nonlinear_effects(q, dq) - g_pin
            c_pb = sim.inverse_dynamics(q, dq, 0 * ddq) - g_pb
            assert np.abs(c_pin - c_pb).max() <= 1e-8 * np.abs(c_pin).max()
            tau_pin, tau_pb = model.inverse_dynamics(q, dq, ddq), sim.inverse_dynamics(q, dq, ddq)
            assert np.abs(tau_pin - tau_pb).max() <= 1e-8 * np.abs(tau_pin).max()


def test_gravity_compensation_holds_the_arm_still(payload_setup):
    model = RobotModel.plant_model(payload_setup)
    q0 = payload_setup.initial_q + np.array([0.3, -0.2, 0.4, 0.5, 0.3, -0.2])
    with Simulator(payload_setup, 1e-3) as sim:
        sim.reset(q0, np.zeros(6))
        for _ in range(2000):  # 2 s
            q, _ = sim.state()
            sim.step(model.gravity(q))
        q, dq = sim.state()
    assert np.abs(q - q0).max() < 1e-6
    assert np.abs(dq).max() < 1e-6


def test_without_compensation_the_arm_falls(payload_setup):
    with Simulator(payload_setup, 1e-3) as sim:
        q0, _ = sim.state()
        for _ in range(200):
            sim.step(np.zeros(6))
        q, _ = sim.state()
    assert np.abs(q - q0).max() > 1e-2


def test_actuators_saturate_at_the_limits(payload_setup):
    with Simulator(payload_setup, 1e-3) as sim:
        applied = sim.step(np.full(6, 1e4))
    np.testing.assert_array_equal(applied, payload_setup.limits.torque_nm)


def test_controller_model_knows_a_fraction_of_the_payload(write_scenario):
    config = load_scenario(CONFIGS / "payload.yaml", ["payload.known_fraction=0.5"])
    setup = build_robot_setup(config)
    full, half = RobotModel.plant_model(setup), RobotModel.controller_model(setup)
    bare = _model("rs007n")
    q = setup.initial_q
    gap_full = full.gravity(q) - bare.gravity(q)
    gap_half = half.gravity(q) - bare.gravity(q)
    np.testing.assert_allclose(gap_half, 0.5 * gap_full, atol=1e-9)
