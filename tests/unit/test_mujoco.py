"""The MuJoCo plant (``simulation.engine: mujoco``, issue 35): one step is the model's semi-implicit
Euler step; the same torques give the same motion as PyBullet's plant; friction and joint limits act
as PyBullet's do; without the extra a scenario that asks for it gets one line naming it."""

import numpy as np
import pytest

from hmpc_cli.errors import ConfigError
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.scenario import load_scenario
from hmpc_cli.simulator import open_simulator
from tests.conftest import CONFIGS, assert_plant_step_is_euler

pytest.importorskip("mujoco")
PAYLOAD = CONFIGS / "payload.yaml"


def _setup(path=PAYLOAD, overrides=()):
    return build_robot_setup(load_scenario(path, list(overrides)))


def _ur5_setup(tmp_path):
    from tests.regression.cases import ur5_scenario

    return _setup(ur5_scenario())


@pytest.mark.parametrize("robot", ["rs007n_payload", "ur5", "panda"])
def test_one_mujoco_step_is_the_models_semi_implicit_euler_step(robot, tmp_path):
    setup = {
        "rs007n_payload": lambda: _setup(),
        "ur5": lambda: _ur5_setup(tmp_path),
        "panda": lambda: _setup(CONFIGS / "examples" / "panda.yaml"),  # with its URDF's joint damping
    }[robot]()
    assert_plant_step_is_euler(setup, robot, np.minimum(setup.limits.velocity_rad_s, 2.0), states=5, engine="mujoco")


def _rollout(engine, setup, torques):
    with open_simulator(setup, 1e-3, engine) as sim:
        states = []
        for tau in torques:
            sim.step(tau)
            states.append(np.concatenate(sim.state()))
    return np.array(states)


def test_the_same_torques_move_both_engines_alike_for_a_second():
    # the torques of a joint PD about a moving target, recorded on PyBullet's plant, replayed open loop
    # on MuJoCo's: both step the same semi-implicit Euler on the same dynamics, so they part by rounding
    # alone (amplified by the open-loop motion), no limit reached (the engines' stops differ)
    from hmpc_cli.robots.model import RobotModel

    setup = _setup()
    model = RobotModel.plant_model(setup)
    t = np.arange(1000) * 1e-3
    target = setup.initial_q + 0.3 * np.sin(2 * np.pi * 0.8 * t)[:, None]
    torques, bullet = [], []
    with open_simulator(setup, 1e-3, "pybullet") as sim:
        for k in range(len(t)):
            q, dq = sim.state()
            tau = model.gravity(q) + 200.0 * (target[k] - q) - 20.0 * dq
            torques.append(sim.step(tau))
            bullet.append(np.concatenate(sim.state()))
    bullet = np.array(bullet)
    mujoco = _rollout("mujoco", setup, torques)
    assert np.abs(bullet[:, :6] - setup.initial_q).max() > 0.2  # it did move
    room = np.minimum(bullet[:, :6] - setup.limits.lower_rad, setup.limits.upper_rad - bullet[:, :6])
    assert room.min() > 0.05
    np.testing.assert_allclose(mujoco[:, :6], bullet[:, :6], rtol=0, atol=1e-9)  # rad
    np.testing.assert_allclose(mujoco[:, 6:], bullet[:, 6:], rtol=0, atol=1e-7)  # rad/s


def test_friction_holds_a_joint_at_rest_and_brakes_it_as_pybullets_does():
    setup = _setup()
    from hmpc_cli.robots.model import RobotModel

    g = RobotModel.plant_model(setup).gravity(setup.initial_q)
    push = np.zeros(6)
    push[0] = 5.0  # N m on the base joint, below its 8 N m of friction: it stays; above: it turns
    for engine in ("pybullet", "mujoco"):
        with open_simulator(setup, 1e-3, engine) as sim:
            sim.set_joint_friction(np.full(6, 8.0))
            for _ in range(200):
                sim.step(g + push)
            held = {"pybullet": 1e-6, "mujoco": 1e-5}[engine]  # MuJoCo's friction creeps at ~1.4e-5 rad/s
            assert abs(sim.state()[0][0] - setup.initial_q[0]) < held, engine
            for _ in range(200):
                sim.step(g + 3 * push)
            assert sim.state()[1][0] > 0.05, engine


def test_a_joint_driven_into_its_limit_stops_there():
    setup = _setup()
    from hmpc_cli.robots.model import RobotModel

    model = RobotModel.plant_model(setup)
    q0 = setup.initial_q.copy()
    q0[5] = setup.limits.upper_rad[5] - 0.05  # the wrist's roll 0.05 rad short of its limit
    for engine in ("pybullet", "mujoco"):
        with open_simulator(setup, 1e-3, engine) as sim:
            sim.reset(q0, np.zeros(6))
            for _ in range(500):
                q, dq = sim.state()
                tau = model.gravity(q)
                tau[5] += 0.5 * setup.limits.torque_nm[5]
                sim.step(tau)
            q, dq = sim.state()
            assert q[5] <= setup.limits.upper_rad[5] + 2e-3, f"{engine}: {q[5] - setup.limits.upper_rad[5]:.3g} past"
            assert q[5] >= setup.limits.upper_rad[5] - 2e-3 and abs(dq[5]) < 1e-2, engine


def test_without_the_extra_the_scenario_names_it(hide_modules):
    hide_modules("mujoco")
    with pytest.raises(ConfigError) as info:
        load_scenario(PAYLOAD, ["simulation.engine=mujoco"])
    message = str(info.value)
    assert "simulation.engine: mujoco" in message and "optional extra 'mujoco'" in message and "\n" not in message


def test_a_sweep_over_the_engine_runs_both_and_they_agree(tmp_path):
    from hmpc_cli import api

    result = api.sweep(
        CONFIGS / "ci" / "payload_short.yaml",
        {"simulation.engine": ["pybullet", "mujoco"]},
        overrides={"simulation.duration_s": 1.0},  # the start dwell and a move
        controllers=["osc"],
        jobs=1,
        results_dir=tmp_path,
        plots=False,
    )
    summary = result.summary
    assert sorted(summary["simulation.engine"]) == ["mujoco", "pybullet"]
    errors = summary.set_index("simulation.engine")["accumulated_position_error_m"]
    assert errors["pybullet"] > 1e-3 and errors["mujoco"] == pytest.approx(errors["pybullet"], rel=1e-9)
