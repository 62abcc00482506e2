"""The MPCs' sections of a scenario file (``controllers.<name>`` with ``kind: kinematic_mpc`` or
``dynamic_mpc``), and the dynamic MPC's observer: part of the schema (``config``), which re-exports them."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from hmpc_cli.formulations import AUTO, FORMULATIONS, SOLVERS, STAGE_SOLVERS, takes
from hmpc_cli.schema_types import PerJoint, _Strict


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
        0.02, ge=0, le=1, description="per tick; 0: no disturbance estimate (much more and it rings: docs/measurements)"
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


# ``solver: auto`` picks by measurement (`hmpc bench configs/payload.yaml --horizon 1,5,10,20,40`,
# docs/measurements/2026-12-17-calibration.md): riccati with the stage-wise form at every horizon; for a
# form a file names, daqp, the dual active set method, where the QP is dense and small (the kinematic
# MPC's sparse form, the condensed dynamic MPC: several times faster than Clarabel there), Clarabel's
# sparse interior point where the structure is banded (the sparse dynamic MPC)
Solver = Literal[("auto", *SOLVERS)]  # the one table's (formulations.SOLVERS)
_SOLVER_HELP = (
    "QP solver; auto: riccati for the stage-wise form (auto's form at every horizon), daqp for the dense QPs "
    "(kinematic MPC's sparse form, condensed dynamic MPC), clarabel for the sparse dynamic MPC (the choice is "
    "written to the run's config.yaml); riccati: hmpc's stage-wise interior point (formulation: stagewise, "
    "which it implies)"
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
        "auto: stagewise with riccati at every horizon (with solver: auto; the fastest from N = 1 in hmpc bench)",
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
    # projected: the hierarchy carries into the plan (with full Jacobians the plan traded the orientation for
    # the position away from the singular pass: docs/measurements/2026-12-17-structure.md)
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
        "10-step one's, and towards rest it made the Panda track worse than its nominal OSC)",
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
        description="condensed: the paper's eq. (20)-(23), states eliminated (dense in the torques; daqp's "
        "fastest form, riccati's stage-wise one faster still); sparse: dynamics as stage-wise equalities "
        "(banded, time linear in N); stagewise: the same problem as per-stage matrices for solver: riccati "
        "(a Riccati recursion per iteration, time linear in N); auto: stagewise with riccati at every horizon "
        "(with solver: auto; the fastest from N = 1 in hmpc bench)",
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
