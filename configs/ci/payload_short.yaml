# CI-sized variant of configs/payload.yaml (4.85 s instead of 32 s): the rush cycle to the tilted
# pallet spot B, where OSC's demanded torques pass the limits. Same robot, payload, gains, limits.
name: payload_short
description: CI-sized payload scenario (the saturating cycle of configs/payload.yaml)
robot:
  model: rs007n
  ee_frame: link6
  tool_offset_m: [0.0, 0.0, 0.05]
  initial_q_rad: [0.0, 0.6, -1.2, 0.0, -1.3, 0.0]
  torque_limits_nm: [239, 239, 124.5, 32, 40.96, 25.6]
payload:
  mass_kg: 12.0
  com_offset_m: [0.0, 0.0, 0.15]
  size_m: [0.3, 0.3, 0.2]
  known_fraction: 1.0
tasks:
  - kind: position
    kp: [100, 100, 100]
    kd: [7, 13, 7]
    mpc_weight: 10
  - kind: orientation
    kp: [20, 20, 20]
    kd: [1.5, 1.5, 1.5]
    mpc_weight: 10
joint_impedance:
  kp: [100, 100, 100, 50, 50, 1]
  kd: [3, 5, 5, 0.2, 0.2, 0.1]
simulation:
  dt_s: 1e-3
trajectory:
  time_scaling: quintic   # the default, said here: no acceleration step at a waypoint (the paper: cubic)
  start_dwell_s: 0.2
  waypoints:
    - {position_m: [0.0, 0.55, 0.30], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 0.55, dwell_s: 0.1}
    - {position_m: [0.0, 0.55, 0.65], duration_s: 0.4}
    - {position_m: [0.45, -0.30, 0.65], rpy_rad: [3.141592653589793, 0.6, 1.5707963267948966], duration_s: 0.75}
    - {position_m: [0.45, -0.30, 0.30], duration_s: 0.4, dwell_s: 0.3}
    - {position_m: [0.45, -0.30, 0.65], duration_s: 0.4}
    - {position_m: [0.0, 0.55, 0.65], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 0.75, dwell_s: 1.0}
controllers:
  osc:
    svd_threshold: 1e-4
  qp_osc:                   # the one-step baseline (issue 34): OSC's tasks and strict hierarchy solved as QPs in q''
    svd_threshold: 1e-4     # under the torque limits (TSID-style), tick by tick: no horizon
  hierarchical_ik: {}          # the RS007N as a position-controlled robot (joint loop: computed torque)
  kinematic_mpc:
    horizon: 10
    damping_weight: 1e-4
    acceleration_weight: 1e-10  # Q_a on q'' in rad/s^2 (hmpc's; 1e-9 already dragged the 1 kg path: sum|e_ori| 0.84 vs 0.23 rad)
    acceleration_limits: false  # this path is built to saturate the torques of a 12 kg parcel: it asks J2 and J3
                                # for several times the RS007N's catalogue accelerations on most ticks (docs/
                                # measurements/2026-12-17-acceleration-limits.md); held to them, this 10 ms plan
                                # hands the position task to the wrist and the arm flails. The paper's QP has none.
  dynamic_mpc:
    horizon: 40
    damping_weight: 1e-4     # the paper's Q_d (on the normalised-time velocity); Q_e = 10 is each task's mpc_weight
    torque_weight: 0.0       # no Q_u
    keep_residual: true
