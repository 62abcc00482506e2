"""A URDF loads from where it lives (issue 13): package:// and relative meshes resolved, a missing
mesh dropped with one warning (it never changes the dynamics), PyBullet's prints kept off stdout."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from hmpc_cli.config import load_scenario
from hmpc_cli.errors import ConfigError
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.simulator import Simulator
from tests.conftest import small_scenario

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
    data["trajectory"] = {"start_dwell_s": 0.1, "waypoints": [{"q_rad": [0.4, 0.6], "duration_s": 0.2}]}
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
    """PyBullet writes b3Warning lines with printf; a link whose inertia breaks the triangle
    inequality makes it print one while loading."""
    text = two_link_urdf("meshes/none.stl").replace(
        'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"',
        'ixx="0.01" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.02"',
    )
    (tmp_path / "two.urdf").write_text(text)
    setup = build_robot_setup(load_scenario(scenario_for(tmp_path, "two.urdf")))
    capfd.readouterr()
    with Simulator(setup, 1e-3):
        pass
    out, err = capfd.readouterr()
    assert out == ""
    assert "inertia" in err  # PyBullet's own line, on stderr
