import numpy as np
import pytest

from hmpc_cli.metrics import METRIC_COLUMNS, accumulated_errors, compute_metrics
from hmpc_cli.rollout import Rollout


def _rollout(K=5, mode="torque"):
    n = 2
    z = lambda *s: np.zeros((K, *s))  # noqa: E731
    r = Rollout(
        controller="c",
        kind="osc",
        mode=mode,
        dt=0.001,
        t=np.arange(K) * 0.001,
        position_desired=z(3),
        position=z(3),
        quaternion_desired=z(4),
        quaternion=z(4),
        position_error=z(3),
        orientation_error=z(3),
        q=z(n),
        dq=z(n),
        q_command=z(n),
        dq_command=z(n),
        tau_demanded=z(n),
        tau_applied=z(n),
        compute_time_s=np.full(K, 2e-4),
        timings_s={},
        q_nominal=z(n),
        iterations=np.zeros(K, int),
        solver_failed=np.zeros(K, bool),
        nominal_fallback=np.zeros(K, bool),
        nominal_rollout=np.zeros(K, bool),
        status=["ok"] * K,
        limits={
            "lower_rad": -np.ones(n),
            "upper_rad": np.ones(n),
            "velocity_rad_s": np.array([1.0, 2.0]),
            "torque_nm": np.array([10.0, 5.0]),
            "acceleration_rad_s2": np.array([100.0, 100.0]),
        },
    )
    return r


def test_accumulated_error_is_the_sum_of_norms():
    r = _rollout()
    r.position_error[:, 0] = [0.0, 3.0, 0.0, 0.0, 0.0]
    r.position_error[:, 1] = [0.0, 4.0, 1.0, 0.0, 0.0]
    r.orientation_error[2] = [0.1, 0.0, 0.0]
    m = compute_metrics(r)
    assert m["accumulated_position_error_m"] == pytest.approx(6.0)
    assert m["accumulated_orientation_error_rad"] == pytest.approx(0.1)
    assert m["max_position_error_m"] == pytest.approx(5.0)
    assert m["rms_position_error_m"] == pytest.approx(np.sqrt((25 + 1) / 5))
    pos, ori = accumulated_errors(r)
    assert pos[-1] == pytest.approx(6.0) and ori[1] == 0.0 and ori[2] == pytest.approx(0.1)
    assert set(m) == set(METRIC_COLUMNS)


def test_torque_velocity_and_deadline_figures():
    r = _rollout()
    r.tau_demanded[1] = [12.0, 1.0]  # 1.2 × limit
    r.tau_demanded[3] = [1.0, -5.0]  # exactly at the limit: not saturated
    r.dq[2] = [0.5, -2.5]  # 1.25 × limit on joint 2
    r.compute_time_s[4] = 0.002
    m = compute_metrics(r)
    assert m["max_torque_ratio"] == pytest.approx(1.2)
    assert m["saturated_steps"] == 1
    assert m["max_velocity_ratio"] == pytest.approx(1.25)
    assert m["velocity_fault"] is True and m["first_fault_s"] == pytest.approx(0.002)
    assert m["deadline_misses"] == 1
    assert m["compute_time_max_ms"] == pytest.approx(2.0)
    assert np.isnan(m["max_command_velocity_ratio"])


def test_a_commanded_velocity_over_the_limit_is_a_fault_for_position_control():
    r = _rollout(mode="position")
    r.dq_command[3] = [1.5, 0.0]
    m = compute_metrics(r)
    assert m["max_velocity_ratio"] == 0.0
    assert m["max_command_velocity_ratio"] == pytest.approx(1.5)
    assert m["velocity_fault"] is True


def test_acceleration_ratio_from_measured_velocity():
    r = _rollout()
    r.dq[3] = [0.05, 0.0]  # +50 rad/s² then −50 rad/s²
    assert compute_metrics(r)["max_acceleration_ratio"] == pytest.approx(0.5)


def test_no_fault_when_within_limits():
    m = compute_metrics(_rollout())
    assert m["velocity_fault"] is False and np.isnan(m["first_fault_s"]) and m["saturated_steps"] == 0


def _torque_rollout(tau_applied, tau_demanded=None, limit=(10.0, 5.0)):
    K = len(tau_applied)
    r = _rollout(K)
    r.limits["torque_nm"] = np.array(limit)
    r.tau_applied[:] = tau_applied
    r.tau_demanded[:] = tau_applied if tau_demanded is None else tau_demanded
    return r


def test_bang_bang_torque_is_chatter_and_a_smooth_one_is_not():
    K = 400
    k = np.arange(K)
    bang = np.column_stack([10.0 * (-1.0) ** k, np.zeros(K)])  # ±limit on joint 1 every tick
    m = compute_metrics(_torque_rollout(bang))
    assert m["chatter_share"] == pytest.approx(1.0)
    assert m["torque_step_mean_ratio"] == pytest.approx(2.0)
    assert m["torque_step_max_ratio"] == pytest.approx(2.0)
    assert m["torque_at_limit_share"] == pytest.approx(1.0)
    # a smooth swing between the same limits (a 1 Hz sine at 1 kHz)
    smooth = np.column_stack([np.zeros(K), 4.0 * np.sin(2 * np.pi * k * 1e-3)])
    m = compute_metrics(_torque_rollout(smooth))
    assert m["chatter_share"] == 0.0 and m["torque_at_limit_share"] == 0.0
    assert m["torque_step_max_ratio"] == pytest.approx(4.0 * 2 * np.pi * 1e-3 / 5.0, rel=1e-3)


def test_chatter_needs_both_steps_above_a_tenth_of_the_limit_and_a_reversal():
    tau = np.zeros((6, 2))
    tau[:, 1] = [0.0, 0.6, 0.0, 0.0, 0.4, 0.0]  # 0.6 / 5 = 12 %: reversal at tick 1; 0.4 / 5 = 8 %: none
    assert compute_metrics(_torque_rollout(tau))["chatter_share"] == pytest.approx(1 / 4)
    tau[:, 1] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # big steps, one direction: a ramp, not chatter
    m = compute_metrics(_torque_rollout(tau))
    assert m["chatter_share"] == 0.0 and m["torque_step_mean_ratio"] == pytest.approx(0.2)
    assert m["torque_at_limit_share"] == pytest.approx(1 / 6)  # 5 N·m = the limit in the last tick


def test_at_limit_share_reads_the_demanded_torque():
    applied = np.full((4, 2), 1.0)
    demanded = applied.copy()
    demanded[2, 0] = 12.0  # over the 10 N·m limit, clipped by the actuator
    assert compute_metrics(_torque_rollout(applied, demanded))["torque_at_limit_share"] == pytest.approx(0.25)


def test_acceleration_chatter_of_buzzing_joints():
    K = 200
    r = _rollout(K)
    r.dq[:, 0] = 0.5 * (-1.0) ** np.arange(K)  # q̈ = ±1000 rad/s², limit 100
    assert compute_metrics(r)["acceleration_chatter_share"] == pytest.approx(1.0)
    r.dq[:, 0] = np.linspace(0, 1, K)
    assert compute_metrics(r)["acceleration_chatter_share"] == 0.0
