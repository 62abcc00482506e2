"""Scenario files: the schema (``hmpc_cli.scenario.load_scenario`` reads a file into it).

Every key carries its unit (``mass_kg``, ``dt_s``, ``torque_limits_nm``). Models are frozen and
forbid unknown keys; NaN and infinity are rejected everywhere. Errors come out as one line:
``configs/payload.yaml: payload.mass_kg: must be greater than or equal to 0 (got -1)``.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal, Union

from pydantic import Field, field_validator, model_validator

from hmpc_cli.formulations import QP_SOLVERS
from hmpc_cli.mpc_config import DynamicMpcConfig, KinematicMpcConfig, ObserverConfig  # noqa: F401 - re-exported
from hmpc_cli.schema_types import Gains3, NonNegList, PerJoint, PosList, Vec3, _Strict  # noqa: F401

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
# a tagged union of the kinds above: a new kind of task is its model and its line in TASK_MODELS
TaskConfig = Annotated[Union[tuple(TASK_MODELS.values())], Field(discriminator="kind")]  # noqa: UP007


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
    engine: Literal["pybullet", "mujoco"] = Field(
        "pybullet",
        description="the physics engine of the plant: pybullet (the paper's) or mujoco (the optional extra "
        "mujoco); both step the model's semi-implicit Euler, the joint limits hard stops in both",
    )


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


LEXICOGRAPHIC_SOLVERS = ("daqp", "quadprog")


class QpOscConfig(_Strict):
    """The one-step QP controller (``controllers.qp_osc``): OSC's tasks, hierarchy and null-space posture,
    solved each tick as QPs in the joint accelerations under the torque limits and one-step joint limits."""

    kind: Literal["qp_osc"] = "qp_osc"
    hierarchy: Literal["lexicographic", "weighted"] = Field(
        "lexicographic",
        description="lexicographic: one QP per task in priority order, each in what the tasks above leave free "
        "(their task accelerations kept as solved: strict priority under the limits); weighted: one QP, each "
        "task weighted weight_ratio times the one above",
    )
    weight_ratio: float = Field(
        1e-3, gt=0, le=1, description="hierarchy: weighted: each level's weight over the one above"
    )
    svd_threshold: float = Field(
        1e-4,
        gt=0,
        description="lexicographic: a task's singular directions (eigenvalues of J M⁻¹ Jᵀ) at or below are "
        "left to the tasks below, as OSC's truncated SVD does",
    )
    null_space_damping: float | None = Field(None, ge=0, description="as osc's (its default likewise)")
    null_space_stiffness: float | None = Field(None, ge=0, description="as osc's (its default likewise)")
    torque_limit_margin: float = Field(1.0, gt=0, le=1, description="the torques stay within this share of the limits")
    velocity_limit_margin: float = Field(
        0.95, gt=0, le=1, description="the next tick's joint velocity within this share"
    )
    limit_horizon_s: float | None = Field(
        None,
        gt=0,
        description="the joint limits as one-step bounds on q'' with this time constant: q'' at most what brings the "
        "velocity to its limit in h, and the velocity at most what brings the position to its limit in h (a joint "
        "slows as it nears a limit; h = dt: the next tick's velocity and position within them, which takes a "
        "joint's whole acceleration away in one tick where a bound arrives); default 10 ticks",
    )
    acceleration_limits: bool = Field(
        False,
        description="also hold q'' within the robot's acceleration limits (the catalogue's, where it has them; "
        "a torque-controlled arm's real limit is its torque's, as the dynamic MPC's)",
    )
    solver: Literal[("auto", *QP_SOLVERS)] = Field(
        "auto",
        validate_default=True,
        description="QP solver; auto: daqp (small and dense; written to config.yaml); lexicographic: daqp or "
        "quadprog (active-set: the lower levels' QPs have no interior), weighted: any",
    )
    solver_tolerance: float = Field(1e-9, gt=0, lt=1, description="Clarabel's gap/feasibility tolerance")
    solver_settings: dict[str, bool | int | float | str] = Field(
        default_factory=dict, description="the solver's own settings by name, as the MPCs' solver_settings"
    )

    @field_validator("solver")
    @classmethod
    def _auto(cls, solver: str) -> str:
        return "daqp" if solver == "auto" else solver

    @model_validator(mode="after")
    def _active_set_for_the_hierarchy(self) -> QpOscConfig:
        # a lower level's QP lies on the bounds the levels above bind (no interior): interior-point and
        # ADMM solvers stall or call it infeasible there (measured: Clarabel, piqp and OSQP fail 7-25 of
        # 30 binding ticks at level 2, daqp and quadprog none); the weighted form's one QP they all solve
        if self.hierarchy == "lexicographic" and self.solver not in LEXICOGRAPHIC_SOLVERS:
            raise ValueError(
                f"hierarchy: lexicographic needs an active-set solver ({', '.join(LEXICOGRAPHIC_SOLVERS)}): its "
                f"lower levels' QPs sit on the bounds the levels above bind, where {self.solver} stalls; or "
                "hierarchy: weighted"
            )
        return self


class CrocoddylMpcConfig(_Strict):
    """The nonlinear MPC peer on Crocoddyl (``controllers.crocoddyl_mpc``; the optional extra ``crocoddyl``):
    the tasks as costs over the horizon, the torque limits as Box-FDDP's control bounds."""

    kind: Literal["crocoddyl_mpc"] = "crocoddyl_mpc"
    horizon: int = Field(10, ge=1, le=1000, description="steps of dt planned ahead, as the MPCs'")
    iterations: int = Field(
        1,
        ge=1,
        le=1000,
        description="Box-FDDP iterations per tick from the shifted last plan; 1: a real-time iteration",
    )
    task_weight_scale: float = Field(
        1e4,
        gt=0,
        description="each task's cost weight is its mpc_weight times this (Crocoddyl's running costs are "
        "integrated over dt; the MPCs' Q_e is on the error alone)",
    )
    terminal_weight: float = Field(
        100.0, ge=0, description="the last stage's task costs, in running stages' worth (times dt)"
    )
    task_velocity_weight: float = Field(
        3e-3,
        ge=0,
        description="each task's velocity error (the task frame's against the reference's) weighted this share of "
        "its position error: task-space damping, 1/ω² for a bandwidth ω (3e-3: 18 rad/s); 0: none (a 1 ms-step "
        "horizon then rides its torque limits: docs/measurements/2026-12-22-baselines.md)",
    )
    velocity_weight: float = Field(1e-2, ge=0, description="on the joint velocity, every running stage")
    torque_weight: float = Field(
        1e-6, ge=0, description="on the torque's departure from gravity's, every running stage"
    )
    posture_weight: float | None = Field(
        None,
        ge=0,
        description="on q − robot.posture_rad (a redundant arm's null space); default: 1e-3 of the smallest task "
        "weight on an arm with more joints than task rows, else 0; none where a posture task is given",
    )
    torque_limit_margin: float = Field(
        1.0, gt=0, le=1, description="the plan's torques within this share of the limits"
    )
    stopping_tolerance: float = Field(1e-9, gt=0, description="Box-FDDP's th_stop, met before the iterations run out")
    initial_regularisation: float = Field(1e-9, gt=0, description="Box-FDDP's initial regularisation of each solve")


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


CONTROLLER_MODELS = {
    "osc": OscConfig,
    "hierarchical_ik": HierarchicalIkConfig,
    "kinematic_mpc": KinematicMpcConfig,
    "dynamic_mpc": DynamicMpcConfig,
    "qp_osc": QpOscConfig,
    "crocoddyl_mpc": CrocoddylMpcConfig,
}
ControllerConfig = Annotated[Union[tuple(CONTROLLER_MODELS.values())], Field(discriminator="kind")]  # noqa: UP007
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
