"""A URDF loads from where it lives (issue 13): package:// and relative meshes resolved, a missing
mesh dropped with one warning (it never changes the dynamics), PyBullet's prints kept off stdout."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from hmpc_cli.errors import ConfigError
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.scenario import load_scenario
from hmpc_cli.simulator import Simulator
from tests.conftest import assert_plant_step_is_euler, small_scenario

TRIANGLE_STL = """solid t
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0.05 0 0
vertex 0 0.05 0
endloop
endfacet
endsolid t
"""


def two_link_urdf(mesh: str) -> str:
    """A planar two-link arm whose first link's visual and collision use ``mesh``."""
    inertial = (
        '<inertial><origin xyz="0 0 0.15"/><mass value="{m}"/>'
        '<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{j}"/></inertial>'
    )
    geometry = f'<geometry><mesh filename="{mesh}"/></geometry>'
    return f"""<robot name="two">
  <link name="base"/>
  <link name="l1">{inertial.format(m=2.0, i=0.02, j=0.004)}<visual>{geometry}</visual><collision>{geometry}</collision></link>
  <link name="l2">{inertial.format(m=1.0, i=0.01, j=0.002)}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
</robot>"""


def scenario_for(folder: Path, urdf: str, **robot) -> Path:
    import yaml

    data = small_scenario()
    data["robot"] = {"urdf": urdf, "ee_frame": "l2", "initial_q_rad": [0.3, 0.5], **robot}
    data["tasks"] = [data["tasks"][0]]
    goal = [q + 0.1 for q in data["robot"]["initial_q_rad"]] or [0.0]
    data["trajectory"] = {"start_dwell_s": 0.1, "waypoints": [{"q_rad": goal, "duration_s": 0.2}]}
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_relative_mesh_resolves_against_the_urdfs_folder(tmp_path):
    (tmp_path / "robot" / "meshes").mkdir(parents=True)
    (tmp_path / "robot" / "meshes" / "l1.stl").write_text(TRIANGLE_STL)
    (tmp_path / "robot" / "two.urdf").write_text(two_link_urdf("meshes/l1.stl"))
    setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "robot/two.urdf")))
    assert f'filename="{(tmp_path / "robot" / "meshes" / "l1.stl").resolve()}"' in setup.plant_urdf
    with Simulator(setup, 1e-3) as sim:  # loads from a temporary copy elsewhere
        assert sim.n == 2


def test_package_paths_resolve_through_package_dirs_and_the_urdfs_parents(tmp_path):
    share = tmp_path / "share" / "two_description"
    (share / "meshes").mkdir(parents=True)
    (share / "meshes" / "l1.stl").write_text(TRIANGLE_STL)
    (share / "urdf").mkdir()
    (share / "urdf" / "two.urdf").write_text(two_link_urdf("package://two_description/meshes/l1.stl"))
    # found among the URDF's parent folders
    setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "share/two_description/urdf/two.urdf")))
    assert str((share / "meshes" / "l1.stl").resolve()) in setup.plant_urdf
    # a URDF kept apart from its package: robot.package_dirs (relative to the scenario) finds it
    (tmp_path / "apart").mkdir()
    (tmp_path / "apart" / "two.urdf").write_text(two_link_urdf("package://two_description/meshes/l1.stl"))
    path = scenario_for(tmp_path, "apart/two.urdf", package_dirs=["share"])
    setup = build_robot_setup(load_scenario(path))
    assert str((share / "meshes" / "l1.stl").resolve()) in setup.plant_urdf


def test_package_dirs_that_do_not_exist_are_refused(tmp_path):
    (tmp_path / "two.urdf").write_text(two_link_urdf("meshes/l1.stl"))
    with pytest.raises(ConfigError, match=r"robot.package_dirs: 'nowhere' is not a folder"):
        load_scenario(scenario_for(tmp_path, "two.urdf", package_dirs=["nowhere"]))


def test_a_missing_mesh_is_dropped_with_one_warning_and_changes_no_dynamics(tmp_path, caplog):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "l1.stl").write_text(TRIANGLE_STL)
    (tmp_path / "with.urdf").write_text(two_link_urdf("meshes/l1.stl"))
    (tmp_path / "without.urdf").write_text(two_link_urdf("package://nobody/l1.stl"))
    with caplog.at_level(logging.WARNING, logger="hmpc"):
        missing = build_robot_setup(load_scenario(scenario_for(tmp_path, "without.urdf")))
    assert len(caplog.records) == 1
    assert "2 mesh file(s) not found" in caplog.text and "l1: package://nobody/l1.stl" in caplog.text
    present = build_robot_setup(load_scenario(scenario_for(tmp_path, "with.urdf")))
    trajectories = []
    for setup in (present, missing):
        with Simulator(setup, 1e-3) as sim:
            for _ in range(200):
                sim.step(np.array([3.0, -1.0]))
            trajectories.append(np.concatenate(sim.state()))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])


def test_pybullets_prints_stay_off_stdout(tmp_path, capfd):
    """PyBullet writes b3Warning lines with printf (here: the URDF's base link has no inertial)."""
    (tmp_path / "two.urdf").write_text(two_link_urdf("meshes/none.stl"))
    setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "two.urdf")))
    capfd.readouterr()
    with Simulator(setup, 1e-3):
        pass
    out, err = capfd.readouterr()
    assert out == ""
    assert "b3Warning" in err  # PyBullet's own line, on stderr


def test_a_locked_joint_is_fixed_where_it_was_locked(tmp_path):
    """Plant and model lose the joint; the arm's kinematics and dynamics are the full arm's with
    that joint held at its position."""
    from hmpc_cli.robots.model import RobotModel

    (tmp_path / "two.urdf").write_text(two_link_urdf("meshes/none.stl"))
    full = build_robot_setup(load_scenario(scenario_for(tmp_path, "two.urdf")))
    path = scenario_for(tmp_path, "two.urdf", locked_joints={"j2": 0.7}, initial_q_rad=[0.3])
    locked = build_robot_setup(load_scenario(path))
    assert locked.joint_names == ("j1",)
    m_full, m_locked = RobotModel.plant_model(full), RobotModel.plant_model(locked)
    for q1 in (-0.4, 0.3, 1.2):
        p_full, R_full = m_full.pose(np.array([q1, 0.7]))
        p_locked, R_locked = m_locked.pose(np.array([q1]))
        np.testing.assert_allclose(p_locked, p_full, atol=1e-12)
        np.testing.assert_allclose(R_locked, R_full, atol=1e-12)
        g_full = m_full.gravity(np.array([q1, 0.7]))
        np.testing.assert_allclose(m_locked.gravity(np.array([q1])), g_full[:1], atol=1e-12)
    with Simulator(locked, 1e-3) as sim:
        assert sim.n == 1
        q = np.array([0.9])
        np.testing.assert_allclose(sim.inverse_dynamics(q, np.zeros(1), np.zeros(1)), m_locked.gravity(q), rtol=1e-9)


def test_mimic_joints_are_locked_with_a_warning_and_unknown_locks_are_refused(tmp_path, caplog):
    text = two_link_urdf("meshes/none.stl").replace(
        '<limit lower="-3" upper="3" effort="50" velocity="3"/></joint>\n</robot>',
        '<limit lower="-3" upper="3" effort="50" velocity="3"/><mimic joint="j1" multiplier="2" offset="0.1"/>'
        "</joint>\n</robot>",
    )
    assert "<mimic" in text
    (tmp_path / "mimic.urdf").write_text(text)
    with caplog.at_level(logging.WARNING, logger="hmpc"):
        setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "mimic.urdf", initial_q_rad=[0.3])))
    assert setup.joint_names == ("j1",)
    assert "joint j2 mimics j1, which moves: j2 is locked at 0.1" in caplog.text
    caplog.clear()
    path = scenario_for(tmp_path, "mimic.urdf", initial_q_rad=[], locked_joints={"j1": 0.2})
    with pytest.raises(ConfigError, match="robot: no moving joint left"):
        load_scenario(path)
    (tmp_path / "two.urdf").write_text(two_link_urdf("meshes/none.stl"))
    path = scenario_for(tmp_path, "two.urdf", locked_joints={"elbow": 0.2}, initial_q_rad=[0.3])
    with pytest.raises(
        ConfigError,
        match=r"scenario.yaml: robot.locked_joints: 'elbow' is not a moving joint of the URDF \(joints: j1, j2\)",
    ):
        load_scenario(path)


def test_continuous_joints_are_one_unbounded_coordinate_in_plant_and_model(tmp_path):
    from hmpc_cli.robots.model import RobotModel

    text = two_link_urdf("meshes/none.stl").replace(
        '<joint name="j1" type="revolute">', '<joint name="j1" type="continuous">'
    )
    (tmp_path / "cont.urdf").write_text(text)
    setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "cont.urdf")))
    assert setup.limits.lower_rad[0] == -np.inf and setup.limits.upper_rad[0] == np.inf
    model = RobotModel.plant_model(setup)
    assert model.n == 2
    q = np.array([7.0, 0.4])  # past 2 pi: unwrapped
    with Simulator(setup, 1e-3) as sim:
        sim.reset(q, np.zeros(2))
        np.testing.assert_allclose(sim.state()[0], q)
        np.testing.assert_allclose(sim.inverse_dynamics(q, np.zeros(2), np.zeros(2)), model.gravity(q), rtol=1e-9)


def test_pandas_fingers_locked_it_loads_in_place_as_a_seven_joint_arm(tmp_path):
    from example_robot_data.robots_loader import getModelPath

    from hmpc_cli.robots.model import RobotModel

    urdf = Path(getModelPath("panda_description/urdf/panda.urdf")).resolve() / "panda_description/urdf/panda.urdf"
    path = scenario_for(
        tmp_path,
        str(urdf),
        ee_frame="panda_hand",
        locked_joints={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        initial_q_rad=[0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8],
    )
    setup = build_robot_setup(load_scenario(path))
    assert setup.n == 7 and "panda_finger_joint1" not in setup.joint_names
    model = RobotModel.plant_model(setup)
    with Simulator(setup, 1e-3) as sim:
        assert sim.n == 7
        q = setup.initial_q
        np.testing.assert_allclose(sim.mass_matrix(q), model.mass_matrix(q), atol=1e-8)


def _robots_from_other_packages() -> dict[str, dict]:
    """URDFs nobody here wrote, loaded in place: (robot keys of a scenario) by name."""
    import pybullet_data
    from example_robot_data.robots_loader import getModelPath

    def erd(sub: str) -> str:
        return str(Path(getModelPath(sub)).resolve() / sub)

    return {
        "ur5": {"urdf": erd("ur_description/urdf/ur5_robot.urdf"), "ee_frame": "tool0"},
        "panda": {
            "urdf": erd("panda_description/urdf/panda.urdf"),
            "ee_frame": "panda_hand",
            "locked_joints": {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
            "initial_q_rad": [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8],
        },
        "iiwa": {  # joint damping 0.5 N m s/rad on every joint
            "urdf": str(Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"),
            "ee_frame": "lbr_iiwa_link_7",
            "torque_limits_nm": [320, 320, 176, 176, 110, 40, 40],
        },
    }


@pytest.mark.parametrize("joint_dynamics", ["urdf", "none"])
@pytest.mark.parametrize("robot", ["ur5", "panda", "iiwa"])
def test_one_simulator_step_is_the_models_forward_dynamics(tmp_path, robot, joint_dynamics):
    """A whole stepSimulation (with a 2 kg payload, joint damping, locked joints) against
    semi-implicit Euler on the model's forward dynamics, at random states and torques."""
    import yaml

    from hmpc_cli.robots.model import RobotModel

    spec = _robots_from_other_packages()[robot]
    path = scenario_for(tmp_path, spec["urdf"], ee_frame=spec["ee_frame"], joint_dynamics=joint_dynamics)
    data = yaml.safe_load(path.read_text())
    n = 7 if robot != "ur5" else 6
    data["robot"]["initial_q_rad"] = [0.1] * n
    data["robot"].update({k: v for k, v in spec.items() if k not in ("urdf", "ee_frame")})
    data["trajectory"]["waypoints"][0]["q_rad"] = [q + 0.1 for q in data["robot"]["initial_q_rad"]]
    data["payload"] = {"mass_kg": 2.0, "com_offset_m": [0.0, 0.02, 0.08], "size_m": [0.1, 0.1, 0.1]}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    setup = build_robot_setup(load_scenario(path))
    assert RobotModel.plant_model(setup).damped == (joint_dynamics == "urdf" and robot in ("panda", "iiwa"))
    assert_plant_step_is_euler(setup, robot, 2.0, states=5, seed=3)


def assert_one_step_agrees(setup) -> None:
    """One simulator step from a moving state equals semi-implicit Euler on the plant model."""
    from hmpc_cli.robots.model import RobotModel

    model = RobotModel.plant_model(setup)
    q, dq, tau = np.array([0.4, 0.7]), np.array([0.5, -1.0]), np.array([3.0, 1.0])
    with Simulator(setup, 1e-3) as sim:
        sim.reset(q, dq)
        sim.step(tau)
        np.testing.assert_allclose(sim.state()[1], dq + 1e-3 * model.forward_dynamics(q, dq, tau), rtol=0, atol=1e-12)


def test_a_link_without_inertial_is_massless_in_both_engines(tmp_path, caplog):
    """PyBullet would give it 1 kg; with an explicit zero inertial both agree (one step, exactly)."""

    text = two_link_urdf("meshes/none.stl").replace(
        "</robot>",
        '<link name="tip"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>'
        '<joint name="tipj" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0 0 0.2"/></joint></robot>',
    )
    (tmp_path / "tip.urdf").write_text(text)
    with caplog.at_level(logging.WARNING, logger="hmpc"):
        setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "tip.urdf")))
    assert "links with geometry but no <inertial>, simulated as massless: tip" in caplog.text
    assert_one_step_agrees(setup)


def test_an_unphysical_inertia_is_zeroed_in_both_engines_with_a_warning(tmp_path, caplog):

    text = two_link_urdf("meshes/none.stl").replace(
        'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"',
        'ixx="0.01" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.02"',
    )
    (tmp_path / "bad.urdf").write_text(text)
    with caplog.at_level(logging.WARNING, logger="hmpc"):
        setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "bad.urdf")))
    assert "break the triangle inequality" in caplog.text and "l2 (0.001, 0.01, 0.02)" in caplog.text
    assert_one_step_agrees(setup)


def test_a_urdf_named_by_package_is_found_or_refused_with_its_name(tmp_path):
    share = tmp_path / "share" / "two_description"
    (share / "urdf").mkdir(parents=True)
    (share / "urdf" / "two.urdf").write_text(two_link_urdf("package://two_description/meshes/none.stl"))
    path = scenario_for(tmp_path, "package://two_description/urdf/two.urdf", package_dirs=["share"])
    assert build_robot_setup(load_scenario(path)).joint_names == ("j1", "j2")
    path = scenario_for(tmp_path, "package://nobody/urdf/two.urdf")
    with pytest.raises(ConfigError, match=r"robot.urdf: package://nobody/urdf/two.urdf is in none of the package"):
        load_scenario(path)


def four_joint_urdf(transmissions: bool) -> str:
    """A four-joint chain: j1 continuous, j2 revolute, j3 revolute (to lock), j4 mimicking j3; with
    ``transmissions`` each joint is named again in a ``<transmission>`` (as ROS URDFs do) and in a
    ``<gazebo>`` plugin, which only the ``<robot>``'s own ``<joint>`` children may be read as."""
    inertial = (
        '<inertial><origin xyz="0 0 0.1"/><mass value="{m}"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/></inertial>'
    )
    links = "".join(f'<link name="l{k}">{inertial.format(m=2.0 - 0.3 * k)}</link>' for k in range(1, 5))
    joints = []
    for k, (kind, extra) in enumerate(
        [("continuous", ""), ("revolute", ""), ("revolute", ""), ("revolute", '<mimic joint="j3" multiplier="-1"/>')],
        start=1,
    ):
        parent = "base" if k == 1 else f"l{k - 1}"
        axis = "0 0 1" if k == 1 else "0 1 0"
        joints.append(
            f'<joint name="j{k}" type="{kind}"><parent link="{parent}"/><child link="l{k}"/>'
            f'<origin xyz="0 0 {0.2 if k > 1 else 0.1}"/><axis xyz="{axis}"/>'
            f'<limit lower="-2" upper="2" effort="60" velocity="3"/>{extra}</joint>'
        )
    extra = ""
    if transmissions:
        extra = "".join(
            f'<transmission name="t{k}"><type>transmission_interface/SimpleTransmission</type>'
            f'<joint name="j{k}"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>'
            f'</joint><actuator name="a{k}"><mechanicalReduction>100</mechanicalReduction></actuator></transmission>'
            for k in range(1, 5)
        )
        extra += '<gazebo><plugin name="p" filename="none.so"><joint name="j1"/><joint name="j3"/></plugin></gazebo>'
    return f'<robot name="four"><link name="base"/>{links}{"".join(joints)}{extra}</robot>'


def test_transmissions_naming_every_joint_change_nothing(tmp_path, caplog):
    """Issue 29: a walk over every ``<joint>`` element took a transmission's for the joint, so a
    continuous joint was never rewritten (Kinova's URDF was refused) and locks and mimics were applied
    to the wrong element. With continuous, locked and mimic joints among them, the URDF with
    transmissions builds the same robot as the one without."""
    from hmpc_cli.robots.model import RobotModel

    setups = {}
    for flag in (False, True):
        (tmp_path / f"four_{flag}.urdf").write_text(four_joint_urdf(flag))
        path = scenario_for(
            tmp_path, f"four_{flag}.urdf", ee_frame="l4", initial_q_rad=[0.3, 0.5], locked_joints={"j3": 0.4}
        )
        with caplog.at_level(logging.WARNING):
            setups[flag] = build_robot_setup(load_scenario(path))
    plain, with_transmissions = setups[False], setups[True]
    assert with_transmissions.joint_names == plain.joint_names == ("j1", "j2")
    assert with_transmissions.limits.lower_rad[0] == -np.inf  # j1 is continuous: unbounded, one coordinate
    np.testing.assert_array_equal(with_transmissions.limits.upper_rad, plain.limits.upper_rad)
    models = {flag: RobotModel.plant_model(setup) for flag, setup in setups.items()}
    for q in (np.array([0.3, 0.5]), np.array([7.0, -1.2])):
        np.testing.assert_allclose(models[True].gravity(q), models[False].gravity(q), atol=1e-12)
        for a, b in zip(models[True].pose(q), models[False].pose(q)):
            np.testing.assert_allclose(a, b, atol=1e-12)
    with Simulator(with_transmissions, 1e-3) as sim:
        q = np.array([7.0, -1.2])
        sim.reset(q, np.zeros(2))
        np.testing.assert_allclose(
            sim.inverse_dynamics(q, np.zeros(2), np.zeros(2)), models[True].gravity(q), rtol=1e-9
        )
    assert "mimics" not in caplog.text  # j4 mimics the locked j3: fixed at -0.4 without a warning


def two_armed_urdf() -> str:
    """A torso on a floating joint (a mobile base) with a waist joint, a head and two two-joint arms."""
    inertial = (
        '<inertial><origin xyz="0 0 0.1"/><mass value="1.5"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/></inertial>'
    )
    links = ["world", "base", "torso", "head", "l1", "l2", "r1", "r2"]
    body = "".join(f'<link name="{name}">{inertial if name != "world" else ""}</link>' for name in links)

    def joint(name, kind, parent, child, xyz="0 0 0.2", axis="0 1 0"):
        limit = '<limit lower="-2" upper="2" effort="80" velocity="3"/>' if kind != "floating" else ""
        return (
            f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>{limit}</joint>'
        )

    joints = [
        joint("base_free", "floating", "world", "base", "0 0 0"),
        joint("waist", "revolute", "base", "torso", axis="0 0 1"),
        joint("neck", "revolute", "torso", "head"),
        joint("l_shoulder", "revolute", "torso", "l1", "0 0.2 0.3"),
        joint("l_elbow", "revolute", "l1", "l2"),
        joint("r_shoulder", "revolute", "torso", "r1", "0 -0.2 0.3"),
        joint("r_elbow", "revolute", "r1", "r2"),
    ]
    return f'<robot name="two_armed">{body}{"".join(joints)}</robot>'


def test_ee_frame_picks_the_arm_inside_a_bigger_robot(tmp_path, caplog):
    """Issue 29: the chain from the root to ee_frame is the arm; the moving joints off it are locked (at 0
    or at robot.locked_joints' value) with one warning that counts them; a floating base joint is fixed
    with a warning."""
    import xml.etree.ElementTree as ET

    (tmp_path / "two_armed.urdf").write_text(two_armed_urdf())
    path = scenario_for(
        tmp_path, "two_armed.urdf", ee_frame="r2", initial_q_rad=[0.1, 0.3, 0.5], locked_joints={"l_shoulder": 0.4}
    )
    with caplog.at_level(logging.WARNING):
        setup = build_robot_setup(load_scenario(path))
    assert setup.joint_names == ("waist", "r_shoulder", "r_elbow")
    warnings = [r.getMessage() for r in caplog.records if "off the chain" in r.getMessage()]
    assert len(warnings) == 1 and "2 moving joint(s) off the chain from 'world'" in warnings[0]
    assert "neck" in warnings[0] and "l_elbow" in warnings[0] and "l_shoulder" not in warnings[0]
    assert any("floating joint(s) taken as fixed" in r.getMessage() and "base_free" in r.getMessage()
               for r in caplog.records)  # fmt: skip
    plant = ET.fromstring(setup.plant_urdf)
    kinds = {j.get("name"): j.get("type") for j in plant.findall("joint")}
    assert kinds["neck"] == kinds["l_elbow"] == kinds["l_shoulder"] == kinds["base_free"] == "fixed"
    shoulder = next(j for j in plant.findall("joint") if j.get("name") == "l_shoulder")
    np.testing.assert_allclose([float(v) for v in shoulder.find("origin").get("rpy").split()], [0, 0.4, 0], atol=1e-12)
    with Simulator(setup, 1e-3) as sim:  # the locked rest of the robot is a rigid part of the plant
        from hmpc_cli.robots.model import RobotModel

        q = np.array([0.1, 0.3, 0.5])
        sim.reset(q, np.zeros(3))
        np.testing.assert_allclose(
            sim.inverse_dynamics(q, np.zeros(3), np.zeros(3)), RobotModel.plant_model(setup).gravity(q), rtol=1e-9
        )


def test_an_ee_frame_that_is_no_link_is_one_line_naming_the_key(tmp_path):
    (tmp_path / "two_armed.urdf").write_text(two_armed_urdf())
    path = scenario_for(tmp_path, "two_armed.urdf", ee_frame="r3", initial_q_rad=[0.1, 0.3, 0.5])
    with pytest.raises(ConfigError, match=r"scenario.yaml: robot.ee_frame: 'r3' is not a link of the URDF"):
        load_scenario(path)


def test_hostile_urdfs_are_refused_or_defused_up_front(tmp_path, caplog):
    """Issue 30 F: a mesh reference to a file that is no mesh is dropped as a missing mesh (never handed to
    an engine), a mimic of an undefined joint and a second root link are one line naming the URDF's key."""
    (tmp_path / "passwd.urdf").write_text(two_link_urdf("../../../../../../../../etc/passwd"))
    with caplog.at_level(logging.WARNING):
        setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "passwd.urdf")))
    assert "passwd" not in setup.plant_urdf and "mesh file(s) not found" in caplog.text
    ghost = two_link_urdf("meshes/none.stl").replace(
        '<limit lower="-3" upper="3" effort="50" velocity="3"/></joint>\n</robot>',
        '<limit lower="-3" upper="3" effort="50" velocity="3"/><mimic joint="ghost"/></joint>\n</robot>',
    )
    assert "ghost" in ghost
    (tmp_path / "ghost.urdf").write_text(ghost)
    with pytest.raises(ConfigError, match=r"robot.urdf: joint j2 mimics 'ghost', which the URDF does not define"):
        load_scenario(scenario_for(tmp_path, "ghost.urdf", initial_q_rad=[0.3]))
    (tmp_path / "forest.urdf").write_text(
        two_link_urdf("meshes/none.stl").replace("</robot>", '<link name="loose"/></robot>')
    )
    with pytest.raises(ConfigError, match=r"robot.urdf: 2 root links \(base, loose\): a robot is one tree"):
        load_scenario(scenario_for(tmp_path, "forest.urdf"))


def test_a_negative_mass_is_refused_naming_the_link(tmp_path):
    (tmp_path / "neg.urdf").write_text(
        two_link_urdf("meshes/none.stl").replace('<mass value="1.0"/>', '<mass value="-3"/>')
    )
    with pytest.raises(Exception, match=r"robot.urdf: link l2 has a negative mass \(-3 kg\)"):
        build_robot_setup(load_scenario(scenario_for(tmp_path, "neg.urdf")))


def test_a_mesh_outside_the_urdfs_package_is_never_read(tmp_path, caplog):
    """Issue 30 F: a relative path that climbs out of the URDF's description package (its folder's parent
    tree) names no mesh of the robot's, even when a file is there: dropped as a missing mesh."""
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "m.stl").write_text(TRIANGLE_STL)
    package = tmp_path / "pkg" / "robot_description" / "urdf"
    package.mkdir(parents=True)
    (package.parent / "meshes").mkdir()
    (package.parent / "meshes" / "ok.stl").write_text(TRIANGLE_STL)
    (package / "escape.urdf").write_text(two_link_urdf("../../../elsewhere/m.stl"))
    (package / "inside.urdf").write_text(two_link_urdf("../meshes/ok.stl"))
    with caplog.at_level(logging.WARNING):
        escaped = build_robot_setup(load_scenario(scenario_for(package, "escape.urdf")))
    assert "elsewhere" not in escaped.plant_urdf and "mesh file(s) not found" in caplog.text
    inside = build_robot_setup(load_scenario(scenario_for(package, "inside.urdf")))
    assert str((package.parent / "meshes" / "ok.stl").resolve()) in inside.plant_urdf


def test_the_plant_loads_without_the_meshes_and_moves_as_with_them(tmp_path, monkeypatch):
    """The simulator leaves the links' visual and collision geometry out (loading a meshed arm's meshes
    was 0.3–1.4 s a rollout): nothing touches anything in it, so every step is what the same URDF
    with its meshes steps, bit for bit."""
    import hmpc_cli.simulator as simulator

    spec = _robots_from_other_packages()["ur5"]
    setup = build_robot_setup(load_scenario(scenario_for(tmp_path, spec["urdf"], ee_frame=spec["ee_frame"],
                                                         initial_q_rad=[0.3, -1.3, 1.6, -1.9, -1.57, 0.2])))  # fmt: skip
    assert "<mesh" in setup.plant_urdf
    rng = np.random.default_rng(5)
    torques = rng.uniform(-0.3, 0.3, (300, setup.n)) * setup.limits.torque_nm
    runs = []
    for strip in (simulator.without_geometry, lambda text: text):
        monkeypatch.setattr(simulator, "without_geometry", strip)
        with Simulator(setup, 1e-3) as sim:
            shapes = sum(len(sim._p.getCollisionShapeData(sim.body, j, physicsClientId=sim.client)) for j in sim.joints)
            states = []
            for tau in torques:
                sim.step(tau)
                states.append(np.concatenate(sim.state()))
        runs.append((shapes, np.array(states)))
    (stripped_shapes, stripped), (meshed_shapes, meshed) = runs
    assert stripped_shapes == 0 and meshed_shapes > 0
    assert np.ptp(meshed[:, : setup.n], axis=0).min() > 1e-3  # every joint moved
    np.testing.assert_array_equal(stripped, meshed)
