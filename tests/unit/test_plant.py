"""The plant's departures from the model (plant: in a scenario): each measurable, deterministic, and
none of it known to the controllers."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.config import PlantConfig
from hmpc_cli.plant import Plant
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS

DT = 1e-3


def test_everything_off_passes_every_input_through_unchanged():
    plant = Plant(PlantConfig(), 6, DT)
    q, dq, tau = np.ones(6), np.zeros(6), np.arange(6.0)
    assert plant.ideal
    assert plant.measure(q, dq)[0] is q and plant.measure(q, dq)[1] is dq
    assert plant.command("c") == "c" and plant.torque(tau) is tau and plant.friction(dq) is None


@pytest.mark.parametrize("d", [1, 3])
def test_the_delay_shifts_the_commands_by_exactly_d_ticks(d):
    plant = Plant(PlantConfig(actuation_delay_steps=d), 6, DT)
    sent = [f"c{k}" for k in range(10)]
    arrived = [plant.command(c) for c in sent]
    assert arrived == ["c0"] * d + sent[: 10 - d]  # the first command stands in before it


def test_the_lag_has_a_first_order_step_response():
    f = 200.0
    plant = Plant(PlantConfig(torque_bandwidth_hz=f), 2, DT)
    alpha = 1.0 - np.exp(-2 * np.pi * f * DT)
    out = [plant.torque(np.zeros(2)).copy()] + [plant.torque(np.ones(2)).copy() for _ in range(20)]
    expected = 1.0 - (1.0 - alpha) ** np.arange(1, 21)
    np.testing.assert_allclose(np.array(out[1:])[:, 0], expected, rtol=1e-12)
    assert out[0][0] == 0.0 and 0.6 < expected[0] < 0.8  # 200 Hz at 1 kHz: most of a step in one tick


def test_viscous_friction_opposes_the_motion_and_coulomb_is_left_to_the_simulator():
    plant = Plant(PlantConfig(damping_nm_s_rad=[1.0, 0, 0], friction_nm=[0, 2.0, 0]), 3, DT)
    np.testing.assert_allclose(plant.friction(np.zeros(3)), 0.0)
    np.testing.assert_allclose(plant.friction(np.array([0.5, 0.5, 0.5])), [-0.5, 0.0, 0.0])
    np.testing.assert_allclose(plant.coulomb, [0, 2.0, 0])
    assert not plant.ideal
    assert Plant(PlantConfig(friction_nm=1.0), 3, DT).friction(np.ones(3)) is None


def test_coulomb_friction_holds_a_joint_below_it_and_brakes_it_by_itself_above_it():
    """The simulator's Coulomb friction (implicit): a torque below it does not move the joint
    (stiction), one above it accelerates the joint at (τ − f) / M, and a joint coasting to rest
    stops there instead of ringing about it."""
    from hmpc_cli.robots.model import RobotModel
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.simulator import Simulator

    setup = build_robot_setup(load_scenario(CONFIGS / "ci" / "payload_short.yaml"))
    model = RobotModel.plant_model(setup)
    q0 = setup.initial_q
    gravity = model.inverse_dynamics(q0, np.zeros(setup.n), np.zeros(setup.n))
    f = 0.05 * setup.limits.torque_nm
    with Simulator(setup, DT) as sim:
        sim.set_joint_friction(f)
        for _ in range(100):
            sim.step(gravity + 0.5 * f)  # half the friction on every joint: held
        q, dq = sim.state()
        np.testing.assert_allclose(q, q0, atol=2e-4)
        assert np.abs(dq).max() < 5e-3
        only_base = np.zeros(setup.n)
        only_base[0] = f[0]
        sim.set_joint_friction(only_base)  # the others free: the base's own acceleration is (M⁻¹)₀₀ (τ₀ − f₀)
        sim.reset(q0, np.zeros(setup.n))
        push = np.zeros(setup.n)
        push[0] = 3.0 * f[0]  # the base joint (vertical axis: no gravity) pushed at 3 f
        sim.step(gravity + push)
        _, dq = sim.state()
        inverse_inertia = np.linalg.inv(model.mass_matrix(q0))[0, 0]
        assert dq[0] == pytest.approx(2.0 * f[0] * inverse_inertia * DT, rel=0.05)
        sim.reset(q0, np.array([0.2, 0, 0, 0, 0, 0]))
        speeds = []
        for _ in range(400):  # coasting: braked by f alone, to rest and no further
            sim.step(gravity)
            speeds.append(sim.state()[1][0])
        speeds = np.array(speeds)
        assert speeds[0] < 0.2 and np.all(np.diff(speeds) <= 1e-9)
        assert abs(speeds[-1]) < 1e-4 and np.all(speeds > -1e-4)


def test_the_noise_is_seeded_and_has_its_standard_deviation():
    config = PlantConfig(sensor_noise={"q_rad": 1e-5, "dq_rad_s": [1e-3, 2e-3]}, seed=7)
    a, b = Plant(config, 2, DT), Plant(config, 2, DT)
    samples = [a.measure(np.zeros(2), np.zeros(2)) for _ in range(20000)]
    again = [b.measure(np.zeros(2), np.zeros(2)) for _ in range(3)]
    np.testing.assert_array_equal(samples[0][0], again[0][0])  # the same seed, the same noise
    q = np.array([s[0] for s in samples])
    dq = np.array([s[1] for s in samples])
    np.testing.assert_allclose(q.std(axis=0), 1e-5, rtol=0.03)
    np.testing.assert_allclose(dq.std(axis=0), [1e-3, 2e-3], rtol=0.03)
    assert abs(q.mean()) < 3 * 1e-5 / np.sqrt(20000) * 2
    other = Plant(PlantConfig(sensor_noise={"q_rad": 1e-5}, seed=8), 2, DT)
    assert not np.array_equal(other.measure(np.zeros(2), np.zeros(2))[0], samples[0][0])


def test_the_noise_is_the_seeds_stream_in_tick_order_across_its_blocks():
    """Drawn ahead in blocks, the noise is what two draws a tick of the seed's generator give (the
    figures of any earlier run on the same seed), past the end of a block too."""
    from hmpc_cli.plant import NOISE_BLOCK

    n, ticks = 3, NOISE_BLOCK + 5
    plant = Plant(PlantConfig(sensor_noise={"q_rad": 2.0, "dq_rad_s": 3.0}, seed=11), n, DT)
    rng = np.random.default_rng(11)
    for _ in range(ticks):
        q, dq = plant.measure(np.ones(n), np.zeros(n))
        np.testing.assert_array_equal(q, np.ones(n) + 2.0 * rng.standard_normal(n))
        np.testing.assert_array_equal(dq, 3.0 * rng.standard_normal(n))


def test_the_encoder_rounds_the_measured_position_to_its_step_and_leaves_the_velocity():
    step = 2 * np.pi / 2**17
    plant = Plant(PlantConfig(sensor_noise={"encoder_resolution_rad": [step, 0.0]}), 2, DT)
    assert not plant.ideal
    q = np.array([0.3 + 0.4 * step, 0.3 + 0.4 * step])
    dq = np.array([0.1234567, -0.5])
    measured_q, measured_dq = plant.measure(q, dq)
    assert measured_q[0] == pytest.approx(round(q[0] / step) * step, abs=1e-15)
    assert abs(measured_q[0] - q[0]) <= step / 2 and measured_q[0] != q[0]
    assert measured_q[1] == q[1]  # a step of 0: that joint is not rounded
    np.testing.assert_array_equal(measured_dq, dq)
    ramp = 0.3 + np.linspace(0, 10 * step, 1001)  # a slow motion reads as a staircase of its steps
    readings = np.array([plant.measure(np.array([x, x]), dq)[0][0] for x in ramp])
    np.testing.assert_allclose(np.unique(np.round((readings - readings[0]) / step)), np.arange(11), atol=1e-9)


def test_a_plant_list_of_the_wrong_length_names_its_key():
    from hmpc_cli.errors import ConfigError

    path = CONFIGS / "ci" / "payload_short.yaml"
    with pytest.raises(
        ConfigError, match="payload_short.yaml: plant.friction_nm: has 2 values, the robot has 6 joints"
    ):
        load_scenario(path, ["plant.friction_nm=[1, 2]"])


def test_the_observers_gains_are_checked_when_the_file_is_read():
    from hmpc_cli.errors import ConfigError

    path = CONFIGS / "ci" / "payload_short.yaml"
    config = load_scenario(path, ["controllers.dynamic_mpc.observer={}"])
    assert config.controllers["dynamic_mpc"].observer.position_gain == 0.3
    for bad in ("{position_gain: 0}", "{velocity_gain: 1.5}", "{gain: 0.1}"):
        with pytest.raises(ConfigError, match="controllers.dynamic_mpc.observer"):
            load_scenario(path, [f"controllers.dynamic_mpc.observer={bad}"])
