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
  time_scaling: cubic     # the paper's (hmpc's default is quintic): Fig. 5-6's path
  start_dwell_s: 0.5
  waypoints:
    - q_rad: [1.5707963267948966, 0.0, -1.5707963267948966, 0.0, 0.7853981633974483, 1.5707963267948966]
      duration_s: 4.0
      dwell_s: 0.5
controllers:
  hierarchical_ik:             # the nominal alone (paper: "plain hierarchical IK + truncated SVD")
    svd_threshold: 0.02
  kinematic_mpc:               # the paper's form: eq. (5) drops the nominal's residual (keep_residual: true
                               # made the pass jerky here: max accel 183x the limit, and velocity faults)
    horizon: 10
    damping_weight: 0.01       # paper: Q_d = 0.01 I on the normalised-time velocity (Q_e = 2000 I is each
                               # task's mpc_weight); read on rad/s it drags the whole path (sum|e_pos| 3.3 m)
    acceleration_weight: 1e-6  # not given in the paper; with Q_a = 0 the truncated SVD's switches
                               # reach the joints as acceleration spikes (hmpc's choice, see docs/models.md)
    solver: auto               # riccati (the stage-wise form, auto's at every horizon since 2026-12-17); with the
                               # acceleration limits' rows and the terminal cost Clarabel ends 7 % of these ticks
                               # AlmostSolved (a failed step) at 1.9 ms a tick
    nominal: shifted           # shifted + re-anchored when it drifts from the plan (1 IK step per tick)
    reanchor_tolerance_rad: 0.05  # the default 0.01 tracks about as well here (1.6x the IK away from the pass
                               # instead of 1.7x) but its accelerations buzz on 0.9 % of ticks (0.04 % with 0.05)
    svd_threshold: 0.13        # the MPC's own nominal truncates the wrist's singular direction for |q5| below ~0.13
                               # (inside +-0.21 s of the crossing, so away from the pass it is the IK's law): it then
                               # stops winding joints 4 and 6 up before the flip, and the MPC passes with half the
                               # orientation error (sum 14.6 rad, not 29) and 1.7x the IK's away from the pass, not
                               # 2.4x. 0.085-0.15 all give 1.6-1.9x; 0.2 (truncating for +-0.3 s) 5x; 0.02 2.4x
