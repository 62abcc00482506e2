"""The plant's departures from the model in closed loop (the plant's own unit tests: tests/unit/test_plant.py):
a run on a plant that is not the model, the delay compensation and the observer of the dynamic MPC."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.plant import Plant
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS, DYNAMIC_MPC_BEFORE_ISSUE_27

DT = 1e-3


@pytest.mark.slow
def test_the_plant_changes_the_run_and_not_the_controllers_model():
    """A 1-tick delay, a 200 Hz lag, friction and noise together: the run completes, differs from the
    ideal plant's, and the torque the drive applies is the controller's, one tick late."""
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    base = ["simulation.duration_s=0.3"]
    ideal = simulate(load_scenario(CONFIGS / "ci" / "payload_short.yaml", base), "osc")
    delayed = simulate(
        load_scenario(CONFIGS / "ci" / "payload_short.yaml", [*base, "plant.actuation_delay_steps=1"]), "osc"
    )
    # the drive gets tick k−1's command: demanded torque at k is what the OSC computed from the state at k−1
    assert not np.array_equal(ideal.q, delayed.q)
    np.testing.assert_array_equal(delayed.tau_demanded[0], delayed.tau_demanded[1])
    everything = [
        *base,
        "plant.actuation_delay_steps=1",
        "plant.torque_bandwidth_hz=200",
        "plant.damping_nm_s_rad=0.5",
        "plant.friction_nm=0.2",
        "plant.sensor_noise={q_rad: 1e-5, dq_rad_s: 1e-3}",
    ]
    for name in ("osc", "dynamic_mpc", "kinematic_mpc"):
        rollout = simulate(load_scenario(CONFIGS / "ci" / "payload_short.yaml", everything), name)
        m = compute_metrics(rollout)
        assert m["steps"] == 300 and np.isnan(m["diverged_at_s"]), name
        again = simulate(load_scenario(CONFIGS / "ci" / "payload_short.yaml", everything), name)
        np.testing.assert_array_equal(rollout.q, again.q)  # seeded: deterministic


@pytest.mark.slow
def test_delay_compensation_undoes_a_known_delay_on_a_plant_that_is_the_model():
    """The dynamic MPC told of the plant's d-tick delay plans from the state its model predicts for
    the tick its torque acts at: on a plant that is the model that prediction is exact, and the run is
    the ideal plant's (the uncompensated 2-tick delay rings: Σ‖e_pos‖ 2.8 -> 224 m on payload_short)."""
    from hmpc_cli.runner import simulate

    path = CONFIGS / "ci" / "payload_short.yaml"
    base = ["simulation.duration_s=0.8"]
    ideal = simulate(load_scenario(path, base), "dynamic_mpc")
    delayed = ["plant.actuation_delay_steps=2"]
    compensated = simulate(
        load_scenario(path, [*base, *delayed, "controllers.dynamic_mpc.delay_compensation_steps=2"]), "dynamic_mpc"
    )
    uncompensated = simulate(load_scenario(path, [*base, *delayed]), "dynamic_mpc")
    np.testing.assert_allclose(compensated.q, ideal.q, atol=1e-9)
    np.testing.assert_allclose(compensated.tau_applied, ideal.tau_applied, atol=1e-6)
    assert np.abs(uncompensated.q - ideal.q).max() > 1e-6


def test_the_robots_known_loop_delay_reaches_the_plant_and_the_dynamic_mpcs_compensation():
    """robot.loop_delay_steps is one fact read twice: the plant delays every command by it (plus its own
    unknown actuation_delay_steps), and a dynamic MPC that does not say otherwise compensates it."""
    from hmpc_cli.errors import ConfigError
    from hmpc_cli.runner import simulate

    path = CONFIGS / "ci" / "payload_short.yaml"
    known = load_scenario(path, ["robot.loop_delay_steps=2", "simulation.duration_s=0.05"])
    assert known.controllers["dynamic_mpc"].delay_compensation_steps == 2
    assert load_scenario(path).controllers["dynamic_mpc"].delay_compensation_steps == 0
    told_otherwise = load_scenario(
        path, ["robot.loop_delay_steps=2", "controllers.dynamic_mpc.delay_compensation_steps=1"]
    )
    assert told_otherwise.controllers["dynamic_mpc"].delay_compensation_steps == 1
    plant = Plant(known.plant.model_copy(update={"actuation_delay_steps": 1}), 6, DT, known.robot.loop_delay_steps)
    assert plant.delay == 3
    # the OSC, which compensates nothing: its demanded torque is the one it computed two ticks before
    rollout = simulate(known, "osc")
    np.testing.assert_array_equal(rollout.tau_demanded[0], rollout.tau_demanded[2])
    assert not np.array_equal(rollout.tau_demanded[2], rollout.tau_demanded[3])
    for bad in ("-1", "1.5", "101"):
        with pytest.raises(ConfigError, match="robot.loop_delay_steps"):
            load_scenario(path, [f"robot.loop_delay_steps={bad}"])


@pytest.mark.slow
def test_a_known_loop_delay_compensated_by_default_is_the_ideal_run_on_a_plant_that_is_the_model():
    from hmpc_cli.runner import simulate

    path = CONFIGS / "ci" / "payload_short.yaml"
    base = ["simulation.duration_s=0.5"]
    ideal = simulate(load_scenario(path, base), "dynamic_mpc")
    known = simulate(load_scenario(path, [*base, "robot.loop_delay_steps=1"]), "dynamic_mpc")
    np.testing.assert_allclose(known.q, ideal.q, atol=1e-9)


@pytest.mark.slow
def test_the_observer_keeps_the_velocity_noise_out_of_the_torque_and_changes_nothing_without_it():
    """On the parcel with 3 × the noise of issue 18 (3e-5 rad, 3e-3 rad/s) the feedback MPC of 83d1675
    (10 steps, no correction-rate weight) rings at the wrist (chatter well above 0.5 %); with the
    model-based observer it does not, at the same tracking. The shipped MPC does not ring either way.
    On a plant that is the model the observer's estimate is the measured state, and the run is the
    plain one."""
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    path = CONFIGS / "ci" / "payload_short.yaml"
    noise = ["simulation.duration_s=1.5", "plant.sensor_noise={q_rad: 3e-5, dq_rad_s: 3e-3}"]
    observed = ["controllers.dynamic_mpc.observer={}"]

    def run(overrides):
        return compute_metrics(simulate(load_scenario(path, overrides), "dynamic_mpc"))

    before = DYNAMIC_MPC_BEFORE_ISSUE_27
    raw, filtered = run([*noise, *before]), run([*noise, *before, *observed])
    assert raw["chatter_share"] > 0.05 and filtered["chatter_share"] <= 0.005
    assert run(noise)["chatter_share"] <= 0.005
    assert filtered["torque_step_mean_ratio"] < 0.5 * raw["torque_step_mean_ratio"]
    assert filtered["accumulated_position_error_m"] < 1.2 * raw["accumulated_position_error_m"]
    ideal, ideal_observed = run(["simulation.duration_s=0.5"]), run(["simulation.duration_s=0.5", *observed])
    for key in ("accumulated_position_error_m", "accumulated_orientation_error_rad"):
        assert ideal_observed[key] == pytest.approx(ideal[key], rel=1e-6)


@pytest.mark.slow
def test_the_observers_disturbance_estimate_keeps_it_unbiased_under_unknown_friction():
    """10 % Coulomb friction the model does not know: without its disturbance estimate the observer's
    prediction lags and the orientation error more than doubles against the plain feedback MPC (which
    reads the measurement as it is); with it, the observer tracks as the plain MPC does."""
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    path = CONFIGS / "ci" / "payload_short.yaml"
    friction = ["simulation.duration_s=2", "plant.friction_nm=[23.9, 23.9, 12.45, 3.2, 4.096, 2.56]"]

    before = DYNAMIC_MPC_BEFORE_ISSUE_27  # the MPC of 83d1675, which reads the raw measurement at a high gain

    def orientation(overrides):
        m = compute_metrics(simulate(load_scenario(path, [*friction, *before, *overrides]), "dynamic_mpc"))
        return m["accumulated_orientation_error_rad"]

    plain = orientation([])
    biased = orientation(["controllers.dynamic_mpc.observer={disturbance_gain: 0}"])
    unbiased = orientation(["controllers.dynamic_mpc.observer={}"])
    assert biased > 2.0 * plain
    assert unbiased < 1.1 * plain
