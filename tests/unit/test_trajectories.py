import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hmpc_cli.trajectories import PosePath, make_continuous, rpy_to_matrix

DT = 1e-3


@pytest.fixture
def path():
    R0 = rpy_to_matrix([np.pi, 0, 0])
    targets = [
        (np.array([0.3, 0.2, 0.5]), rpy_to_matrix([np.pi, 0.4, 1.5]), 1.0, 0.3),
        (np.array([0.0, 0.5, 0.3]), rpy_to_matrix([np.pi, 0.0, -2.5]), 0.7, 0.0),
        (np.array([-0.2, 0.5, 0.6]), rpy_to_matrix([2.0, 0.3, 0.1]), 1.2, 0.5),
    ]
    return PosePath.from_poses(np.array([0.0, 0.55, 0.4]), R0, targets, start_dwell_s=0.2)


def test_duration_counts_moves_and_dwells(path):
    assert path.duration == pytest.approx(0.2 + 1.0 + 0.3 + 0.7 + 1.2 + 0.5)


def test_reaches_each_waypoint_at_rest(path):
    ref = path.sample(np.array([0.2 + 1.0, 0.2 + 1.0 + 0.3 + 0.7, path.duration]))
    np.testing.assert_allclose(ref.position[0], [0.3, 0.2, 0.5], atol=1e-12)
    np.testing.assert_allclose(ref.rotation[0], rpy_to_matrix([np.pi, 0.4, 1.5]), atol=1e-12)
    np.testing.assert_allclose(ref.position[1], [0.0, 0.5, 0.3], atol=1e-12)
    np.testing.assert_allclose(ref.rotation[2], rpy_to_matrix([2.0, 0.3, 0.1]), atol=1e-12)
    np.testing.assert_allclose(ref.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.angular_velocity, 0.0, atol=1e-12)


def test_continuous_with_unit_quaternions(path):
    t = np.arange(0, path.duration + 0.5, DT)
    ref = path.sample(t)
    assert np.max(np.abs(np.diff(ref.position, axis=0))) < 5e-3  # no jumps (max speed << 5 m/s)
    quat = ref.quaternion_xyzw
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    assert np.max(np.linalg.norm(np.diff(quat, axis=0), axis=1)) < 5e-3
    np.testing.assert_allclose(np.linalg.det(ref.rotation), 1.0, atol=1e-12)


def test_derivatives_match_finite_differences(path):
    t = np.arange(0, path.duration, DT)
    ref = path.sample(t)
    inner = np.ones(len(t), bool)
    inner[[0, -1]] = False
    # the cubic's acceleration jumps at move ends: compare away from them
    for mv in path.moves:
        for edge in (mv.t_start, mv.t_start + mv.duration):
            inner &= np.abs(t - edge) > 3 * DT
    fd_vel = np.gradient(ref.position, DT, axis=0)
    np.testing.assert_allclose(ref.velocity[inner], fd_vel[inner], atol=2e-5)
    fd_acc = np.gradient(ref.velocity, DT, axis=0)
    np.testing.assert_allclose(ref.acceleration[inner], fd_acc[inner], atol=1e-4)
    # angular velocity: R(t+dt) = exp(omega dt) R(t) in the world frame
    omega_fd = Rotation.from_matrix(ref.rotation[1:] @ np.transpose(ref.rotation[:-1], (0, 2, 1))).as_rotvec() / DT
    # against ω at the difference's own instant, the error is θ''' dt²/24: ≤ 1.8e-5 rad/s for the quintic's
    # jerk on the 2.5 rad, 0.7 s turn (60 Δθ / T³ = 437 rad/s³)
    mid = path.sample(t[:-1] + 0.5 * DT).angular_velocity
    np.testing.assert_allclose(omega_fd, mid, atol=2.5e-5)


def test_holds_before_and_after(path):
    ref = path.sample(np.array([0.0, 0.1, path.duration + 3.0]))
    np.testing.assert_allclose(ref.position[0], [0.0, 0.55, 0.4])
    np.testing.assert_allclose(ref.position[1], [0.0, 0.55, 0.4])
    np.testing.assert_allclose(ref.position[2], [-0.2, 0.5, 0.6])


def test_make_continuous_flips_signs():
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, -1.0], [0, 0, 0.1, -0.995]])
    out = make_continuous(q)
    assert out[1, 3] == 1.0 and out[2, 3] > 0


@pytest.mark.parametrize("name", ["cubic", "quintic", "septic"])
def test_each_time_scaling_goes_rest_to_rest_with_its_own_derivatives(name):
    from hmpc_cli.trajectories import TIME_SCALINGS

    tau = np.linspace(0.0, 1.0, 20001)
    s, ds, dds = TIME_SCALINGS[name](tau)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0, abs=1e-12)
    assert ds[0] == 0.0 and ds[-1] == pytest.approx(0.0, abs=1e-12) and np.all(np.diff(s) >= -1e-12)
    h = tau[1] - tau[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], ds[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(ds, h)[1:-1], dds[1:-1], atol=1e-6)
    if name != "cubic":  # C2: no acceleration step where a move starts or ends
        assert dds[0] == 0.0 and dds[-1] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("name", ["quintic", "septic"])
def test_a_c2_path_is_continuous_in_acceleration_across_waypoints(name):
    """Position, velocity and acceleration of the position and of the orientation (the slerp's angular
    acceleration too) without a step anywhere, waypoints and dwells included: the largest change of
    the acceleration in one tick is that of the smooth profile's jerk, not a jump."""
    R0 = rpy_to_matrix([np.pi, 0, 0])
    targets = [
        (np.array([0.3, 0.2, 0.5]), rpy_to_matrix([np.pi, 0.4, 1.5]), 1.0, 0.3),
        (np.array([0.0, 0.5, 0.3]), rpy_to_matrix([np.pi, 0.0, -2.5]), 0.7, 0.0),  # no dwell: move to move
    ]
    c2 = PosePath.from_poses(np.array([0.0, 0.55, 0.4]), R0, targets, 0.2, name)
    cubic = PosePath.from_poses(np.array([0.0, 0.55, 0.4]), R0, targets, 0.2, "cubic")
    t = np.arange(0, c2.duration + 0.2, DT)
    ref, ref_cubic = c2.sample(t), cubic.sample(t)
    for quantity in ("acceleration", "angular_acceleration"):
        step = np.abs(np.diff(getattr(ref, quantity), axis=0)).max()
        step_cubic = np.abs(np.diff(getattr(ref_cubic, quantity), axis=0)).max()
        assert step < 0.05 * step_cubic, (quantity, step, step_cubic)  # the cubic's jumps at every edge
    # the derivatives are those of the sampled path (the velocity at the waypoints too; the acceleration
    # two ticks away from them, where the jerk steps and a central difference sees ~jerk·dt/4)
    np.testing.assert_allclose(ref.velocity[1:-1], np.gradient(ref.position, DT, axis=0)[1:-1], atol=2e-5)
    inner = np.ones(len(t), bool)
    inner[[0, -1]] = False
    for mv in c2.moves:
        for edge in (mv.t_start, mv.t_start + mv.duration):
            inner &= np.abs(t - edge) > 2.5 * DT
    np.testing.assert_allclose(ref.acceleration[inner], np.gradient(ref.velocity, DT, axis=0)[inner], atol=2e-3)
    np.testing.assert_allclose(
        ref.angular_acceleration[inner], np.gradient(ref.angular_velocity, DT, axis=0)[inner], atol=2e-3
    )
    omega_fd = Rotation.from_matrix(ref.rotation[1:] @ np.transpose(ref.rotation[:-1], (0, 2, 1))).as_rotvec() / DT
    # (the mean of two ticks' ω against the rotation between them: second order in dt, ~3e-5 at the
    # septic's peak angular acceleration on this 2.6 rad turn)
    np.testing.assert_allclose(omega_fd, 0.5 * (ref.angular_velocity[1:] + ref.angular_velocity[:-1]), atol=1e-4)
