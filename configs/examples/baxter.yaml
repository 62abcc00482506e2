# An arm inside a bigger robot: Rethink's Baxter (example-robot-data), its right arm.
#   hmpc run configs/examples/baxter.yaml
# What this file shows:
# - robot.ee_frame picks the arm: the chain of joints from the URDF's root to that link (right_s0 ..
#   right_w2, 7 joints). Every moving joint off it (the head, the left arm, the grippers' fingers: 10) is
#   locked at 0, or at its value in robot.locked_joints, with one warning that counts them (the two
#   fingers that mimic others follow theirs).
# - a redundant arm (7 joints for the 6-D pose task): every controller adds its posture task in the null
#   space, towards robot.posture_rad (default initial_q_rad), so the elbow does not drift.
# - the URDF's effort limits (50 N m at the shoulder and elbow, 15 at the wrist): the real arm's shoulder
#   spring is not in the URDF, so the pose is one where gravity needs at most 35 % of them (held
#   horizontally, s1 needs 100 %).
name: baxter
description: Rethink Baxter's right arm (example-robot-data), the rest of the robot locked, a 3.6 s pose path
robot:
  urdf: package://example-robot-data/robots/baxter_description/urdf/baxter.urdf
  ee_frame: right_gripper
  initial_q_rad: [0.3, 0.6, 0.0, 1.6, 0.0, 0.9, 0.0]
  # torque and velocity limits: the URDF's (50 / 15 N m, 1.5 / 4 rad/s)
tasks:
  - {kind: position, kp: [100, 100, 100], kd: [20, 20, 20], mpc_weight: 10}
  - {kind: orientation, kp: [50, 50, 50], kd: [14, 14, 14], mpc_weight: 10}
joint_impedance:               # the dynamic MPC's joint-level feedback
  kp: [100, 100, 100, 100, 30, 30, 30]
  kd: [5, 5, 5, 5, 1, 1, 1]
simulation:
  dt_s: 1e-3
trajectory:
  start_dwell_s: 0.2
  waypoints:                   # poses by forward kinematics of these joint positions
    - {q_rad: [0.45, 0.5, 0.1, 1.75, -0.1, 1.05, 0.1], duration_s: 1.5, dwell_s: 0.2}
    - {q_rad: [0.15, 0.7, -0.1, 1.45, 0.1, 0.75, -0.1], duration_s: 1.4, dwell_s: 0.3}
controllers:
  osc: {}
  hierarchical_ik: {}
  kinematic_mpc: {horizon: 10, damping_weight: 1e-4, acceleration_weight: 1e-10}
  dynamic_mpc: {horizon: 40, damping_weight: 1e-4}
