# Paper Sec. IV-B: the RS020N moves its flange from the pose of q = [0, 0, -pi/2, 0, -pi/2, pi/2]
# to the pose of q = [pi/2, 0, -pi/2, 0, pi/4, pi/2] in 4 s (cubic position, slerp orientation).
# The straight task-space path drives joint 5 through 0, the wrist singularity, where plain
# hierarchical IK with truncated SVD spikes the joint velocities past their limits.
name: singularity
description: RS020N through the wrist singularity q5 = 0 (paper Sec. IV-B, Fig. 5-6)
robot:
  model: rs020n
  ee_frame: link6
  initial_q_rad: [0.0, 0.0, -1.5707963267948966, 0.0, -1.5707963267948966, 1.5707963267948966]
  # The paper gives none (the real robot is position controlled): generous limits, about 1.5x the
  # largest torque the 4 s move needs.
  torque_limits_nm: [3000, 3000, 1500, 500, 500, 300]
tasks:
  - kind: position
    kp: [20, 20, 20]
    kd: [0, 0, 0]
    mpc_weight: 2000
  - kind: orientation
    kp: [20, 20, 20]
    kd: [0, 0, 0]
    mpc_weight: 2000
position_loop:
  natural_frequency_rad_s: 60
  damping_ratio: 1.0
  feedforward_acceleration: true
simulation:
  dt_s: 1e-3
trajectory:
  start_dwell_s: 0.5
  waypoints:
    - q_rad: [1.5707963267948966, 0.0, -1.5707963267948966, 0.0, 0.7853981633974483, 1.5707963267948966]
      duration_s: 4.0
      dwell_s: 0.5
controllers:
  hierarchical_ik:             # the nominal alone (paper: "plain hierarchical IK + truncated SVD")
    svd_threshold: 0.02
  kinematic_mpc:               # the paper's form: eq. (5) drops the nominal's residual
    horizon: 10
    damping_weight: 0.01       # paper: Q_d = 0.01 I (Q_e = 2000 I is each task's mpc_weight)
    acceleration_weight: 1e-6  # not given in the paper; with Q_a = 0 the truncated SVD's switches
                               # reach the joints as acceleration spikes (hmpc's choice, see README)
    solver: clarabel
    nominal: shifted           # shifted + re-anchored when it drifts from the plan (1 IK step per tick)
    reanchor_tolerance_rad: 0.05  # here better than the default 0.01 on every count (N = 10: sum|e_pos|
                               # 3.32 m against 4.60, max accel/limit 6.46 against 7.07, 56 rollouts, not 236)
    svd_threshold: 0.02
  kinematic_mpc_residual:      # the same, keeping the nominal's task residual in the linearisation
    kind: kinematic_mpc
    horizon: 10
    damping_weight: 0.01
    acceleration_weight: 1e-6
    keep_residual: true
    svd_threshold: 0.02
