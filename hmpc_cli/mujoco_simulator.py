"""The plant on MuJoCo (``simulation.engine: mujoco``; the optional extra ``mujoco``): the same interface
as ``simulator.Simulator`` (PyBullet), and the only module besides it that imports an engine (issue 35).

MuJoCo compiles the same prepared URDF text the PyBullet plant loads (payload included as a fixed link),
with its visual and collision geometry left out (the dynamics need the inertials alone, and contacts are
off, as in the PyBullet plant, which has no other body to touch): meshes play no part. The step is MuJoCo's
Euler integrator, which is semi-implicit (q̇ first, then q with the new q̇): the model's step. Its implicit
treatment of joint damping (``eulerdamp``) is switched off, so that the URDF's viscous damping acts as
τ = −d q̇ at the step's start, as PyBullet applies it and the model adds it; with it the two would differ
by dt d M⁻¹ in the velocity. The demanded torque is applied as generalized force (``qfrc_applied``),
clipped at the limits as PyBullet's plant clips it.

The plant's Coulomb friction (``set_joint_friction``) is MuJoCo's ``frictionloss``, a constraint solved
with the step (no more than that torque against the motion, and as much as holds a joint at rest): what
PyBullet's velocity motors do. The URDF's joint position limits are hard stops in PyBullet; here they are
MuJoCo's limit constraints made as stiff as its step allows (``solref`` time constant 2 dt, critically
damped, ``solimp`` 0.9999): a joint driven into its limit stops there within a few ticks, with no
spring-back. Both constraints stay soft by MuJoCo's design: a joint held by friction creeps at ~1e-5
rad/s, where PyBullet's velocity motor holds it to 1e-6 rad.
"""

from __future__ import annotations

import re

import numpy as np

from hmpc_cli.errors import ConfigError, SimulationError
from hmpc_cli.robots.robot import RobotSetup
from hmpc_cli.robots.urdf import without_geometry

EXTRA = "mujoco"
MISSING = (
    f"simulation.engine: mujoco needs MuJoCo, the optional extra '{EXTRA}': "
    f'pip install -c constraints.txt -e ".[{EXTRA}]"'
)


def import_mujoco():
    try:
        import mujoco
    except ImportError:
        raise ConfigError(MISSING) from None
    return mujoco


def mujoco_urdf(urdf: str) -> str:
    """The URDF text MuJoCo compiles: no visual or collision geometry, the inertials as given (none
    fused, none rebalanced, none taken from geometry; an inertia component below 1e-12 kg m² raised to
    it: the prepared URDF zeroes the tensors that break the triangle inequality, as PyBullet does, and
    MuJoCo refuses a moving body without inertia, the xArm6's link2 and TIAGo's arm_1_link)."""
    text = without_geometry(urdf)
    extension = (
        '<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false" '
        'inertiafromgeom="false" boundinertia="1e-12" angle="radian"/></mujoco>'
    )
    return re.sub(r"</robot>\s*$", extension + "</robot>", text.rstrip())


class MujocoSimulator:
    def __init__(self, setup: RobotSetup, dt_s: float) -> None:
        mj = self._mj = import_mujoco()
        try:
            self.model = mj.MjModel.from_xml_string(mujoco_urdf(setup.plant_urdf))
        except ValueError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SimulationError(f"MuJoCo cannot compile the robot URDF ({first})") from None
        m = self.model
        names = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
        missing = [name for name in setup.joint_names if name not in names]
        if missing:
            raise SimulationError(f"MuJoCo's model lacks the joints {missing}")
        if m.nv != len(setup.joint_names) or names != list(setup.joint_names):
            raise SimulationError(f"MuJoCo's model moves in the joints {names}, expected {list(setup.joint_names)}")
        m.opt.timestep = dt_s
        m.opt.integrator = mj.mjtIntegrator.mjINT_EULER
        m.opt.gravity[:] = [0.0, 0.0, -setup.gravity_m_s2]
        m.opt.disableflags |= mj.mjtDisableBit.mjDSBL_CONTACT | mj.mjtDisableBit.mjDSBL_EULERDAMP
        m.dof_armature[:] = 0.0
        m.dof_frictionloss[:] = 0.0  # the URDF's Coulomb friction plays no part (robot.joint_dynamics)
        m.jnt_solref[:] = [2.0 * dt_s, 1.0]  # limits: as stiff as the step allows, critically damped
        m.jnt_solimp[:, :3] = [0.9999, 0.9999, 1e-4]
        # friction: as stiff, so that it holds a joint at rest (stiction; a softer constraint creeps: at
        # MuJoCo's default impedance 0.9-0.95 a joint pushed with 5/8 of its friction creeps at 1e-2 rad/s,
        # at 0.9999 at 1.4e-5 rad/s)
        m.dof_solref[:] = [2.0 * dt_s, 1.0]
        m.dof_solimp[:, :3] = [0.9999, 0.9999, 1e-4]
        self.data = mj.MjData(m)
        self.n = m.nv
        self.torque_limits = setup.limits.torque_nm.copy()
        self._lower_limits = -self.torque_limits
        self.reset(setup.initial_q, np.zeros(self.n))

    def set_joint_friction(self, coulomb_nm: np.ndarray) -> None:
        """Coulomb friction of at most ``coulomb_nm`` per joint, MuJoCo's frictionloss constraint."""
        self.model.dof_frictionloss[:] = np.asarray(coulomb_nm, float)

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = dq
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        self._mj.mj_forward(self.model, d)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def step(self, tau: np.ndarray, external: np.ndarray | None = None) -> np.ndarray:
        """Apply ``tau`` clipped at the torque limits for one time step, and ``external`` on top; returns
        the actuators' applied torque (as ``Simulator.step``)."""
        applied = np.asarray(tau, float).clip(self._lower_limits, self.torque_limits)
        if not np.isfinite(applied.dot(applied)):
            raise SimulationError(f"non-finite torque demanded: {tau}")
        self.data.qfrc_applied[:] = applied if external is None else applied + external
        self._mj.mj_step(self.model, self.data)
        return applied

    # -- model queries (tests compare these with Pinocchio) -------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        mj, m = self._mj, self.model
        d = mj.MjData(m)
        d.qpos[:] = q
        mj.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mj.mj_fullM(m, M, d.qM)
        return M

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        mj, m = self._mj, self.model
        d = mj.MjData(m)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, dq, ddq
        mj.mj_inverse(m, d)
        return d.qfrc_inverse.copy()

    def close(self) -> None:
        pass

    def __enter__(self) -> MujocoSimulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
