"""One rollout: a controller closing the loop on the simulated robot, at every tick.

Setup (models, simulator, reference, controller, buffers) happens once; the hot loop reads the
state, asks the controller for a command (timed), turns a position command into torque with the
joint-position loop, lets the simulator saturate and apply it, and records into preallocated
arrays. A rollout whose state stops being finite (or leaves any plausible range) is stopped there
and marked diverged; its metrics say when.
"""

from __future__ import annotations

import gc
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hmpc_cli.config import ScenarioConfig
from hmpc_cli.controllers import RobotState, build_controller
from hmpc_cli.controllers.base import Controller
from hmpc_cli.controllers.lowlevel import JointPositionLoop, to_torque
from hmpc_cli.errors import ModelError
from hmpc_cli.plant import Plant
from hmpc_cli.robots.model import RobotModel
from hmpc_cli.robots.robot import RobotSetup, build_robot_setup
from hmpc_cli.rollout import Rollout
from hmpc_cli.scenario import simulated_steps
from hmpc_cli.tasks import orientation_error
from hmpc_cli.trajectories import PosePath, Reference, rpy_to_matrix

log = logging.getLogger("hmpc")

DIVERGED_VELOCITY_RAD_S = 1e3


def _plausible(q: np.ndarray, dq: np.ndarray) -> bool:
    """Whether the state is finite and every joint slower than ``DIVERGED_VELOCITY_RAD_S`` (one BLAS dot
    product and a Python max: ~2 µs a tick, numpy's isfinite / abs / all ~9; a position past 1e154 rad
    counts as non-finite)."""
    return math.isfinite(q.dot(q) + dq.dot(dq)) and max(map(abs, dq.tolist())) < DIVERGED_VELOCITY_RAD_S


def check_reach(config: ScenarioConfig, model: RobotModel, limits) -> None:
    """Refuse a Cartesian waypoint farther from the arm's first joint than its links are long (the arm
    could not get there in any pose), naming the waypoint's key."""
    origin, reach = model.reach(limits.upper_rad, limits.lower_rad)
    for i, wp in enumerate(config.trajectory.waypoints):
        if wp.position_m is None:
            continue
        distance = float(np.linalg.norm(np.array(wp.position_m) - origin))
        if distance > reach * (1 + 1e-9):
            raise ModelError(
                f"trajectory.waypoints.{i}.position_m: {list(wp.position_m)} is {distance:.3g} m from the arm's first "
                f"joint at {np.round(origin, 3).tolist()}, beyond its reach of {reach:.3g} m (its links' lengths)"
            )


UNREACHED_M = 0.01  # a waypoint the IK search ends farther from than this is warned of


def warn_unreachable(config: ScenarioConfig, model: RobotModel, setup: RobotSetup) -> None:
    """Warn of each Cartesian waypoint whose pose a joint-limited damped least-squares search from the
    previous one (the initial pose first) does not reach within ``UNREACHED_M``: within the arm's links'
    length (``check_reach``) but perhaps outside its workspace or its joint limits (a warning, not a
    refusal: the search is local, and a waypoint is the controllers' to try)."""
    q = np.array(setup.initial_q, float)
    lower, upper = setup.limits.lower_rad, setup.limits.upper_rad
    model.update_kinematics(q)
    p_target, R_target = model.position.copy(), model.rotation.copy()
    for i, wp in enumerate(config.trajectory.waypoints):
        if wp.q_rad is not None:
            q = np.clip(np.array(wp.q_rad, float), lower, upper)
            model.update_kinematics(q)
            p_target, R_target = model.position.copy(), model.rotation.copy()
            continue
        p_target = np.array(wp.position_m) if wp.position_m is not None else p_target
        R_target = rpy_to_matrix(wp.rpy_rad) if wp.rpy_rad is not None else R_target
        start = q.copy()  # a search that fails leaves the next one where the last one succeeded
        for _ in range(300):
            model.update_kinematics(q)
            error = np.concatenate([p_target - model.position, 0.3 * orientation_error(R_target, model.rotation)])
            if np.linalg.norm(error[:3]) < 1e-4 and np.linalg.norm(error[3:]) < 1e-4:
                break
            J = model.J * np.array([1, 1, 1, 0.3, 0.3, 0.3])[:, None]
            step = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), error)
            q = np.clip(q + np.clip(step, -0.2, 0.2), lower, upper)
        gap = float(np.linalg.norm(p_target - model.position))
        if gap > UNREACHED_M:
            q = start
            log.warning(
                "trajectory.waypoints.%d: the IK gets no closer than %.3g m to its position %s (outside the arm's "
                "workspace or its joint limits?)",
                i,
                gap,
                np.round(p_target, 4).tolist(),
            )


def build_path(config: ScenarioConfig, model: RobotModel, q0: np.ndarray) -> PosePath:
    p, R = model.pose(q0)
    p0, R0 = p, R
    targets = []
    for wp in config.trajectory.waypoints:
        if wp.q_rad is not None:
            p, R = model.pose(np.array(wp.q_rad))
        else:
            p = np.array(wp.position_m) if wp.position_m is not None else p
            R = rpy_to_matrix(wp.rpy_rad) if wp.rpy_rad is not None else R
        targets.append((p, R, wp.duration_s, wp.dwell_s))
    return PosePath.from_poses(p0, R0, targets, config.trajectory.start_dwell_s, config.trajectory.time_scaling)


def build_reference(
    config: ScenarioConfig, setup: RobotSetup, names: list[str] | None = None, model: RobotModel | None = None
) -> tuple[Reference, int, int]:
    """The reference sampled on the simulation grid, the number of ticks K to simulate, and the
    tick at which the trajectory ends (its last waypoint and dwell). The reference is sampled far
    enough past K for the horizon of any of the controllers ``names`` (default: all of the
    scenario's; it holds its final pose there), so a controller's run depends on its own section
    of the scenario alone (a sweep reuses a run its point does not change). ``model``: the
    controllers' model, if built already."""
    model = model or RobotModel.controller_model(setup)
    check_reach(config, model, setup.limits)
    path = build_path(config, model, setup.initial_q)
    K = simulated_steps(config)
    dt = config.simulation.dt_s
    chosen = [config.controllers[n] for n in names] if names is not None else config.controllers.values()
    margin = max((getattr(c, "horizon", 0) for c in chosen), default=0)
    end_index = int(round(path.duration / dt))
    return path.sample(np.arange(K + 1 + margin) * dt), K, end_index


def build_models(setup: RobotSetup, dt_s: float | None = None) -> tuple[RobotModel, RobotModel]:
    """The controllers' model (what they know: ``payload.known_fraction``) and the plant's (the whole
    payload: where the end-effector really is), built once for every controller of a run. With ``dt_s``,
    a warning names the joints whose URDF damping d is too stiff for a tick: the plant (PyBullet) and the
    models apply it explicitly, so d dt / M_jj > 1 at the initial pose is a discrete damping that
    overshoots (> 2: unstable unless a controller cancels it; the dynamic MPC's plan then diverges)."""
    plant = RobotModel.plant_model(setup)
    if dt_s is not None and plant.damped:
        ratio = plant.damping * dt_s / np.diag(plant.mass_matrix(setup.initial_q))
        stiff = np.flatnonzero(ratio > 1.0)
        if stiff.size:
            log.warning(
                "robot.joint_dynamics: the URDF's damping is too stiff for a %g s tick on %s (d dt / M_jj at the "
                "initial pose; above 2 explicit integration is unstable): set robot.joint_dynamics: none",
                dt_s,
                ", ".join(f"{setup.joint_names[j]} ({ratio[j]:.3g})" for j in stiff),
            )
    return RobotModel.controller_model(setup), plant


def simulate(
    config: ScenarioConfig,
    name: str,
    progress: Callable[[int, int], None] | None = None,
    setup: RobotSetup | None = None,
    deadline_s: float | None = None,
    models: tuple[RobotModel, RobotModel] | None = None,
) -> Rollout:
    """Run controller ``name`` of the scenario closed loop; returns the recorded rollout.

    ``deadline_s`` (a ``time.perf_counter()`` instant): stop there, keeping the ticks done
    (``stopped_at_s``). ``models``: the controllers' model and the plant's (``build_models``), when
    the caller simulates several controllers of one scenario; built here otherwise. The garbage
    collector is frozen and disabled for the loop (a real-time loop does not let a collection land
    in a control step); it runs again when the rollout ends."""

    setup = setup or build_robot_setup(config)
    ctrl_model, measure = models or build_models(setup, config.simulation.dt_s)
    reference, K, end_index = build_reference(config, setup, [name], ctrl_model)
    dt = config.simulation.dt_s
    n = setup.n
    controller = build_controller(name, config, ctrl_model, reference, setup.limits, end_index)
    # the drive's joint loop has a model of its own (it runs in the drive, apart from the controller)
    loop = (
        JointPositionLoop(config.position_loop, RobotModel.controller_model(setup), dt)
        if controller.mode == "position"
        else None
    )

    def zeros(*shape: int) -> np.ndarray:
        return np.zeros((K, *shape))

    r = Rollout(
        controller=name,
        kind=config.controllers[name].kind,
        mode=controller.mode,
        dt=dt,
        t=np.arange(K) * dt,
        position_desired=reference.position[:K].copy(),
        position=zeros(3),
        quaternion_desired=reference.quaternion_xyzw[:K].copy(),
        quaternion=zeros(4),
        position_error=zeros(3),
        orientation_error=zeros(3),
        q=zeros(n),
        dq=zeros(n),
        q_command=np.full((K, n), np.nan),
        dq_command=np.full((K, n), np.nan),
        tau_demanded=zeros(n),
        tau_applied=zeros(n),
        compute_time_s=zeros(),
        timings_s={},
        q_nominal=np.full((K, n), np.nan),
        iterations=np.zeros(K, dtype=int),
        solver_failed=np.zeros(K, dtype=bool),
        nominal_fallback=np.zeros(K, dtype=bool),
        nominal_rollout=np.zeros(K, dtype=bool),
        status=[""] * K,
        limits={
            "lower_rad": setup.limits.lower_rad,
            "upper_rad": setup.limits.upper_rad,
            "velocity_rad_s": setup.limits.velocity_rad_s,
            "torque_nm": setup.limits.torque_nm,
            "acceleration_rad_s2": setup.limits.acceleration_rad_s2,
        },
    )
    report_every = max(1, K // 200)
    gc.collect(1)  # the young generations: a full collection costs 60-70 ms a rollout in a process with
    gc.freeze()  # hmpc's imports (more in a test run's), and old garbage frozen here is collected after
    gc_was_enabled = gc.isenabled()
    gc.disable()
    plant = Plant(config.plant, n, dt, config.robot.loop_delay_steps)
    try:
        # a blown-up nominal or state overflows in numpy: handled where it matters (a non-finite QP is a
        # counted failure, a non-finite state or torque ends the run as diverged), so not printed per tick
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            parts = LoopParts(
                r, controller, loop, plant, reference, measure, setup, dt, K, progress, report_every, deadline_s,
                config.simulation.engine,
            )  # fmt: skip
            return _loop(parts)
    finally:
        if gc_was_enabled:
            gc.enable()
        gc.unfreeze()


@dataclass
class LoopParts:
    """What the closed loop works with, set up once by ``simulate``."""

    rollout: Rollout  # the record, preallocated for ``steps`` ticks
    controller: Controller
    joint_loop: JointPositionLoop | None  # the drive's joint-position loop (position-controlled robots)
    plant: Plant
    reference: Reference
    measure: RobotModel  # the plant's model: where the end-effector really is
    setup: RobotSetup
    dt: float
    steps: int
    progress: Callable[[int, int], None] | None
    report_every: int  # ticks between progress reports (and deadline checks)
    deadline_s: float | None
    engine: str = "pybullet"  # simulation.engine


def _loop(parts: LoopParts) -> Rollout:
    """The closed loop. The plant (``hmpc_cli.plant``) stands between the controller and the simulator:
    the controller and the joint loop see its measurement, the command reaches the drive through its
    delay and lag, its friction acts on top of the actuators' torque; the rollout records the true
    state, the torque the drive is asked for (``tau_demanded``: after the delay, before the lag and
    the limits) and the actuators' torque (``tau_applied``)."""
    from hmpc_cli.simulator import open_simulator

    r, controller, loop, plant = parts.rollout, parts.controller, parts.joint_loop, parts.plant
    reference, measure, setup, dt, K = parts.reference, parts.measure, parts.setup, parts.dt, parts.steps
    progress, report_every, deadline_s = parts.progress, parts.report_every, parts.deadline_s
    with open_simulator(setup, dt, parts.engine) as sim:
        if plant.coulomb.any():
            sim.set_joint_friction(plant.coulomb)
        q, dq = sim.state()
        state = RobotState(*plant.measure(q, dq))
        controller.reset(state)
        for k in range(K):
            t = k * dt
            if not _plausible(q, dq):
                r = r.truncated(k)
                r.diverged_at_s = t
                break
            state.q, state.dq = plant.measure(q, dq)
            t0 = time.perf_counter()
            try:
                command = controller.compute(t, state)
            except (np.linalg.LinAlgError, FloatingPointError):  # numerics given up on a blown-up state
                r = r.truncated(k)
                r.diverged_at_s = t
                break
            r.compute_time_s[k] = time.perf_counter() - t0
            tau = to_torque(plant.command(command), state, loop)
            stats = controller.last_stats
            r.status[k] = stats.status
            r.iterations[k] = stats.iterations
            r.solver_failed[k] = stats.solver_failed
            r.nominal_fallback[k] = stats.nominal_fallback
            r.nominal_rollout[k] = stats.nominal_rollout
            if command.q_ref is not None:
                r.q_command[k] = command.q_ref
                r.dq_command[k] = command.dq_ref
            if command.q_nominal is not None:
                r.q_nominal[k] = command.q_nominal
            for phase, seconds in stats.timings_s.items():
                if phase not in r.timings_s:
                    r.timings_s[phase] = np.full(K, np.nan)
                r.timings_s[phase][k] = seconds
            r.q[k], r.dq[k] = q, dq
            r.tau_demanded[k] = tau
            if not math.isfinite(tau.dot(tau)):  # (a torque past 1e154 N·m counts as non-finite too)
                r = r.truncated(k + 1)
                r.diverged_at_s = t
                break
            r.tau_applied[k] = sim.step(plant.torque(tau), plant.friction(dq))
            q, dq = sim.state()
            if (k + 1) % report_every == 0:
                if progress is not None:
                    progress(k + 1, K)
                if deadline_s is not None and time.perf_counter() > deadline_s and k + 1 < K:
                    r = r.truncated(k + 1)
                    r.stopped_at_s = (k + 1) * dt
                    break
    record_poses(r, measure, reference)
    if progress is not None:
        progress(K, K)
    return r


def record_poses(r: Rollout, measure: RobotModel, reference: Reference) -> None:
    """The task frame's true pose and errors of every recorded tick, from its joint positions, after the
    loop: the forward kinematics tick by tick (~3 µs a tick), the quaternions and the orientation errors
    log(R_d Rᵀ) for all ticks at once (SciPy's ``Rotation``, vectorised). Per tick inside the loop the same
    figures cost ~30 µs (each controller step pushes Pinocchio's and the interpreter's working set out
    of the caches), per tick after it ~14."""
    from scipy.spatial.transform import Rotation

    K = r.steps
    if K == 0:
        return
    rotations = np.empty((K, 3, 3))
    measure.poses(r.q[:K], r.position[:K], rotations)
    quat = Rotation.from_matrix(rotations).as_quat()  # x, y, z, w
    flip = np.einsum("ij,ij->i", quat, r.quaternion_desired[:K]) < 0.0
    quat[flip] *= -1.0
    r.quaternion[:K] = quat
    np.subtract(reference.position[:K], r.position[:K], out=r.position_error[:K])
    relative = np.matmul(reference.rotation[:K], rotations.transpose(0, 2, 1))
    r.orientation_error[:K] = Rotation.from_matrix(relative).as_rotvec()
