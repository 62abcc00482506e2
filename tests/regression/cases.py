"""The CI-sized simulations that the regression and the claim tests read, each run once per session.

A case is a scenario file, overrides and the controllers to simulate; ``metrics(case, controller)``
simulates on first use and caches the rollout's metrics (a payload_short dynamic MPC takes ~5 s).
The cache is a process's: the tests that read a case are put in its ``xdist_group`` (``on``,
``grouped``; pyproject's ``--dist loadgroup``), so that one pytest-xdist worker runs them all and
simulates the case once (apart, both workers simulated the 20 s realistic case: ~40 s of CPU twice)."""

from __future__ import annotations

import importlib.util
import re
import tempfile
from functools import cache
from pathlib import Path

import pytest
import yaml

from hmpc_cli.metrics import compute_metrics
from hmpc_cli.rollout import Rollout
from hmpc_cli.runner import simulate
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS

ALL = ["osc", "hierarchical_ik", "kinematic_mpc", "dynamic_mpc"]
BASELINES = ["qp_osc"]  # the shipped payload files' one-step QP (issue 34)
# Crocoddyl's nonlinear MPC at the dynamic MPC's horizon, where the optional extra is installed (it is in
# [dev]): claims only, no frozen references (its arithmetic is Crocoddyl's Eigen, outside the spread study)
CROCODDYL = ["crocoddyl_mpc"] if importlib.util.find_spec("crocoddyl") else []
CROCODDYL_OVERRIDES = ["controllers.crocoddyl_mpc={kind: crocoddyl_mpc, horizon: 40}"] if CROCODDYL else []
UNREFERENCED = set(CROCODDYL)
# case name -> (scenario file, overrides, controllers)
CASES = {
    # the 12 kg parcel's saturating cycle
    "payload_short": (CONFIGS / "ci" / "payload_short.yaml", CROCODDYL_OVERRIDES, ALL + BASELINES + CROCODDYL),
    # the same path with a 1 kg parcel: nothing saturates, so each MPC must be as good as its nominal
    "easy_short": (CONFIGS / "ci" / "payload_short.yaml", ["payload.mass_kg=1"], ALL + BASELINES),
    "singularity": (CONFIGS / "singularity.yaml", [], ["hierarchical_ik", "kinematic_mpc"]),
    # a robot nobody here described: UFACTORY's xArm6 as pybullet_data ships it, on a 2.9 s path
    "xarm6": (None, [], ALL),
    # Universal Robots' UR5 loaded in place from example-robot-data (package:// meshes), on a 3.6 s path
    "ur5": (None, [], ALL),
    # a redundant arm: Franka's Panda (example-robot-data, fingers locked), the shipped example
    "panda": (CONFIGS / "examples" / "panda.yaml", [], ALL),
    # the payload path on a real digital loop (one tick of delay nobody is told of, a 200 Hz torque loop,
    # noise, unknown friction): its first 20 s, two parcel cycles and a half (issue 27)
    "realistic": (
        CONFIGS / "payload_realistic.yaml",
        ["simulation.duration_s=20"],
        ["osc", "dynamic_mpc", "kinematic_mpc", "qp_osc"],
    ),
    # the 1 kg path slow enough for the RS007N's acceleration limits, which the kinematic MPC keeps here (issue 28)
    "easy_slow": (None, [], ["hierarchical_ik", "kinematic_mpc"]),
    # Kinova's j2s6s200 (example-robot-data): transmissions that name every joint again, continuous joints
    "kinova": (None, [], ALL),
    # a second redundant arm: KUKA's LBR iiwa (pybullet_data), 7 joints
    "iiwa": (None, [], ALL),
    # arms inside bigger robots: Baxter's right arm (the shipped example) and TIAGo's arm (issue 29)
    "baxter": (CONFIGS / "examples" / "baxter.yaml", [], ALL),
    "tiago": (None, [], ALL),
}
# the paper's two claims on the second engine (issue 35), where the optional extra is installed
MUJOCO = importlib.util.find_spec("mujoco") is not None
if MUJOCO:
    CASES["payload_short_mujoco"] = (
        CONFIGS / "ci" / "payload_short.yaml",
        ["simulation.engine=mujoco"],
        ["osc", "dynamic_mpc"],
    )
    CASES["singularity_mujoco"] = (
        CONFIGS / "singularity.yaml",
        ["simulation.engine=mujoco"],
        ["hierarchical_ik", "kinematic_mpc"],
    )
PAYLOAD_CASES = ["payload_short", *(["payload_short_mujoco"] if MUJOCO else [])]
SINGULARITY_CASES = ["singularity", *(["singularity_mujoco"] if MUJOCO else [])]
# the cases whose figures are frozen in references.json (the claim tests read every case)
REFERENCE_CASES = ("payload_short", "singularity")


def grouped(case: str):
    """The mark that sends a test reading ``case`` to the worker that simulates it."""
    return pytest.mark.xdist_group(case)


def on(case: str, *values):
    """A parameter set of a test that reads ``case`` (``pytest.param`` in the case's group)."""
    return pytest.param(case, *values, marks=grouped(case))


XARM_SCENARIO = {
    "name": "xarm6",
    "robot": {"urdf": "xarm6.urdf", "ee_frame": "link6", "initial_q_rad": [0.0, -0.3, -0.8, 0.0, 1.1, 0.0]},
    "tasks": [
        {"kind": "position", "kp": [100, 100, 100], "kd": [20, 20, 20], "mpc_weight": 10},
        {"kind": "orientation", "kp": [50, 50, 50], "kd": [14, 14, 14], "mpc_weight": 10},
    ],
    "joint_impedance": {"kp": [100, 100, 100, 50, 50, 10], "kd": [3, 5, 5, 0.2, 0.2, 0.1]},
    "simulation": {"dt_s": 0.001},
    "trajectory": {
        "start_dwell_s": 0.2,
        "waypoints": [
            {"position_m": [0.35, 0.15, 0.25], "rpy_rad": [3.14159, 0.0, 0.4], "duration_s": 1.2, "dwell_s": 0.2},
            {"position_m": [0.30, -0.15, 0.35], "rpy_rad": [3.14159, 0.3, -0.2], "duration_s": 1.2, "dwell_s": 0.1},
        ],
    },
    "controllers": {
        "osc": {},
        "hierarchical_ik": {},
        "kinematic_mpc": {"horizon": 10, "damping_weight": 1e-4, "acceleration_weight": 1e-10},
        "dynamic_mpc": {"horizon": 10, "damping_weight": 1e-4, "solver": "daqp", "formulation": "condensed"},
    },
}


@cache
def xarm_scenario() -> Path:
    """The xArm6 URDF of pybullet_data without its meshes and joint damping/friction (which the plant
    would load and the model not: issue 13), its transmissions kept (issue 29), and a scenario on it, in
    a temporary folder."""
    import pybullet_data

    text = (Path(pybullet_data.getDataPath()) / "xarm" / "xarm6_robot.urdf").read_text()
    for tag in ("visual", "collision"):
        text = re.sub(rf"<{tag}\b.*?</{tag}>", "", text, flags=re.S)
    text = re.sub(r"<dynamics[^>]*/>", "", text)
    folder = Path(tempfile.mkdtemp(prefix="hmpc-xarm6-"))
    (folder / "xarm6.urdf").write_text(text)
    (folder / "xarm6.yaml").write_text(yaml.safe_dump(XARM_SCENARIO, sort_keys=False))
    return folder / "xarm6.yaml"


UR5_SCENARIO = {
    "name": "ur5",
    "robot": {"ee_frame": "tool0", "initial_q_rad": [0.3, -1.3, 1.6, -1.9, -1.57, 0.2]},
    "tasks": XARM_SCENARIO["tasks"],
    "joint_impedance": {"kp": [200, 200, 100, 50, 50, 20], "kd": [10, 10, 5, 1, 1, 0.5]},
    "simulation": {"dt_s": 0.001},
    "trajectory": {
        "start_dwell_s": 0.2,
        "waypoints": [
            {
                "position_m": [0.627, 0.427, 0.203],
                "rpy_rad": [-2.813, -0.193, -1.071],
                "duration_s": 1.5,
                "dwell_s": 0.2,
            },
            {
                "position_m": [0.427, 0.177, 0.403],
                "rpy_rad": [-3.313, 0.207, -1.771],
                "duration_s": 1.5,
                "dwell_s": 0.2,
            },
        ],
    },
    "controllers": XARM_SCENARIO["controllers"],
}


def in_place(scenario: dict, package: str, relative: str) -> Path:
    """``scenario`` on the URDF ``relative`` of ``package`` (example-robot-data or pybullet_data), read where
    the package installed it, written into a temporary folder as ``<name>.yaml``."""
    from tests.regression.catalog import urdf_path

    data = {**scenario, "robot": {**scenario["robot"], "urdf": str(urdf_path(package, relative))}}
    folder = Path(tempfile.mkdtemp(prefix=f"hmpc-{scenario['name']}-"))
    (folder / f"{scenario['name']}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return folder / f"{scenario['name']}.yaml"


@cache
def ur5_scenario() -> Path:
    """A scenario on example-robot-data's UR5, its URDF read where the package installed it."""
    return in_place(UR5_SCENARIO, "example-robot-data", "ur_description/urdf/ur5_robot.urdf")


KINOVA_Q0 = [4.80, 3.05, 1.36, 4.24, 1.45, 1.31]  # about Kinova's "home" (275, 175, 78, 243, 83, 75 deg)
KINOVA_SCENARIO = {
    "name": "kinova",
    "robot": {"ee_frame": "j2s6s200_end_effector", "initial_q_rad": KINOVA_Q0},
    "tasks": XARM_SCENARIO["tasks"],
    "joint_impedance": {"kp": [100, 100, 100, 30, 30, 10], "kd": [3, 5, 5, 0.2, 0.2, 0.1]},
    "simulation": {"dt_s": 0.001},
    "trajectory": {
        "start_dwell_s": 0.2,
        "waypoints": [  # poses by forward kinematics: a small Cartesian move within its 0.63 rad/s
            {
                "q_rad": [q + d for q, d in zip(KINOVA_Q0, [0.25, -0.2, 0.2, 0.2, -0.2, 0.3])],
                "duration_s": 1.5,
                "dwell_s": 0.3,
            },
        ],
    },
    "controllers": XARM_SCENARIO["controllers"],
}


@cache
def kinova_scenario() -> Path:
    """Kinova's j2s6s200 from example-robot-data, read in place: a URDF whose ``<transmission>`` blocks
    name every joint again (issue 29), with continuous joints and its fingers' fixed joints."""
    return in_place(KINOVA_SCENARIO, "example-robot-data", "kinova_description/robots/kinova.urdf")


IIWA_Q0 = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]
IIWA_SCENARIO = {
    "name": "iiwa",
    "robot": {
        "urdf": "kuka_iiwa/model.urdf",
        "ee_frame": "lbr_iiwa_link_7",
        "initial_q_rad": IIWA_Q0,
        # the URDF says 10 rad/s and 300 N m for every joint; KUKA's data sheet of the LBR iiwa 7 R800:
        # 98, 98, 100, 130, 140, 180, 180 deg/s and 176, 176, 110, 110, 110, 40, 40 N m
        "velocity_limits_rad_s": [1.71, 1.71, 1.75, 2.27, 2.44, 3.14, 3.14],
        "torque_limits_nm": [176, 176, 110, 110, 110, 40, 40],
    },
    "tasks": XARM_SCENARIO["tasks"],
    "joint_impedance": {"kp": [200, 200, 100, 100, 50, 50, 20], "kd": [10, 10, 5, 5, 1, 1, 0.5]},
    "simulation": {"dt_s": 0.001},
    "trajectory": {
        "start_dwell_s": 0.2,
        "waypoints": [  # poses by forward kinematics: a mild Cartesian move and back
            {
                "q_rad": [q + d for q, d in zip(IIWA_Q0, [0.4, 0.2, 0.0, 0.3, 0.0, -0.3, 0.3])],
                "duration_s": 1.5,
                "dwell_s": 0.2,
            },
            {"q_rad": IIWA_Q0, "duration_s": 1.5, "dwell_s": 0.5},
        ],
    },
    "controllers": {
        "osc": {},
        "hierarchical_ik": {},
        "kinematic_mpc": {"horizon": 10, "damping_weight": 1e-4, "acceleration_weight": 1e-10},
        "dynamic_mpc": {"horizon": 40, "damping_weight": 1e-4},
    },
}


@cache
def iiwa_scenario() -> Path:
    """KUKA's LBR iiwa as pybullet_data ships it (7 joints: redundant for the pose task), on a mild path."""
    return in_place(IIWA_SCENARIO, "pybullet_data", "kuka_iiwa/model.urdf")


TIAGO_Q0 = [0.2, -1.34, -0.2, 1.94, -1.57, 1.0, 0.0]
TIAGO_SCENARIO = {
    "name": "tiago",
    "robot": {
        "ee_frame": "arm_7_link",  # the arm: the wheels, head and hand joints off its chain are locked
        "initial_q_rad": TIAGO_Q0,
        "locked_joints": {"torso_lift_joint": 0.15},  # on the chain, but a 0.07 m/s lift: held
    },
    "tasks": XARM_SCENARIO["tasks"],
    "joint_impedance": {"kp": [100] * 7, "kd": [3] * 7},
    "simulation": {"dt_s": 0.001},
    "trajectory": {
        "start_dwell_s": 0.2,
        "waypoints": [
            {
                "q_rad": [q + d for q, d in zip(TIAGO_Q0, [0.15, -0.1, 0.1, 0.15, -0.1, 0.15, 0.1])],
                "duration_s": 1.5,
                "dwell_s": 0.3,
            },
        ],
    },
    "controllers": XARM_SCENARIO["controllers"] | {"dynamic_mpc": {"horizon": 40, "damping_weight": 1e-4}},
}


@cache
def tiago_scenario() -> Path:
    """PAL's TIAGo from example-robot-data, read in place: an arm inside a mobile robot (issue 29)."""
    return in_place(TIAGO_SCENARIO, "example-robot-data", "tiago_description/robots/tiago.urdf")


EASY_SLOWDOWN = 3.6  # the CI payload path this much slower: its accelerations within the RS007N's limits


@cache
def easy_slow_scenario() -> Path:
    """The CI payload path with a 1 kg parcel, every move ``EASY_SLOWDOWN`` × longer, and the kinematic
    MPC held to the RS007N's acceleration limits (which its shipped file switches off): an easy path on
    which no limit binds, so the MPC must track as its nominal does (issue 28)."""
    data = yaml.safe_load((CONFIGS / "ci" / "payload_short.yaml").read_text())
    data["name"] = "easy_slow"
    data["payload"]["mass_kg"] = 1.0
    for waypoint in data["trajectory"]["waypoints"]:
        waypoint["duration_s"] = round(waypoint["duration_s"] * EASY_SLOWDOWN, 2)
    data["controllers"]["kinematic_mpc"]["acceleration_limits"] = True
    folder = Path(tempfile.mkdtemp(prefix="hmpc-easy-slow-"))
    (folder / "easy_slow.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return folder / "easy_slow.yaml"


GENERATED = {
    "xarm6": xarm_scenario,
    "ur5": ur5_scenario,
    "easy_slow": easy_slow_scenario,
    "kinova": kinova_scenario,
    "iiwa": iiwa_scenario,
    "tiago": tiago_scenario,
}


def scenario_path(case: str) -> Path:
    path = CASES[case][0]
    return path if path is not None else GENERATED[case]()


@cache
def rollout(case: str, controller: str) -> Rollout:
    _, overrides, _ = CASES[case]
    return simulate(load_scenario(scenario_path(case), overrides), controller)


@cache
def metrics(case: str, controller: str) -> dict:
    return compute_metrics(rollout(case, controller))


def perturbed_metrics(case: str, offset_rad: float = 0.0) -> dict[str, dict]:
    """Every controller of ``case`` simulated afresh with joint 1's initial position moved by
    ``offset_rad``; the guarded figures of each (for the spread study and the portability test)."""
    from tests.regression.test_tracking_regression import FIGURES

    _, overrides, controllers = CASES[case]
    path = scenario_path(case)
    config = load_scenario(path, overrides)
    if offset_rad:
        q0 = list(config.robot.initial_q_rad or [])
        if not q0:
            raise ValueError(f"{case}: the perturbation needs robot.initial_q_rad in the scenario")
        q0[0] += offset_rad
        config = load_scenario(path, [*overrides, f"robot.initial_q_rad={q0!r}"])
    return {
        c: {k: float(v) for k, v in compute_metrics(simulate(config, c)).items() if k in FIGURES}
        for c in controllers
        if c not in UNREFERENCED
    }
