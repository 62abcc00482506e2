"""The plant: PyBullet in DIRECT mode, torque controlled, at the scenario's time step (``open_simulator``
gives it, or MuJoCo's sibling, ``mujoco_simulator``, for ``simulation.engine: mujoco``).

This is the only module that imports pybullet. The robot is loaded from the same URDF text as the
controller model (payload included as a fixed link) with ``URDF_USE_INERTIA_FROM_FILE``, its visual
and collision geometry left out (nothing here touches anything; ``urdf.without_geometry``); PyBullet's
default link damping is zeroed and its default velocity motors are switched off (they come back as
the plant's Coulomb friction when a scenario asks for it: ``set_joint_friction``), so the dynamics are
the rigid-body dynamics Pinocchio computes plus the URDF's viscous joint damping, which PyBullet
applies as τ = −d q̇ and the model adds (``robot.joint_dynamics``; ``changeDynamics(jointDamping=0)``
does not remove a URDF's damping, measured). The actuators saturate: ``step`` clips the
demanded torque at the limits and returns what was applied. PyBullet keeps the URDF's joint position
limits as hard stops, under torque control too (measured: a joint driven past its limit stops there);
the limit checks in the metrics are the project's own.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import tempfile

import numpy as np

from hmpc_cli.errors import SimulationError
from hmpc_cli.robots.robot import RobotSetup
from hmpc_cli.robots.urdf import without_geometry


@contextlib.contextmanager
def _redirected(fd: int, target: int):
    """Point file descriptor ``fd`` at ``target`` while the block runs (C code's prints included:
    C stdio is flushed on both ends)."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    libc = ctypes.CDLL(None)
    libc.fflush(None)
    saved = os.dup(fd)
    try:
        os.dup2(target, fd)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


def stdout_to_stderr():
    """Send what C code prints to stdout (PyBullet's b3Warning / b3Printf lines) to stderr while the
    block runs, so that stdout carries only what the CLI prints (the run directory)."""
    return _redirected(1, 2)


def import_pybullet():
    """pybullet, imported with its C-level 'build time' banner (on stderr) silenced."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with open(os.devnull, "w") as devnull, _redirected(2, devnull.fileno()):
        import pybullet
    return pybullet


def open_simulator(setup: RobotSetup, dt_s: float, engine: str = "pybullet"):
    """The plant on ``engine`` (``simulation.engine``): this module's PyBullet ``Simulator`` or its
    sibling's ``mujoco_simulator.MujocoSimulator``, the same interface."""
    if engine == "mujoco":
        from hmpc_cli.mujoco_simulator import MujocoSimulator

        return MujocoSimulator(setup, dt_s)
    return Simulator(setup, dt_s)


class Simulator:
    def __init__(self, setup: RobotSetup, dt_s: float) -> None:
        p = import_pybullet()

        self._p = p
        with stdout_to_stderr():
            self._load(setup, dt_s)

    def _load(self, setup: RobotSetup, dt_s: float) -> None:
        p = self._p
        self.client = p.connect(p.DIRECT)
        if self.client < 0:
            raise SimulationError("PyBullet could not start a DIRECT client")
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="hmpc_plant_")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(without_geometry(setup.plant_urdf))
            self.body = p.loadURDF(
                path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client
            )
        except p.error as exc:
            p.disconnect(self.client)
            raise SimulationError(f"PyBullet cannot load the robot URDF ({exc})") from None
        finally:
            os.unlink(path)
        by_name = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=self.client)):
            info = p.getJointInfo(self.body, j, physicsClientId=self.client)
            by_name[info[1].decode()] = j
        missing = [name for name in setup.joint_names if name not in by_name]
        if missing:
            raise SimulationError(f"PyBullet's model lacks the joints {missing}")
        self.joints = [by_name[name] for name in setup.joint_names]
        for link in [-1, *range(p.getNumJoints(self.body, physicsClientId=self.client))]:
            p.changeDynamics(
                self.body,
                link,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
                maxJointVelocity=1e4,
                physicsClientId=self.client,
            )
        p.setGravity(0, 0, -setup.gravity_m_s2, physicsClientId=self.client)
        p.setTimeStep(dt_s, physicsClientId=self.client)
        self.n = len(self.joints)
        self.set_joint_friction(np.zeros(self.n))
        self.torque_limits = setup.limits.torque_nm.copy()
        self._lower_limits = -self.torque_limits  # (negated once, not every step)
        self.reset(setup.initial_q, np.zeros(self.n))

    def set_joint_friction(self, coulomb_nm: np.ndarray) -> None:
        """Coulomb friction of at most ``coulomb_nm`` per joint, as PyBullet's velocity motors driving
        each joint to rest with that much torque at most (0: the motors off, for torque control). The
        constraint solver finds the friction implicitly: it never pushes a joint past rest within a
        step (an explicit −f·sign(q̇) does, and rings at the sampling rate at low speed) and holds a
        joint that the other torques cannot move against it (stiction). It stays on across steps."""
        self._p.setJointMotorControlArray(
            self.body,
            self.joints,
            self._p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * self.n,
            forces=[float(f) for f in coulomb_nm],
            physicsClientId=self.client,
        )

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        for j, qi, dqi in zip(self.joints, q, dq):
            self._p.resetJointState(self.body, j, float(qi), float(dqi), physicsClientId=self.client)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        states = self._p.getJointStates(self.body, self.joints, physicsClientId=self.client)
        q = np.fromiter((s[0] for s in states), float, self.n)
        dq = np.fromiter((s[1] for s in states), float, self.n)
        return q, dq

    def step(self, tau: np.ndarray, external: np.ndarray | None = None) -> np.ndarray:
        """Apply ``tau`` clipped at the torque limits for one time step, and ``external`` (viscous joint
        friction, say: no actuator, so not clipped) on top; returns the actuators' applied torque."""
        applied = np.asarray(tau, float).clip(self._lower_limits, self.torque_limits)  # (np.clip: 3 µs more)
        if not math.isfinite(applied.dot(applied)):  # clipped: finite unless NaN (a dot product: ~3 µs less)
            raise SimulationError(f"non-finite torque demanded: {tau}")
        total = applied if external is None else applied + external
        self._p.setJointMotorControlArray(
            self.body, self.joints, self._p.TORQUE_CONTROL, forces=total.tolist(), physicsClientId=self.client
        )
        self._p.stepSimulation(physicsClientId=self.client)
        return applied

    # -- model queries (tests compare these with Pinocchio) -------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return np.array(self._p.calculateMassMatrix(self.body, list(map(float, q)), physicsClientId=self.client))

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return np.array(
            self._p.calculateInverseDynamics(
                self.body,
                list(map(float, q)),
                list(map(float, dq)),
                list(map(float, ddq)),
                physicsClientId=self.client,
            )
        )

    def close(self) -> None:
        if self.client >= 0:
            self._p.disconnect(self.client)
            self.client = -1

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
