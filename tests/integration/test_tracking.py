"""Short real simulations: both baselines track a slow path without payload to a few millimetres."""

import numpy as np
import pytest

from hmpc_cli.metrics import compute_metrics
from hmpc_cli.runner import simulate
from hmpc_cli.scenario import load_scenario
from tests.conftest import small_scenario


@pytest.fixture(scope="module")
def slow_config(tmp_path_factory):
    import yaml

    path = tmp_path_factory.mktemp("slow") / "slow.yaml"
    path.write_text(yaml.safe_dump(small_scenario()))
    return load_scenario(path)


@pytest.mark.parametrize("name", ["osc", "hierarchical_ik"])
def test_baseline_tracks_a_slow_path(slow_config, name):
    rollout = simulate(slow_config, name)
    m = compute_metrics(rollout)
    assert m["steps"] == 1800
    assert m["max_position_error_m"] < 1e-3
    assert m["max_orientation_error_rad"] < 5e-3
    assert m["saturated_steps"] == 0 and not m["velocity_fault"]
    # it ends where the path ends
    assert np.linalg.norm(rollout.position_error[-1]) < 1e-3


def test_osc_loses_tracking_when_the_payload_is_unknown(write_scenario):
    data = small_scenario(
        payload={"mass_kg": 5.0, "com_offset_m": [0, 0, 0.1], "size_m": [0.2, 0.2, 0.2], "known_fraction": 0.0}
    )
    config = load_scenario(write_scenario(data), ["simulation.duration_s=1.0"])
    unknown = compute_metrics(simulate(config, "osc"))
    known = compute_metrics(
        simulate(
            load_scenario(write_scenario(data), ["simulation.duration_s=1.0", "payload.known_fraction=1.0"]), "osc"
        )
    )
    assert unknown["accumulated_position_error_m"] > 3 * known["accumulated_position_error_m"]


def test_the_recorded_pose_and_errors_are_the_plants_kinematics_of_the_recorded_joints(slow_config):
    """``runner.record_poses`` (after the loop, vectorised) against the plant model's forward kinematics
    and the tasks' log(R_d Rᵀ), tick by tick; the quaternion on the desired one's side."""
    import pinocchio as pin

    from hmpc_cli.robots.model import RobotModel
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.runner import build_reference
    from hmpc_cli.tasks import orientation_error

    rollout = simulate(slow_config, "osc")
    setup = build_robot_setup(slow_config)
    plant = RobotModel.plant_model(setup)
    reference = build_reference(slow_config, setup, ["osc"], RobotModel.controller_model(setup))[0]
    for k in range(0, rollout.steps, 97):
        p, R = plant.pose(rollout.q[k])
        np.testing.assert_allclose(rollout.position[k], p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(rollout.position_error[k], reference.position[k] - p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            rollout.orientation_error[k], orientation_error(reference.rotation[k], R), atol=1e-13
        )
        quat = pin.Quaternion(R).coeffs()
        assert rollout.quaternion[k] @ rollout.quaternion_desired[k] >= 0.0
        np.testing.assert_allclose(abs(rollout.quaternion[k] @ quat), 1.0, atol=1e-14)
