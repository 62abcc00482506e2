"""Every controller through the same checks: command shapes, zero error gives no correction, and
the lower-priority task leaves the higher one untouched (exactly for OSC and the IK; for the MPCs,
whose hierarchy is their nominal's and their weights', to 1e-3 of the lower task's own change where
no limit binds)."""

import dataclasses

import numpy as np
import pytest

from tests.conftest import build_from_scenario, small_scenario

KINDS = [
    "osc",
    "hierarchical_ik",
    "kinematic_mpc",
    "dynamic_mpc",
    "kinematic_mpc_riccati",
    "dynamic_mpc_riccati",
    "qp_osc",
    "qp_osc_weighted",
    "crocoddyl_mpc",
]
# a weighted cost with no priority (every task's error is one sum): the hierarchy is not its contract
WEIGHTED_ONLY = {"crocoddyl_mpc"}
# a QP solution is exact to the solver's tolerance (Clarabel's 1e-8 relative: tens of nanoradians)
ZERO_COMMAND_ATOL = {"kinematic_mpc": (1e-7, 1e-4)}  # q_ref [rad], dq_ref [rad/s]
# the higher task's share of the change the lower task's error makes: exact hierarchies, and the
# MPCs' (their Q_d, Q_a and torque terms leak 2.8e-4 (dynamic) and 1e-5 (kinematic), measured)
HIERARCHY_LEAK = {"osc": 1e-8, "hierarchical_ik": 1e-8, "kinematic_mpc": 1e-3, "dynamic_mpc": 1e-3, "qp_osc": 1e-8}
HIERARCHY_LEAK["qp_osc_weighted"] = 1e-3  # each task 1e-3 of the one above (weight_ratio), the posture 1e-6
HIERARCHY_LEAK["dynamic_mpc_riccati"] = HIERARCHY_LEAK["dynamic_mpc"]  # the same QPs, stage-wise
HIERARCHY_LEAK["kinematic_mpc_riccati"] = HIERARCHY_LEAK["kinematic_mpc"]
ZERO_COMMAND_ATOL["kinematic_mpc_riccati"] = ZERO_COMMAND_ATOL["kinematic_mpc"]
IMPEDANCE = {"kp": [100, 100, 100, 50, 50, 10], "kd": [3, 5, 5, 0.2, 0.2, 0.1]}
CONTROLLERS = {
    "osc": {},
    "hierarchical_ik": {},
    "kinematic_mpc": {"horizon": 5},
    "dynamic_mpc": {"horizon": 5},
    "kinematic_mpc_riccati": {"kind": "kinematic_mpc", "horizon": 5, "solver": "riccati"},
    "dynamic_mpc_riccati": {"kind": "dynamic_mpc", "horizon": 5, "solver": "riccati"},
    "qp_osc": {"kind": "qp_osc"},
    "qp_osc_weighted": {"kind": "qp_osc", "hierarchy": "weighted"},
}
try:
    import crocoddyl  # noqa: F401 - the optional extra
except ImportError:  # pragma: no cover - the extra is in [dev]
    KINDS.remove("crocoddyl_mpc")
else:
    CONTROLLERS["crocoddyl_mpc"] = {"horizon": 5}
ZERO_TORQUE_ATOL = {"crocoddyl_mpc": 1e-6}  # Box-FDDP's one iteration from the quasi-static start


@pytest.fixture
def built(write_scenario):
    path = write_scenario(small_scenario(controllers=CONTROLLERS, joint_impedance=IMPEDANCE))

    def make(name, reference_change=None, overrides=()):
        b = build_from_scenario(path, name, overrides, reference_change=reference_change)
        return b.controller, b.state, b.model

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
    assert not controller.last_stats.solver_failed


@pytest.mark.parametrize("name", KINDS)
def test_zero_error_gives_no_correction(built, name):
    controller, state, model = built(name)
    command = controller.compute(0.0, state)  # at rest on the reference's first pose
    if controller.mode == "torque":
        np.testing.assert_allclose(command.tau, model.gravity(state.q), atol=ZERO_TORQUE_ATOL.get(name, 1e-8))
    else:
        q_atol, dq_atol = ZERO_COMMAND_ATOL.get(name, (1e-12, 1e-10))
        np.testing.assert_allclose(command.dq_ref, 0.0, atol=dq_atol)
        np.testing.assert_allclose(command.q_ref, state.q, atol=q_atol)


def _rotate_reference(reference):
    from scipy.spatial.transform import Rotation

    # 0.022 rad: enough to move every command, little enough that no joint limit binds in the MPCs
    extra = Rotation.from_rotvec([0.0, 0.02, 0.01]).as_matrix()
    return dataclasses.replace(reference, rotation=extra @ reference.rotation)


@pytest.mark.parametrize("name", [k for k in KINDS if k not in WEIGHTED_ONLY])
def test_lower_task_leaves_the_higher_one_untouched(built, name):
    # a step in the reference at rest asks for an unbounded acceleration: the kinematic MPC's limits bind
    # and it trades the tasks within them (its unit tests check those); the hierarchy is that of the QP
    # without binding limits
    overrides = [f"controllers.{name}.acceleration_limits=false"] if name.startswith("kinematic_mpc") else []
    base, state, model = built(name, None, overrides)
    rotated, state2, _ = built(name, _rotate_reference, overrides)
    c1, c2 = base.compute(0.0, state), rotated.compute(0.0, state2)
    model.update(state.q, state.dq)
    if base.mode == "torque":
        delta = c2.tau - c1.tau
        motion = np.linalg.solve(model.M, delta)  # the joint acceleration the change causes
    else:
        delta = c2.dq_ref - c1.dq_ref
        motion = delta  # the joint velocity it causes
    higher, lower = model.J[:3] @ motion, model.J[3:] @ motion
    assert np.abs(lower).max() > 1e-2  # the orientation error did move the orientation task
    assert np.abs(higher).max() <= HIERARCHY_LEAK[name] * np.abs(lower).max(), (
        f"{name}: the orientation change moves the position task by {np.abs(higher).max():.3g} "
        f"against {np.abs(lower).max():.3g} for the orientation"
    )
