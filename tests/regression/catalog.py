"""Every fixed-base arm of the usual packages (issue 29): example-robot-data's and pybullet_data's, each
read in place, with what a scenario on it needs (its end-effector link, a pose, what to lock) and a small
Cartesian move (to the pose of q0 + a few tenths of a radian, 1.5 s). ``catalog_scenario(name)`` writes
the scenario; tests/regression/test_catalog.py and experiments/catalog.py read it."""

from __future__ import annotations

import tempfile
from functools import cache
from pathlib import Path

import yaml

ERD = "example-robot-data"
UR_Q0 = [0.3, -1.3, 1.6, -1.9, -1.57, 0.2]
# name -> (package, path in it, ee_frame, initial q, robot keys besides)
CATALOG: dict[str, tuple[str, str, str, list[float], dict]] = {
    "ur3": (ERD, "ur_description/urdf/ur3_robot.urdf", "tool0", UR_Q0, {}),
    "ur5": (ERD, "ur_description/urdf/ur5_robot.urdf", "tool0", UR_Q0, {}),
    "ur10": (ERD, "ur_description/urdf/ur10_robot.urdf", "tool0", UR_Q0, {}),
    "panda": (ERD, "panda_description/urdf/panda.urdf", "panda_hand", [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8],
              {"locked_joints": {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}}),
    "kinova_j2s6s200": (ERD, "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                        [4.80, 3.05, 1.36, 4.24, 1.45, 1.31], {}),
    "z1": (ERD, "z1_description/urdf/z1.urdf", "link06", [0.2, 1.2, -1.2, 0.3, 0.2, 0.2], {}),  # gripper: off the chain
    "iiwa": ("pybullet_data", "kuka_iiwa/model.urdf", "lbr_iiwa_link_7", [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0],
             {"velocity_limits_rad_s": [1.71, 1.71, 1.75, 2.27, 2.44, 3.14, 3.14],  # KUKA's data sheet (iiwa 7 R800)
              "torque_limits_nm": [176, 176, 110, 110, 110, 40, 40]}),
    # its URDF damps a wrist of 8e-5 kg m² by 1 N m s/rad: 12.5 × its inertia per tick, beyond what
    # explicit integration takes (the loader warns); the dynamic MPC's plan diverged on it
    "xarm6": ("pybullet_data", "xarm/xarm6_robot.urdf", "link6", [0.0, -0.3, -0.8, 0.0, 1.1, 0.0],
              {"joint_dynamics": "none"}),
    "baxter_right_arm": (ERD, "baxter_description/urdf/baxter.urdf", "right_gripper",
                         [0.3, 0.6, 0.0, 1.6, 0.0, 0.9, 0.0], {}),
    "tiago_arm": (ERD, "tiago_description/robots/tiago.urdf", "arm_7_link", [0.2, -1.34, -0.2, 1.94, -1.57, 1.0, 0.0],
                  {"locked_joints": {"torso_lift_joint": 0.15}}),
}  # fmt: skip
MOVE = [0.15, -0.1, 0.1, 0.15, -0.1, 0.15, 0.1]  # rad per joint, the first n of them


def urdf_path(package: str, relative: str) -> Path:
    if package == "pybullet_data":
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / relative
    from example_robot_data.robots_loader import getModelPath

    return Path(getModelPath(relative)).resolve() / relative


@cache
def catalog_scenario(name: str) -> Path:
    package, relative, ee_frame, q0, extra = CATALOG[name]
    n = len(q0)
    data = {
        "name": name,
        "robot": {"urdf": str(urdf_path(package, relative)), "ee_frame": ee_frame, "initial_q_rad": q0, **extra},
        "tasks": [
            {"kind": "position", "kp": [100, 100, 100], "kd": [20, 20, 20], "mpc_weight": 10},
            {"kind": "orientation", "kp": [50, 50, 50], "kd": [14, 14, 14], "mpc_weight": 10},
        ],
        "joint_impedance": {"kp": [100.0] * n, "kd": [3.0] * n},
        "simulation": {"dt_s": 0.001},
        "trajectory": {
            "start_dwell_s": 0.2,
            "waypoints": [{"q_rad": [q + d for q, d in zip(q0, MOVE)], "duration_s": 1.5, "dwell_s": 0.3}],
        },
        "controllers": {
            "osc": {},
            "hierarchical_ik": {},
            "kinematic_mpc": {"horizon": 10, "damping_weight": 1e-4, "acceleration_weight": 1e-10},
            "dynamic_mpc": {"horizon": 40, "damping_weight": 1e-4},
        },
    }
    folder = Path(tempfile.mkdtemp(prefix=f"hmpc-catalog-{name}-"))
    (folder / f"{name}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return folder / f"{name}.yaml"
