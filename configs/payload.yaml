# Paper Sec. IV-A: an RS007N handling a 12 kg parcel (rated payload: 7 kg) on a suction gripper,
# under the paper's torque limits, gains and MPC weights. The paper's own trajectory is not
# published; this ~32 s parcel-handling sequence (conveyor -> three pallet spots -> back) is fast
# enough that OSC's demanded torques pass the limits: the actuators clip and the lower-priority
# orientation task suffers first. The parcel stays on the gripper for the whole run (the return
# moves carry it too; the plant's payload does not change mid-run).
name: payload
description: RS007N carrying a 12 kg parcel under torque limits (paper Sec. IV-A, Fig. 2-4)
robot:
  model: rs007n
  ee_frame: link6
  tool_offset_m: [0.0, 0.0, 0.05]      # suction cup face, 5 cm along the flange axis
  initial_q_rad: [0.0, 0.6, -1.2, 0.0, -1.3, 0.0]
  torque_limits_nm: [239, 239, 124.5, 32, 40.96, 25.6]
payload:
  mass_kg: 12.0
  com_offset_m: [0.0, 0.0, 0.15]       # gripper 5 cm + half the parcel's height
  size_m: [0.3, 0.3, 0.2]              # solid-box inertia
  known_fraction: 1.0                  # the controller's model knows the parcel
tasks:                                 # priority order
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
  start_dwell_s: 0.5
  waypoints:
    # cycle 1: conveyor -> pallet spot A (turned 90 deg about the vertical)
    - {position_m: [0.0, 0.55, 0.30], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 0.9, dwell_s: 0.3}
    - {position_m: [0.0, 0.55, 0.60], duration_s: 0.65}
    - {position_m: [0.55, 0.05, 0.60], rpy_rad: [3.141592653589793, 0.0, 1.5707963267948966], duration_s: 1.3}
    - {position_m: [0.55, 0.05, 0.30], duration_s: 0.65, dwell_s: 0.3}
    - {position_m: [0.55, 0.05, 0.60], duration_s: 0.55}
    - {position_m: [0.0, 0.55, 0.60], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 1.1}
    - {position_m: [0.0, 0.55, 0.30], duration_s: 0.55, dwell_s: 0.3}
    # cycle 2: conveyor -> spot B, tilted 0.4 rad to slide the parcel against a wall
    - {position_m: [0.0, 0.55, 0.60], duration_s: 0.55}
    - {position_m: [0.45, -0.30, 0.65], rpy_rad: [3.141592653589793, 0.4, 1.5707963267948966], duration_s: 1.2}
    - {position_m: [0.45, -0.30, 0.35], duration_s: 0.55, dwell_s: 0.3}
    - {position_m: [0.45, -0.30, 0.65], duration_s: 0.55}
    - {position_m: [0.0, 0.55, 0.60], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 1.1}
    - {position_m: [0.0, 0.55, 0.30], duration_s: 0.55, dwell_s: 0.3}
    # cycle 3: conveyor -> spot C on the other side
    - {position_m: [0.0, 0.55, 0.60], duration_s: 0.55}
    - {position_m: [-0.55, 0.15, 0.60], rpy_rad: [3.141592653589793, 0.0, -1.5707963267948966], duration_s: 1.1}
    - {position_m: [-0.55, 0.15, 0.30], duration_s: 0.55, dwell_s: 0.3}
    - {position_m: [-0.55, 0.15, 0.60], duration_s: 0.55}
    - {position_m: [0.0, 0.55, 0.60], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 1}
    - {position_m: [0.0, 0.55, 0.30], duration_s: 0.55, dwell_s: 0.3}
    # cycle 4: the rush order - spot A again, faster
    - {position_m: [0.0, 0.55, 0.65], duration_s: 0.45}
    - {position_m: [0.55, 0.05, 0.65], rpy_rad: [3.141592653589793, 0.0, 1.5707963267948966], duration_s: 0.8}
    - {position_m: [0.55, 0.05, 0.30], duration_s: 0.45, dwell_s: 0.3}
    - {position_m: [0.55, 0.05, 0.65], duration_s: 0.45}
    - {position_m: [0.0, 0.55, 0.65], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 0.8}
    - {position_m: [0.0, 0.55, 0.30], duration_s: 0.45, dwell_s: 0.3}
    # cycle 5: spot B, tilted further (0.6 rad), fastest: the wrist and elbow hit their limits
    - {position_m: [0.0, 0.55, 0.65], duration_s: 0.4}
    - {position_m: [0.45, -0.30, 0.65], rpy_rad: [3.141592653589793, 0.6, 1.5707963267948966], duration_s: 0.75}
    - {position_m: [0.45, -0.30, 0.30], duration_s: 0.4, dwell_s: 0.3}
    - {position_m: [0.45, -0.30, 0.65], duration_s: 0.4}
    - {position_m: [0.0, 0.55, 0.65], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 0.75}
    - {position_m: [0.0, 0.55, 0.30], duration_s: 0.45, dwell_s: 0.3}
    # cycle 6: spot C, fast, and back to the conveyor's waiting pose
    - {position_m: [0.0, 0.55, 0.65], duration_s: 0.45}
    - {position_m: [-0.55, 0.15, 0.65], rpy_rad: [3.141592653589793, 0.0, -1.5707963267948966], duration_s: 0.8}
    - {position_m: [-0.55, 0.15, 0.30], duration_s: 0.45, dwell_s: 0.3}
    - {position_m: [-0.55, 0.15, 0.65], duration_s: 0.45}
    - {position_m: [0.0, 0.55, 0.60], rpy_rad: [3.141592653589793, 0.0, 0.0], duration_s: 0.9, dwell_s: 4.0}
controllers:
  osc:
    svd_threshold: 1e-4
  qp_osc:                   # the one-step baseline (issue 34): OSC's tasks and strict hierarchy solved as QPs in q''
    svd_threshold: 1e-4     # under the torque limits (TSID-style), tick by tick: no horizon
  dynamic_mpc:              # paper Sec. III with the paper's weights: Q_e = 10 (mpc_weight), Q_d = 1e-4
    horizon: 40             # (on the normalised-time velocity), no Q_u; impedance gains: joint_impedance.
                            # 40 steps, where the paper's laptop managed 10: the default, see below
    damping_weight: 1e-4
    torque_weight: 0.0
    keep_residual: true     # hmpc's improvement over eq. (5); false: the paper's form
    # and, by default, where hmpc departs from the paper by measurement (docs/models.md): the model's
    # Euler step semi-implicit as the plant's (discretization), each task's own Jacobian in the cost
    # (task_jacobians: full), small weights on the torque rate and on the deviation from the OSC torque
    # (torque_rate_weight, nominal_torque_weight: 1e-9), a weight on the rate of the plan's correction of
    # the OSC torque (correction_rate_weight: a real loop's one-tick delay and its encoders do not set
    # the torque ringing between its limits; it needs the 40-step horizon) and 2 % of each torque limit
    # kept in reserve (torque_limit_margin: 0.98); Q_d damps the plan's departure from the nominal's
    # velocity, not the motion (damping_reference: nominal). The paper's own: discretization=explicit
    # task_jacobians=projected torque_rate_weight=0 nominal_torque_weight=0 correction_rate_weight=0
    # torque_limit_margin=1 horizon=10 damping_reference=rest (its torque rings at 500 Hz, and
    # limit-cycles on a real loop)
  kinematic_mpc:            # the RS007N as a position-controlled robot (joint loop: computed torque);
    horizon: 10             # it knows nothing of torques, so under the payload its joint loop saturates
    damping_weight: 1e-4    # the paper's Q_d of this scenario
    acceleration_weight: 1e-10  # Q_a on q'' in rad/s^2 (hmpc's; 1e-9 already dragged the 1 kg path: sum|e_ori| 0.84 vs 0.23 rad)
    acceleration_limits: false  # this path is built to saturate the torques of a 12 kg parcel: it asks J2 and J3
                                # for several times the RS007N's catalogue accelerations on most ticks (docs/
                                # measurements/2026-12-17-acceleration-limits.md); held to them, this 10 ms plan
                                # hands the position task to the wrist and the arm flails. The paper's QP has none.
