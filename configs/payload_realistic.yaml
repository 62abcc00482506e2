# The payload scenario (configs/payload.yaml: paper Sec. IV-A, the same robot, parcel, path, gains and
# controllers) on a plant that behaves like a real digital loop rather than like the controllers' model.
# Nothing here is told to the controllers: they run as shipped and must stay off their limits (issue 27).
# Each plant setting models one thing a real drive does:
#   actuation_delay_steps: 1   the torque computed from the encoders at tick k acts from tick k + 1 (the
#                              computation and the fieldbus take a sample; a delay the robot knows goes to
#                              robot.loop_delay_steps instead, which the dynamic MPC then compensates)
#   torque_bandwidth_hz: 200   the motor's current loop: a first-order lag between demanded and applied torque
#   sensor_noise               white noise on the measured position (1e-5 rad, ~2 encoder counts of a 20-bit
#                              encoder) and on the velocity the drive derives from it (1e-3 rad/s)
#   friction_nm: 2             Coulomb friction in every joint (with stiction) that the model does not know
name: payload_realistic
description: the payload scenario on a realistic plant (one tick of unknown delay, a 200 Hz torque loop, noise, friction)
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
plant:
  actuation_delay_steps: 1
  torque_bandwidth_hz: 200
  sensor_noise: {q_rad: 1.0e-5, dq_rad_s: 1.0e-3}
  friction_nm: 2.0
  seed: 0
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
