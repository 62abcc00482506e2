"""Scenario files: the schema (``hmpc_cli.scenario.load_scenario`` reads a file into it).

Every key carries its unit (``mass_kg``, ``dt_s``, ``torque_limits_nm``). Models are frozen and
forbid unknown keys; NaN and infinity are rejected everywhere. Errors come out as one line:
``configs/payload.yaml: payload.mass_kg: must be greater than or equal to 0 (got -1)``.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from hmpc_cli.formulations import AUTO, FORMULATIONS, STAGE_SOLVERS, takes

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Gains3 = Annotated[list[Annotated[float, Field(ge=0)]], Field(min_length=3, max_length=3)]
NonNegList = list[Annotated[float, Field(ge=0)]]
PosList = list[Annotated[float, Field(gt=0)]]


class _Strict(BaseModel):
    """Strict types: a bool is not a number, "12" is not 12 and 10.0 is not a horizon (an int where a
    float is expected is fine)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


# a scenario's and a controller's name become folder and file names: no path separators, no leading
# dot (".", "..", hidden files), a length every file system takes
NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$"
_NAME = re.compile(NAME_PATTERN)
NAME_RULE = "letters, digits, '_', '.' and '-', at most 64, not starting with '.' or '-'"


class PositionLimits(_Strict):
    lower: list[float]
    upper: list[float]

    @model_validator(mode="after")
    def _ordered(self) -> PositionLimits:
        if len(self.lower) != len(self.upper):
            raise ValueError("lower and upper must have the same length")
        if any(lo >= hi for lo, hi in zip(self.lower, self.upper)):
            raise ValueError("every lower limit must be below its upper limit")
        return self


class RobotConfig(_Strict):
    """The robot: a built-in model or a URDF, its end-effector frame, limits and initial state."""

    model: Literal["rs007n", "rs020n"] | None = Field(None, description="built-in robot")
    urdf: str | None = Field(
        None, description="path to a URDF, relative to the scenario file, or package://pkg/path (see package_dirs)"
    )
    package_dirs: list[str] = Field(
        [],
        description="folders where package:// meshes are looked up (a package's own folder or one holding it), "
        "relative to the scenario file; ROS_PACKAGE_PATH and the URDF's parent folders are searched too",
    )
    ee_frame: str = Field("link6", description="link or frame of the end effector")
    tool_offset_m: Vec3 = Field([0.0, 0.0, 0.0], description="task point, in the ee_frame")
    joint_dynamics: Literal["urdf", "none"] = Field(
        "urdf",
        description="urdf: the URDF's joint damping (<dynamics damping>) acts in the plant and the controllers' "
        "model knows it; none: removed from both. Coulomb friction (<dynamics friction>) is simulated in neither",
    )
    locked_joints: dict[str, float] = Field(
        {},
        description="joints held fixed at the given position (rad or m) in plant and model, e.g. a gripper's "
        "fingers; mimic joints are locked too, at their parent's locked position (or 0) x multiplier + offset",
    )
    initial_q_rad: list[float] | None = None
    posture_rad: list[float] | None = Field(
        None,
        description="the rest posture a redundant arm's null space is drawn to (controllers' null_space_stiffness "
        "and null_space_gain); default initial_q_rad",
    )
    loop_delay_steps: int = Field(
        0,
        ge=0,
        le=100,
        description="the robot's own, known loop delay d (ticks): a command computed at tick k acts from tick "
        "k + d. The plant delays every command by it (plus plant.actuation_delay_steps, a delay nobody knows) and "
        "the dynamic MPC compensates it unless its delay_compensation_steps says otherwise",
    )
    torque_limits_nm: PosList | None = Field(None, description="default: the URDF's effort limits")
    velocity_limits_rad_s: PosList | None = Field(None, description="default: the URDF's limits")
    acceleration_limits_rad_s2: PosList | None = Field(None, description="default: built-in facts")
    position_limits_rad: PositionLimits | None = None

    @model_validator(mode="after")
    def _one_source(self) -> RobotConfig:
        if (self.model is None) == (self.urdf is None):
            raise ValueError("give exactly one of 'model' (rs007n, rs020n) and 'urdf' (a path)")
        return self


class PayloadConfig(_Strict):
    """A rigid body fixed to the end-effector link (gripper + parcel)."""

    mass_kg: float = Field(ge=0, le=10_000, description="at most 10 t")
    com_offset_m: Annotated[list[Annotated[float, Field(ge=-10, le=10)]], Field(min_length=3, max_length=3)] = Field(
        [0.0, 0.0, 0.0], description="centre of mass in the ee link frame (within 10 m of it)"
    )
    size_m: Annotated[list[Annotated[float, Field(ge=0, le=10)]], Field(min_length=3, max_length=3)] = Field(
        [0.0, 0.0, 0.0], description="a solid box's edges (at most 10 m)"
    )
    inertia_kg_m2: Annotated[NonNegList, Field(min_length=3, max_length=3)] | None = Field(
        None,
        description="principal inertia about the CoM; default: a solid box of size_m. A rigid body's: each at most "
        "the sum of the other two (PyBullet zeroes any other, so the plant and the model would disagree)",
    )
    known_fraction: float = Field(
        1.0, ge=0, le=1, description="share of the payload the controller's model includes: 1 full, 0 none"
    )

    @field_validator("inertia_kg_m2")
    @classmethod
    def _a_rigid_body(cls, value: list[float] | None) -> list[float] | None:
        if value is not None:
            total = sum(value)
            for axis, moment in zip("xyz", value):
                if moment > total - moment + 1e-12 * total:
                    raise ValueError(
                        f"the {axis} moment {moment:g} is more than the other two together ({total - moment:g}): "
                        "no rigid body has such an inertia (the triangle inequality)"
                    )
        return value


Gain = Annotated[float, Field(ge=0)]
Gains1 = Annotated[list[Gain], Field(min_length=1, max_length=1)]


class _TaskBase(_Strict):
    mpc_weight: float = Field(1.0, ge=0, description="Q_e of this task in the MPCs")


class PositionTaskConfig(_TaskBase):
    """The task point's position [m] on the reference path; kp [1/s²], kd [1/s] per axis x, y, z."""

    kind: Literal["position"]
    kp: Gains3
    kd: Gains3


class OrientationTaskConfig(_TaskBase):
    """The task frame's orientation on the reference (error log(R_d Rᵀ), rad); gains per axis."""

    kind: Literal["orientation"]
    kp: Gains3
    kd: Gains3


class HeightTaskConfig(_TaskBase):
    """The task point's height alone (world z, m) on the reference path's z: one row."""

    kind: Literal["height"]
    kp: Gains1
    kd: Gains1


class PostureTaskConfig(_TaskBase):
    """Every joint towards a posture at rest (joint space, rad): the lowest priority, last in the list.
    Gains per joint; where a posture task is given, the controllers add no null-space posture of their own."""

    kind: Literal["posture"]
    kp: NonNegList
    kd: NonNegList
    target_rad: list[float] | None = Field(None, description="default: robot.posture_rad, else the initial q")


TASK_MODELS = {
    "position": PositionTaskConfig,
    "orientation": OrientationTaskConfig,
    "height": HeightTaskConfig,
    "posture": PostureTaskConfig,
}
TASK_KINDS = tuple(TASK_MODELS)
TaskConfig = Annotated[
    PositionTaskConfig | OrientationTaskConfig | HeightTaskConfig | PostureTaskConfig, Field(discriminator="kind")
]


class JointImpedanceConfig(_Strict):
    kp: NonNegList
    kd: NonNegList


class PositionLoopConfig(_Strict):
    """Joint-position low-level loop for position-controlled robots: computed torque
    tau = M(q) (ddq_ref + kp (q_ref - q) + kd (dq_ref - dq)) + b(q, dq), with kp = w^2, kd = 2 zeta w."""

    natural_frequency_rad_s: float = Field(60.0, gt=0)
    damping_ratio: float = Field(1.0, gt=0)
    feedforward_acceleration: bool = Field(True, description="add the reference's acceleration")


MAX_STEPS = 1_000_000  # ticks per rollout: ~0.6 GB of time series in memory for a 6-joint arm
MAX_DURATION_S = 86_400.0


class SimulationConfig(_Strict):
    dt_s: float = Field(0.001, gt=0, le=0.1)
    duration_s: float | None = Field(
        None, gt=0, le=MAX_DURATION_S, description=f"default: the trajectory's duration (at most {MAX_STEPS} ticks)"
    )
    gravity_m_s2: float = Field(9.81, ge=0, le=100, description="downwards (at most 100 m/s², ~10 g)")


class WaypointConfig(_Strict):
    """A pose to reach: from joint angles (q_rad) or position/orientation; what is left out is kept."""

    q_rad: list[float] | None = None
    position_m: Vec3 | None = None
    rpy_rad: Vec3 | None = None
    duration_s: float = Field(gt=0, description="time of the move to this waypoint")
    dwell_s: float = Field(0.0, ge=0, description="rest at the waypoint after arriving")

    @model_validator(mode="after")
    def _one_form(self) -> WaypointConfig:
        if self.q_rad is not None and (self.position_m is not None or self.rpy_rad is not None):
            raise ValueError("give either q_rad or position_m/rpy_rad, not both")
        return self


class TrajectoryConfig(_Strict):
    """Rest-to-rest moves from the initial pose through the waypoints: a time scaling (time_scaling) of
    the position along a straight line and of the orientation's quaternion slerp along each move."""

    start_dwell_s: float = Field(0.0, ge=0)
    time_scaling: Literal["cubic", "quintic", "minimum_jerk", "septic"] = Field(
        "quintic",
        description="the profile s(t/T) of every move: quintic (the default: zero velocity and acceleration at both "
        "ends, so the reference a robot follows has no acceleration step; minimum_jerk is the same polynomial), "
        "cubic (the paper's 'cubic spline': zero velocity at both ends, an acceleration step at each, so every "
        "controller's torque steps there), septic (zero jerk too). The same durations ask 1.25 x (quintic) and "
        "1.46 x (septic) the cubic's peak speed",
    )
    waypoints: Annotated[list[WaypointConfig], Field(min_length=1)]


class OscConfig(_Strict):
    kind: Literal["osc"] = "osc"
    svd_threshold: float = Field(1e-4, gt=0, description="singular values below are truncated")
    null_space_damping: float | None = Field(
        None,
        ge=0,
        description="rate [1/s] of the joint-space deceleration k q̇ applied (through M) in the remaining null "
        "space, so a redundant arm's null space comes to rest; default: critically damped with "
        "null_space_stiffness (2 sqrt of it: 20) on an arm with more joints than task rows, else 10 (what a "
        "truncated singular direction leaves; no effect on a 6-joint arm with a full pose task otherwise)",
    )
    null_space_stiffness: float | None = Field(
        None,
        ge=0,
        description="stiffness [1/s²] of a posture task in the remaining null space: joint acceleration "
        "k (posture − q) applied (through M) with the damping above, towards robot.posture_rad; default 100 "
        "on an arm with more joints than task rows, else 0",
    )


class HierarchicalIkConfig(_Strict):
    kind: Literal["hierarchical_ik"] = "hierarchical_ik"
    svd_threshold: float = Field(0.02, gt=0, description="singular values below are truncated")
    integrate_reference: bool = Field(
        True, description="integrate the IK on its own joint reference (true) or on the measured q"
    )
    null_space_gain: float | None = Field(
        None,
        ge=0,
        description="gain [1/s] of a posture task in the remaining null space: joint velocity k (posture − q) "
        "towards robot.posture_rad; default 10 on an arm with more joints than task rows, else 0",
    )


PerJoint = Annotated[float, Field(ge=0)] | list[Annotated[float, Field(ge=0)]]


class SensorNoiseConfig(_Strict):
    """White noise on what the controllers measure (the plant's true state is recorded)."""

    q_rad: PerJoint = Field(0.0, description="standard deviation on the measured joint positions [rad]")
    dq_rad_s: PerJoint = Field(0.0, description="standard deviation on the measured joint velocities [rad/s]")
    encoder_resolution_rad: PerJoint = Field(
        0.0,
        description="the encoders' step: the measured joint position (noise included) is rounded to a multiple of it "
        "(0: continuous); the measured velocity is the drive's own estimate and keeps dq_rad_s alone [rad]",
    )


class PlantConfig(_Strict):
    """How the simulated robot differs from the controllers' model; everything off by default (the plant is
    then the model to 1e-15, as before). Applied in the simulation only: no controller knows of it."""

    actuation_delay_steps: int = Field(
        0,
        ge=0,
        le=1000,
        description="the command computed at tick k reaches the drive at tick k + d (torque-controlled: the torque; "
        "position-controlled: the position command, whose joint loop runs in the drive on fresh measurements); "
        "the first command stands in for the ticks before it",
    )
    torque_bandwidth_hz: float | None = Field(
        None, gt=0, description="first-order lag of the applied torque (the motor's current loop), -3 dB frequency"
    )
    damping_nm_s_rad: PerJoint = Field(0.0, description="viscous joint friction the model does not know [N.m.s/rad]")
    friction_nm: PerJoint = Field(
        0.0,
        description="Coulomb joint friction the model does not know [N.m]: at most this much against the motion, "
        "and as much as holds a joint at rest (stiction), solved with the simulator's step",
    )
    sensor_noise: SensorNoiseConfig = SensorNoiseConfig()
    seed: int = Field(0, ge=0, description="seed of the sensor noise (runs stay deterministic)")


class ObserverConfig(_Strict):
    """The dynamic MPC's state observer: each tick its model predicts the state from the last estimate
    under the torque that acted plus the estimated disturbance d, and the measurement corrects the
    prediction by these shares of the residual r = measured − predicted (per tick): q += position_gain
    r_q, q̇ += velocity_gain r_q̇ + position_to_velocity_gain r_q / dt, and d += disturbance_gain M (r_q̇ +
    r_q / dt) / dt (the joint torque the model does not explain: friction, an unknown payload share).
    A measurement that is the model's state leaves the estimate on it; the noise is filtered by the
    gains; d keeps the estimate unbiased where the model is not the plant (it is not fed forward)."""

    position_gain: float = Field(0.3, gt=0, le=1)
    velocity_gain: float = Field(0.1, ge=0, le=1)
    position_to_velocity_gain: float = Field(0.05, ge=0, le=1)
    disturbance_gain: float = Field(
        0.02, ge=0, le=1, description="per tick; 0: no disturbance estimate (measured: 0.1 is too much)"
    )


TaskJacobians = Literal["projected", "full"]


def _task_jacobians(default: str):
    return Field(
        default,
        description="the tasks' rows of the MPC's cost: the nominal's projected Jacobians J^(j|pre) (the paper: "
        "strict priority) or each task's own Jacobian (the true first-order error of every task; priority by weight)",
    )


class _MpcConfig(_Strict):
    """What both MPCs share: a QP solver and its settings, which must be ones the solver takes."""

    solver_settings: dict[str, bool | int | float | str] = Field(
        default_factory=dict,
        description="the solver's own settings by name, over the project's defaults (Clarabel: DefaultSettings "
        "attributes, e.g. iterative_refinement_enable: true; daqp: daqp.solve keywords and factorize / "
        "lazy_rows / warm_start; osqp: setup keywords; piqp: settings attributes, kkt_solver by name; "
        "quadprog: regularisation); each is tried on a small QP when the file is read",
    )

    @model_validator(mode="before")
    @classmethod
    def _resolve_auto(cls, data: Any) -> Any:
        """``formulation: auto`` and ``solver: auto`` (the defaults) become what they pick
        (``formulations.AUTO``, the one table), so the config shows (and the run's config.yaml
        records) the ones used; ``solver: riccati`` alone implies the stage-wise form."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        kind = cls.model_fields["kind"].default
        solver = data.get("solver", "auto")
        if data.get("formulation", "auto") == "auto":
            stage = solver in STAGE_SOLVERS or solver == "auto" and cls._long_horizon(data)
            data["formulation"] = "stagewise" if stage else AUTO[kind].dense
        if solver == "auto" and data["formulation"] in FORMULATIONS[kind]:
            data["solver"] = FORMULATIONS[kind][data["formulation"]].auto
        return data

    @classmethod
    def _long_horizon(cls, data: dict) -> bool:
        horizon = data.get("horizon", cls.model_fields["horizon"].default)
        stagewise_from = AUTO[cls.model_fields["kind"].default].stagewise_from
        return isinstance(horizon, int) and not isinstance(horizon, bool) and horizon >= stagewise_from

    @model_validator(mode="after")
    def _solver_fits_the_formulation(self) -> _MpcConfig:
        formulation = self.formulation  # every MPC config has one
        if not takes(self.kind, formulation, self.solver):
            if self.solver in STAGE_SOLVERS:
                raise ValueError(f"solver: riccati solves formulation: stagewise only (got formulation: {formulation})")
            raise ValueError(f"formulation: stagewise is solved by solver: riccati only (got solver: {self.solver})")
        return self


# ``solver: auto`` picks by measurement (`hmpc bench configs/payload.yaml --horizon 10`, docs/performance.md
# "Real-time performance"): daqp, the dual active set method, where the QP is dense and small (the
# kinematic MPC, the condensed dynamic MPC: 4-19x faster than Clarabel there); Clarabel's sparse
# interior point where the structure is banded (the sparse dynamic MPC, whose time grows linearly in N)
Solver = Literal["auto", "clarabel", "daqp", "quadprog", "osqp", "piqp", "riccati"]
_SOLVER_HELP = (
    "QP solver; auto: daqp for the dense QPs (kinematic MPC, condensed dynamic MPC), clarabel for the sparse "
    "dynamic MPC, riccati for the stage-wise one (the choice is written to the run's config.yaml); riccati: "
    "hmpc's stage-wise interior point (formulation: stagewise, which it implies)"
)


class KinematicMpcConfig(_MpcConfig):
    """Kinematic MPC (paper Sec. II) for position-controlled robots; task weights Q_e come from
    each task's ``mpc_weight``."""

    kind: Literal["kinematic_mpc"] = "kinematic_mpc"
    horizon: int = Field(10, ge=1, le=1000, description="steps of dt planned ahead (the paper's n_p)")
    damping_weight: PerJoint = Field(0.01, description="Q_d on the finite-difference joint velocity")
    normalized_time: bool = Field(
        True,
        description="read Q_d as the paper's, on the velocity in the horizon's normalised time (dq/dtau = sigma "
        "dq/dt, sigma = N dt), i.e. Q_d sigma^2 on dq/dt, as the dynamic MPC does; false: Q_d on dq/dt as given "
        "(it then outweighs Q_e on millimetre errors and drags every plan: docs/models.md)",
    )
    acceleration_weight: PerJoint = Field(0.0, description="Q_a on the finite-difference joint acceleration")
    terminal_bandwidth_rad_s: float = Field(
        10.0,
        ge=0,
        description="a terminal cost on the plan's last state (its position and velocity departures from the "
        "nominal's), the cost-to-go of re-converging at this bandwidth (the LQR value of a double integrator, "
        "in each task's own weight): what a plan shorter than the time to brake needs to brake for, once "
        "acceleration limits bind (without it a 10 ms plan accelerates into every overshoot); 0: none (the paper's)",
    )
    solver: Solver = Field("auto", description=_SOLVER_HELP)
    formulation: Literal["auto", "sparse", "stagewise"] = Field(
        "auto",
        description="sparse: the positions x_1..x_N as unknowns (block-banded P, velocity and acceleration rows); "
        "stagewise: state (q_k, q'_k-1), input dt q''_k (the finite-difference velocity's increment, so that velocity "
        "and acceleration limits are boxes) for solver: riccati; "
        "auto: stagewise from horizon 20 on (with solver: auto), else sparse",
    )
    nominal: Literal["shifted", "fresh"] = Field(
        "shifted",
        description="shifted: last step's nominal moved on by one step and extended (one IK step per tick); "
        "fresh: hierarchical IK rolled out from the measured state every tick (horizon + 1 IK steps)",
    )
    reanchor_tolerance_rad: float = Field(
        0.01,
        ge=0,
        description="shifted nominal: roll it out afresh from the plan's present state when its current "
        "joint position is further than this from it (max over joints); 0: every tick",
    )
    keep_residual: bool = Field(False, description="keep the nominal's task residual in the linearisation")
    anchor: Literal["measured", "command"] = Field(
        "command",
        description="the known present of each plan (q_i, q_i-1): the measured state, or the last command "
        "(the plan then runs open loop on its own reference and the joint loop absorbs tracking errors)",
    )
    # with a 1 kg parcel (nothing binds) projected tracks within 1.05x / 1.17x of the IK nominal; through the
    # singularity full lost the orientation away from the pass (8.6x the IK's, projected 2.4x)
    task_jacobians: TaskJacobians = _task_jacobians("projected")
    svd_threshold: float = Field(0.02, gt=0, description="truncated SVD of the nominal hierarchical IK")
    null_space_gain: float | None = Field(
        None, ge=0, description="the nominal hierarchical IK's null_space_gain [1/s] (its default likewise)"
    )
    nominal_position_weight: PerJoint | None = Field(
        None,
        description="Q_p on the plan's departure from the nominal's joint positions: where the tasks leave "
        "directions free (a redundant arm's null space) the plan follows its nominal's there; default 1e-3 on "
        "an arm with more joints than task rows, else 0",
    )
    velocity_limit_margin: float = Field(0.95, gt=0, le=1, description="plan within this share of the limits")
    acceleration_limits: bool = Field(
        True,
        description="bound the planned finite-difference joint acceleration by the robot's acceleration limits "
        "(times acceleration_limit_margin) on every stage; absent where the robot has none; false: the paper's "
        "QP (position and velocity limits only)",
    )
    acceleration_limit_margin: float = Field(
        0.95, gt=0, le=1, description="plan the acceleration within this share of the limits"
    )
    terminal_position_tolerance_rad: float = Field(0.01, gt=0, description="terminal box half-width (eps_q)")
    terminal_velocity_tolerance_rad_s: float = Field(0.05, gt=0, description="terminal box half-width (eps_v)")


class DynamicMpcConfig(_MpcConfig):
    """Dynamic MPC (paper Sec. III) for torque-controlled robots; task weights Q_e come from each
    task's ``mpc_weight``, the impedance gains from the scenario's ``joint_impedance``."""

    kind: Literal["dynamic_mpc"] = "dynamic_mpc"
    horizon: int = Field(
        40,
        ge=1,
        le=1000,
        description="steps of dt planned ahead (the paper's n_p; its experiments used 10, its laptop's real-time "
        "limit): 40 by default, as a plan whose correction is smoothed (correction_rate_weight) must see the "
        "correction through, and below ~20 steps it cannot both smooth it and stay stable (docs/measurements)",
    )
    damping_weight: PerJoint = Field(1e-4, description="Q_d on the joint velocity")
    damping_reference: Literal["rest", "nominal"] = Field(
        "nominal",
        description="what Q_d damps the plan's joint velocity towards: rest (the paper's q_dot^T Q_d q_dot) or the "
        "nominal's velocity ((q_dot - q_dot^)^T Q_d (q_dot - q_dot^): the plan's departure from its nominal is damped, "
        "the motion itself is not dragged; with Q_d read in normalised time a 40-step horizon's damping is 16 x a "
        "10-step one's, and towards rest it made the Panda track 0.65 % worse than its nominal OSC)",
    )
    nominal_position_weight: PerJoint = Field(
        1e-3,
        description="Q_p on the joint-position deviation q_s - q^_s from the nominal, per rad^2 (the task "
        "weights are per m^2 and rad^2 of task error): it holds the plan's null space to the nominal's, which "
        "the nominal OSC damps; without it a redundant arm's plan drifts from its nominal where no task sees it. "
        "0: none",
    )
    normalized_time: bool = Field(
        True,
        description="read Q_d as the paper's, on the velocity in the horizon's normalised time (eq. 14: "
        "dq/dtau = sigma dq/dt, sigma = N dt), i.e. Q_d sigma^2 on dq/dt; false: Q_d on dq/dt as given",
    )
    torque_weight: PerJoint = Field(0.0, description="Q_u on the torque (0: the paper's 'without Q_u')")
    torque_rate_weight: PerJoint = Field(
        1e-9,
        description="weight on the torque rate u_k - u_k-1 in N.m per tick (u_-1: the torque applied at the last "
        "tick): no bang-bang switching under saturation; 0: none. Much more and a short horizon cannot follow "
        "a fast motion (docs/measured.md)",
    )
    correction_rate_weight: PerJoint = Field(
        2.5e-10,
        description="weight on the rate of the plan's correction of the nominal torque, (u_k - u^_k) - (u_k-1 - "
        "u^_k-1), in N.m per tick (u_-1: the torque sent at the last tick, u^_-1 the nominal's torque then): the "
        "plan may depart from the nominal OSC torque by any amount, but not change that departure from one "
        "tick to the next, so measurement noise and a loop delay do not ring in the torque, and the nominal's "
        "own torque changes pass unhindered. Read, as Q_d, in the horizon's normalised time (normalized_time: "
        "x N^2 per tick: 4e-7 at N = 40); 0: none (a feedback MPC of near-deadbeat gain, which a one-tick delay "
        "or a quantised encoder sets ringing between the torque limits)",
    )
    nominal_torque_weight: PerJoint = Field(
        1e-9,
        description="weight on the deviation u_k - u^_k from the nominal OSC torque, in N.m (a 10 N.m deviation "
        "costs what a 0.1 mm error does at Q_e = 10): smaller torque swings under saturation; 0: none",
    )
    # projected: with a 1 kg parcel Σ|e_ori| 6.6 rad against OSC's 5.4 (the plan's corrections of the position
    # task move the orientation, which projected rows do not see); full: 0.002
    task_jacobians: TaskJacobians = _task_jacobians("full")
    discretization: Literal["semi_implicit", "explicit"] = Field(
        "semi_implicit",
        description="Euler step of the model and its linearisation: semi_implicit (q_k+1 = q_k + dt dq_k+1, as the "
        "simulator integrates: the torque reaches the position in the same step) or explicit (the paper's eq. 19)",
    )
    solver: Solver = Field("auto", description=_SOLVER_HELP)
    solver_tolerance: float = Field(
        1e-8, gt=0, lt=1, description="Clarabel's gap/feasibility tolerance (its default; the kinematic MPC uses 1e-9)"
    )
    formulation: Literal["auto", "sparse", "condensed", "stagewise"] = Field(
        "auto",
        description="condensed: the paper's eq. (20)-(23), states eliminated (dense in the torques; with daqp "
        "the fastest up to N = 20-30); sparse: dynamics as stage-wise equalities (banded, time linear in N); "
        "stagewise: the same problem as per-stage matrices for solver: riccati (a Riccati recursion per "
        "iteration, time linear in N); auto: stagewise from horizon 20 on (with solver: auto), else condensed",
    )
    nominal: Literal["shifted", "fresh"] = "shifted"
    reanchor_tolerance_rad: float = Field(
        0.01,
        ge=0,
        description="re-roll the shifted nominal past this drift (max over joints): a far nominal is a poor "
        "linearisation (the choice of 0.01 and its evidence: docs/models.md)",
    )
    anchor: Literal["command", "measured"] = Field(
        "measured",
        description="the plan's present state: the measured state (feedback MPC at every tick; the impedance "
        "term is then zero) or the last plan's next state (the impedance loop tracks the plan; a command "
        "anchor further than anchor_tolerance_rad from the measured q falls back to the measured state)",
    )
    anchor_tolerance_rad: float = Field(0.001, gt=0)
    delay_compensation_steps: int | None = Field(
        None,
        ge=0,
        le=100,
        description="the actuation delay d (ticks) the controller allows for: it plans from the state its model "
        "predicts d ticks ahead under the torques it has sent and the robot has not yet received, for the tick "
        "its torque will act at. Default: robot.loop_delay_steps (the known delay; plant.actuation_delay_steps "
        "is the plant's own, unknown to the controller)",
    )
    observer: ObserverConfig | None = Field(
        None,
        description="plan from a model-based estimate of the state instead of the raw measurement (``{}``: the "
        "default gains): the measured velocity's noise then stays out of the torque; none: the measurement",
    )
    keep_residual: bool = Field(False, description="keep the nominal's task residual in the linearisation")
    svd_threshold: float = Field(1e-4, gt=0, description="truncated inverse of the nominal OSC")
    null_space_damping: float | None = Field(
        None,
        ge=0,
        description="the nominal OSC's null_space_damping [1/s] (its default likewise): with "
        "nominal_position_weight the plan follows the nominal's null space, so this brings a redundant arm's "
        "null space to rest; no effect on a 6-joint arm with a full pose task",
    )
    null_space_stiffness: float | None = Field(
        None, ge=0, description="the nominal OSC's null_space_stiffness [1/s²] (its default likewise)"
    )
    torque_limit_margin: float = Field(
        0.98,
        gt=0,
        le=1,
        description="the plan's torques stay within this share of the limits (a drive at its current limit has "
        "nothing left for what the model does not know); the impedance feedback is added on top and the sum "
        "clipped at the limits; 1: the plan may ride the limits",
    )
    velocity_limit_margin: float = Field(0.95, gt=0, le=1)
    terminal_position_tolerance_rad: float = Field(0.01, gt=0)
    terminal_velocity_tolerance_rad_s: float = Field(0.05, gt=0)


ControllerConfig = Annotated[
    OscConfig | HierarchicalIkConfig | KinematicMpcConfig | DynamicMpcConfig, Field(discriminator="kind")
]
CONTROLLER_MODELS = {
    "osc": OscConfig,
    "hierarchical_ik": HierarchicalIkConfig,
    "kinematic_mpc": KinematicMpcConfig,
    "dynamic_mpc": DynamicMpcConfig,
}
CONTROLLER_KINDS = tuple(CONTROLLER_MODELS)


class ScenarioConfig(_Strict):
    name: str = Field(pattern=NAME_PATTERN, description=f"folder name of its results ({NAME_RULE})")
    description: str = ""
    robot: RobotConfig
    payload: PayloadConfig | None = None
    tasks: Annotated[list[TaskConfig], Field(min_length=1)]
    joint_impedance: JointImpedanceConfig | None = None
    position_loop: PositionLoopConfig = PositionLoopConfig()
    simulation: SimulationConfig = SimulationConfig()
    plant: PlantConfig = PlantConfig()
    trajectory: TrajectoryConfig
    controllers: Annotated[dict[str, ControllerConfig], Field(min_length=1)]

    @field_validator("controllers")
    @classmethod
    def _file_safe_names(cls, controllers: dict[str, Any]) -> dict[str, Any]:
        for name in controllers:
            if not _NAME.fullmatch(name):
                shown = name if len(name) <= 40 else name[:40] + "..."
                raise ValueError(f"controller name {shown!r} cannot be a file name ({NAME_RULE})")
        return controllers

    @field_validator("tasks")
    @classmethod
    def _distinct_tasks(cls, tasks: list[TaskConfig]) -> list[TaskConfig]:
        kinds = [t.kind for t in tasks]
        if len(set(kinds)) != len(kinds):  # every task is on the one task frame: twice the same is one task
            raise ValueError(f"each task kind may appear once, got {kinds}")
        if "posture" in kinds[:-1]:  # full rank in joint space: a task after it would get no freedom
            raise ValueError(f"the posture task is the lowest priority: it must come last, got {kinds}")
        if "height" in kinds and "position" in kinds:
            raise ValueError("a height task and a position task drive the same row (z); give one of them")
        return tasks


def resolve_delays(config: ScenarioConfig) -> ScenarioConfig:
    """The scenario with every dynamic MPC's ``delay_compensation_steps`` left open set to the robot's
    known loop delay (``robot.loop_delay_steps``)."""
    known = config.robot.loop_delay_steps
    controllers = {
        name: c.model_copy(update={"delay_compensation_steps": known})
        if isinstance(c, DynamicMpcConfig) and c.delay_compensation_steps is None
        else c
        for name, c in config.controllers.items()
    }
    return config.model_copy(update={"controllers": controllers})


def to_plain(config: ScenarioConfig) -> dict:
    """The resolved configuration as plain data (for writing next to the results)."""
    return config.model_dump(mode="json")
