# A robot nobody here described, loaded from the package it ships in: Franka Emika's Panda from
# example-robot-data (pip install example-robot-data; it is a test dependency, `pip install -e ".[dev]"`).
#   hmpc run configs/examples/panda.yaml
# What this file shows:
# - robot.urdf as package://: found in the share folder of packages installed with cmeel (also
#   ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and robot.package_dirs); its package:// meshes resolve the same way.
# - robot.locked_joints: the two fingers (prismatic, the second a mimic of the first) held 2 cm open
#   in plant and model, so the arm is the Panda's seven joints.
# - a redundant arm: one joint more than the 6-D pose task. By default (on any arm with more joints than
#   task rows) every controller adds a posture task in what the tasks leave free, towards robot.posture_rad
#   (default initial_q_rad): OSC (and the dynamic MPC's nominal) a joint PD of 100 1/s^2 / 20 1/s through
#   the null space (null_space_stiffness, null_space_damping), the IK (and the kinematic MPC's nominal) a
#   joint velocity 10 (posture - q) (null_space_gain); without it the null space drifts and never settles
#   where it started (without damping the joints drift on at ~0.1 rad/s once the hand is still). The MPCs
#   follow their nominal's null space through nominal_position_weight (1e-3; the dynamic MPC with 0 tracked
#   1.9 % worse than OSC here).
# - robot.joint_dynamics: urdf (default): the URDF's joint damping (0.003 N m s/rad) acts in PyBullet
#   and the controllers' model knows it.
name: panda
description: Franka Panda (example-robot-data), fingers locked, a 3.9 s pose path
robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  ee_frame: panda_hand
  locked_joints: {panda_finger_joint1: 0.02, panda_finger_joint2: 0.02}
  initial_q_rad: [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8]
  # torque and velocity limits: the URDF's (87 / 12 N m, 2.175 / 2.61 rad/s)
tasks:
  - {kind: position, kp: [100, 100, 100], kd: [20, 20, 20], mpc_weight: 10}
  - {kind: orientation, kp: [50, 50, 50], kd: [14, 14, 14], mpc_weight: 10}
joint_impedance:               # the dynamic MPC's joint-level feedback
  kp: [100, 100, 100, 100, 50, 50, 50]
  kd: [5, 5, 5, 5, 1, 1, 1]
simulation:
  dt_s: 1e-3
trajectory:
  start_dwell_s: 0.2
  waypoints:
    - {position_m: [0.4963, 0.15, 0.5616], rpy_rad: [-2.8401, -0.2999, 0.3853], duration_s: 1.5, dwell_s: 0.2}
    - {position_m: [0.2963, -0.1, 0.7616], rpy_rad: [-3.3401, 0.1001, -0.3147], duration_s: 1.5, dwell_s: 0.3}
controllers:
  osc: {}
  hierarchical_ik: {}
  kinematic_mpc: {horizon: 10, damping_weight: 1e-4, acceleration_weight: 1e-10}
  dynamic_mpc: {horizon: 40, damping_weight: 1e-4}   # defaults: stagewise, solver auto (riccati), Q_p 1e-3
