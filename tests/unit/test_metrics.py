import numpy as np
import pytest

from hmpc_cli.metrics import METRIC_COLUMNS, accumulated_errors, compute_metrics
from hmpc_cli.rollout import Rollout
from tests.conftest import quiet_ticks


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
        **quiet_ticks(K),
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


# -- oscillation at any period: torque_hf_ratio and torque_limit_share (issue 27) ----------------------
def _one_joint(tau: np.ndarray, limit: float = 10.0):
    """A rollout whose first joint's applied torque is ``tau`` (the second rests at 0)."""
    return compute_metrics(_torque_rollout(np.column_stack([tau, np.zeros(len(tau))]), limit=(limit, 5.0)))


def test_a_100_hz_square_wave_between_the_limits_is_high_frequency_and_at_the_limit():
    k = np.arange(2000)
    square = 10.0 * np.where((k // 5) % 2 == 0, 1.0, -1.0)  # 10 ticks a period: 100 Hz at 1 kHz
    m = _one_joint(square)
    assert m["torque_hf_ratio"] > 0.85  # the RMS of a ±1 square wave less its 25-tick mean (2.5 periods)
    assert m["torque_limit_share"] == pytest.approx(1.0)
    assert m["chatter_share"] < 0.25  # what chatter_share alone misses: reversals only every 5th tick


def test_a_two_tick_oscillation_is_high_frequency():
    k = np.arange(1000)
    m = _one_joint(5.0 * (-1.0) ** k)  # half the limit, flipping every tick
    assert m["torque_hf_ratio"] == pytest.approx(0.5 * (1 - 1 / 25), rel=1e-6)  # its 25-tick mean is ±1/25 of it
    assert m["torque_limit_share"] == 0.0


def test_a_slow_ramp_and_a_single_step_are_not_oscillation():
    K = 3000
    ramp = np.linspace(-9.5, 9.5, K)  # across 95 % of the range, never at the limit
    m = _one_joint(ramp)
    assert m["torque_hf_ratio"] < 1e-12 and m["torque_limit_share"] == 0.0
    step = np.where(np.arange(K) < K // 2, 0.0, 9.0)
    m = _one_joint(step)
    # one step of 0.9 of the limit: what is left of it lies in the 25 ticks around the step alone
    assert 0.0 < m["torque_hf_ratio"] < 0.05
    ramp_to_limit = np.clip(np.linspace(0.0, 20.0, K), None, 10.0)  # 99 % of the limit at 49.5 % of the run, then held
    assert _one_joint(ramp_to_limit)["torque_limit_share"] == pytest.approx(0.505, abs=1e-3)  # from 99 % of it


def test_the_limit_share_reads_the_applied_torque_and_the_hf_ratio_the_worst_joint():
    K = 400
    applied = np.zeros((K, 2))
    applied[:, 1] = 4.95 * np.where(np.arange(K) % 2 == 0, 1.0, -1.0)  # 99 % of joint 2's 5 N·m limit
    demanded = applied.copy()
    demanded[:, 1] *= 1.5  # demanded past the limit, clipped by the actuator: the applied torque is what counts
    m = compute_metrics(_torque_rollout(applied, demanded))
    assert m["torque_limit_share"] == pytest.approx(1.0)
    assert m["torque_hf_ratio"] == pytest.approx(0.99 * (1 - 1 / 25), rel=1e-6)  # joint 2's, over its own limit


def test_a_run_shorter_than_the_window_has_no_hf_ratio():
    assert np.isnan(_one_joint(np.zeros(10))["torque_hf_ratio"])


def test_a_burst_of_oscillation_shows_in_the_peak_ratio_that_the_whole_run_dilutes():
    K = 20000  # 20 s at 1 kHz
    tau = np.zeros(K)
    burst = slice(8000, 8500)  # half a second of a ±limit flip every tick
    tau[burst] = 10.0 * (-1.0) ** np.arange(500)
    m = _one_joint(tau)
    assert m["torque_hf_ratio"] < 0.2  # diluted over the run: ~0.96 sqrt(0.5 / 20)
    assert m["torque_hf_peak_ratio"] == pytest.approx(0.96 * np.sqrt(0.5), rel=0.02)  # the worst second holds it
    assert np.isnan(_one_joint(np.zeros(500))["torque_hf_peak_ratio"])  # shorter than a second
