"""The controller's model of the robot: Pinocchio kinematics and dynamics at the task frame.

``RobotModel.update(q, dq)`` evaluates, once per call and in place, everything the hierarchical
controllers need: the task-frame pose, its 6×n Jacobian in the world-aligned frame (rows 0–2
linear, 3–5 angular), the drift J̇q̇, the mass matrix M, the nonlinear effects b = C q̇ + g. The
arrays it exposes are owned by the model and overwritten by the next call.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hmpc_cli.errors import ModelError
from hmpc_cli.robots.robot import TOOL_FRAME, RobotSetup


class RobotModel:
    def __init__(
        self,
        urdf_xml: str,
        joint_names: tuple[str, ...],
        ee_link: str,
        tool_offset_m: np.ndarray,
        gravity_m_s2: float = 9.81,
    ) -> None:
        try:
            self.model = pin.buildModelFromXML(urdf_xml)
        except Exception as exc:  # noqa: BLE001 - Pinocchio raises plain RuntimeError/ValueError
            raise ModelError(f"Pinocchio cannot read the URDF ({exc})") from None
        names = tuple(self.model.names[1:])
        multi = [
            f"'{name}' ({joint.shortname()})"
            for name, joint in zip(names, self.model.joints[1:])
            if joint.nq != 1 or joint.nv != 1
        ]
        if multi:
            raise ModelError(
                f"robot.urdf: the joint{'s' if len(multi) > 1 else ''} {', '.join(multi)} "
                f"{'move' if len(multi) > 1 else 'moves'} in more than one "
                "degree of freedom (a floating or planar base, or a continuous joint without limits); expected a "
                "fixed-base arm of revolute and prismatic joints (make the base joint fixed)"
            )
        if names != joint_names:
            raise ModelError(
                f"robot.urdf: the URDF's joints {names} are not a chain of revolute/prismatic joints in URDF order"
            )
        self.model.gravity.linear = np.array([0.0, 0.0, -gravity_m_s2])
        if not self.model.existFrame(ee_link):
            raise ModelError(f"robot.ee_frame: no frame '{ee_link}' in the model")
        link_id = self.model.getFrameId(ee_link)
        link = self.model.frames[link_id]
        placement = link.placement * pin.SE3(np.eye(3), np.asarray(tool_offset_m, dtype=float))
        self.frame_id = self.model.addFrame(
            pin.Frame(TOOL_FRAME, link.parentJoint, link_id, placement, pin.FrameType.OP_FRAME)
        )
        self.data = self.model.createData()
        self.n = self.model.nv
        self._zero = np.zeros(self.n)
        self.J = np.zeros((6, self.n))
        self.q = np.zeros(self.n)  # the joint position of the last update_kinematics
        self.dJdq = np.zeros(6)
        self.position = np.zeros(3)
        self.rotation = np.eye(3)
        self.M = np.zeros((self.n, self.n))
        self._lower = np.tril(np.ones((self.n, self.n), bool), -1)  # crba fills the upper triangle only
        self.b = np.zeros(self.n)
        # the URDF's viscous joint damping (τ_damping = −d q̇), as the plant applies it; zero without
        self.damping = np.array(self.model.damping, dtype=float)
        self.damped = bool(np.any(self.damping != 0.0))
        self.model.friction[:] = 0.0  # Coulomb friction: simulated in neither (robot.joint_dynamics)

    def reach(self, upper_rad: np.ndarray, lower_rad: np.ndarray) -> tuple[np.ndarray, float]:
        """The first joint's origin (in the world: it does not move) and an upper bound of how far the
        task point can be from it: the lengths of the chain's links (joint to joint, then to the task
        point) plus the travel of its prismatic joints."""
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, pin.neutral(self.model))
        origin = data.oMi[1].translation.copy()
        lengths = sum(
            float(np.linalg.norm(self.model.jointPlacements[j].translation)) for j in range(2, self.model.njoints)
        )
        lengths += float(np.linalg.norm(self.model.frames[self.frame_id].placement.translation))
        for j, joint in enumerate(self.model.joints[1:]):
            if "Prismatic" in joint.shortname() or joint.shortname().startswith("JointModelP"):
                lengths += float(max(abs(upper_rad[j]), abs(lower_rad[j])))
        return origin, lengths

    @classmethod
    def controller_model(cls, setup: RobotSetup) -> RobotModel:
        """The model the controllers use: the payload as far as they know it."""
        return cls(setup.model_urdf, setup.joint_names, setup.ee_link, setup.tool_offset_m, setup.gravity_m_s2)

    @classmethod
    def plant_model(cls, setup: RobotSetup) -> RobotModel:
        """The true rigid-body model of the plant (full payload), for checks and measurements."""
        return cls(setup.plant_urdf, setup.joint_names, setup.ee_link, setup.tool_offset_m, setup.gravity_m_s2)

    # -- kinematics -------------------------------------------------------------------------------
    def update_kinematics(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Pose and Jacobian (and J̇q̇ when dq is given) of the task frame."""
        model, data = self.model, self.data
        self.q[:] = q
        if dq is None:
            pin.forwardKinematics(model, data, q)
        else:
            pin.forwardKinematics(model, data, q, dq, self._zero)
        pin.computeJointJacobians(model, data)  # on the forward kinematics just computed
        oMf = pin.updateFramePlacement(model, data, self.frame_id)  # data.oMf[frame_id], returned
        self.position[:] = oMf.translation
        self.rotation[:] = oMf.rotation
        self.J[:] = pin.getFrameJacobian(model, data, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        if dq is not None:
            acc = pin.getFrameClassicalAcceleration(model, data, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            self.dJdq[:3] = acc.linear
            self.dJdq[3:] = acc.angular

    def update(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Kinematics plus M(q) and b(q, dq) (joint damping d q̇ included)."""
        self.update_kinematics(q, dq)
        self.M[:] = pin.crba(self.model, self.data, q)  # upper triangle
        np.copyto(self.M, self.M.T, where=self._lower)  # (a mask: ~5 x cheaper than index arrays)
        self.b[:] = pin.nonLinearEffects(self.model, self.data, q, dq)
        if self.damped:
            self.b += self.damping * dq

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation matrix) of the task frame at q; copies."""
        pin.forwardKinematics(self.model, self.data, q)
        oMf = pin.updateFramePlacement(self.model, self.data, self.frame_id)  # this frame's alone
        return oMf.translation.copy(), oMf.rotation.copy()

    def poses(self, q: np.ndarray, positions: np.ndarray, rotations: np.ndarray) -> None:
        """The task frame's position and rotation matrix at each row of q (K × n), into ``positions``
        (K × 3) and ``rotations`` (K × 3 × 3)."""
        model, data, frame = self.model, self.data, self.frame_id
        for k in range(len(q)):
            pin.forwardKinematics(model, data, q[k])
            oMf = pin.updateFramePlacement(model, data, frame)
            positions[k] = oMf.translation
            rotations[k] = oMf.rotation

    # -- dynamics ---------------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        M = pin.crba(self.model, self.data, q).copy()
        np.copyto(M, M.T, where=self._lower)
        return M

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C q̇ + g + d q̇."""
        b = pin.nonLinearEffects(self.model, self.data, q, dq).copy()
        if self.damped:
            b += self.damping * dq
        return b

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        tau = pin.rnea(self.model, self.data, q, dq, ddq).copy()
        if self.damped:  # (the joint loop calls this every tick: no extra arrays on an undamped arm)
            tau += self.damping * dq
        return tau

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.aba(self.model, self.data, q, dq, tau - self.damping * dq if self.damped else tau).copy()

    def forward_dynamics_derivatives(
        self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """∂q̈/∂q, ∂q̈/∂q̇, M⁻¹ of ``forward_dynamics`` (Pinocchio's analytical ABA derivatives, the
        damping's −M⁻¹ d added); q̈ itself is left in ``self.data.ddq``."""
        if not self.damped:
            return pin.computeABADerivatives(self.model, self.data, q, dq, tau)
        ddq_dq, ddq_dv, M_inv = pin.computeABADerivatives(self.model, self.data, q, dq, tau - self.damping * dq)
        return ddq_dq, ddq_dv - M_inv * self.damping[None, :], M_inv
