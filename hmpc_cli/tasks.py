"""Task errors, truncated-SVD pseudo-inverses and the hierarchical resolutions (pure numpy).

Conventions: the world-aligned frame for every task quantity; the orientation error is the SO(3)
log map e = log(R_d Rᵀ) (a world-frame rotation vector, so it pairs with the angular rows of the
world-aligned Jacobian). The threshold of the truncated SVD (paper eq. 9–10) is absolute: singular
values below it are dropped, so J† J is the projector onto the kept row space and the null-space
projectors stay projectors at and near singularities.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

_gesdd = lapack.dgesdd  # the LAPACK routine np.linalg.svd calls, without its ~4 µs of dispatch
_syevd = lapack.dsyevd  # the one np.linalg.eigh calls (1.6 µs against 5 µs at 3×3)


class Task:
    """One task of the stack: which rows of the model's 6-row world-aligned Jacobian (linear, then
    angular) it drives, its error e = desired − actual and the reference's derivatives at a time
    index, its gains and its MPC weight Q_e. A new kind of task (a single axis, a 6-D pose, a
    posture) is one subclass with its ``rows`` and ``evaluate`` and a name in ``TASK_KINDS``."""

    rows: np.ndarray  # indices into the 6 Jacobian rows, so ``dim`` = len(rows)

    def __init__(self, kp, kd, weight: float) -> None:
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self.weight = float(weight)
        if self.kp.shape != (self.dim,) or self.kd.shape != (self.dim,):
            raise ValueError(f"{type(self).__name__}: kp and kd need {self.dim} values each")

    @property
    def dim(self) -> int:
        return len(self.rows)

    def evaluate(self, reference, k: int, model, error, velocity, acceleration) -> None:
        """Write the task's error, desired velocity and desired acceleration at reference index k
        into the given arrays (``dim`` values each); the model's kinematics are up to date."""
        raise NotImplementedError


class PositionTask(Task):
    """The task point's position in the world frame [m]."""

    rows = np.arange(0, 3)

    def evaluate(self, reference, k, model, error, velocity, acceleration) -> None:
        np.subtract(reference.position[k], model.position, out=error)
        velocity[:] = reference.velocity[k]
        acceleration[:] = reference.acceleration[k]


class OrientationTask(Task):
    """The task frame's orientation: the error is the rotation vector log(R_d Rᵀ) [rad]."""

    rows = np.arange(3, 6)

    def evaluate(self, reference, k, model, error, velocity, acceleration) -> None:
        error[:] = orientation_error(reference.rotation[k], model.rotation)
        velocity[:] = reference.angular_velocity[k]
        acceleration[:] = reference.angular_acceleration[k]


TASK_KINDS: dict[str, type[Task]] = {"position": PositionTask, "orientation": OrientationTask}


def make_task(kind: str, kp, kd, weight: float) -> Task:
    return TASK_KINDS[kind](kp, kd, weight)


def orientation_error(R_desired: np.ndarray, R: np.ndarray) -> np.ndarray:
    """log(R_d Rᵀ) as a rotation vector (Pinocchio's log3: ~1 µs, SciPy's Rotation ~90 µs)."""
    return pin.log3(R_desired @ R.T)


def truncated_pinv(A: np.ndarray, threshold: float) -> np.ndarray:
    """Pseudo-inverse through the SVD with singular values below ``threshold`` removed (eq. 9–10)."""
    U, s, Vt, info = _gesdd(A, full_matrices=0)
    if info != 0:  # not converged: a non-finite input; NaN out, for the callers' finiteness checks
        return np.full((A.shape[1], A.shape[0]), np.nan)
    if s.size and s[-1] > threshold:  # nothing truncated (the usual case)
        return (Vt.T / s) @ U.T
    keep = s > threshold
    return (Vt[keep].T / s[keep]) @ U[:, keep].T


def truncated_inv_psd(A: np.ndarray, threshold: float) -> np.ndarray:
    """Inverse of a symmetric positive semidefinite matrix with eigenvalues below ``threshold`` dropped."""
    w, V, info = _syevd(A, compute_v=1, lower=1)
    if info != 0:  # not converged: a non-finite input; NaN out, for the callers' finiteness checks
        return np.full_like(A, np.nan)
    if w[0] > threshold:  # nothing dropped (the usual case)
        return (V / w) @ V.T
    keep = w > threshold
    return (V[:, keep] / w[keep]) @ V[:, keep].T


def hierarchical_velocity(
    jacobians: list[np.ndarray], targets: list[np.ndarray], threshold: float, null_velocity: np.ndarray | None = None
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Hierarchical inverse kinematics, eq. (8): the joint velocity realising ``targets`` (task
    velocities, highest priority first), plus ``null_velocity`` projected into what the tasks leave
    free (a posture task, the lowest priority). Returns it and the projected Jacobians J^(j|pre)."""
    n = jacobians[0].shape[1]
    dq = np.zeros(n)
    P_null = None  # the identity before the first task
    projected = []
    for J, v in zip(jacobians, targets):
        J_pre = J if P_null is None else J @ P_null
        J_pre_pinv = truncated_pinv(J_pre, threshold)
        dq += J_pre_pinv @ (v - J @ dq)
        P_null = np.eye(n) - J_pre_pinv @ J_pre if P_null is None else P_null - J_pre_pinv @ J_pre
        projected.append(J_pre)
    if null_velocity is not None:
        dq += null_velocity if P_null is None else P_null @ null_velocity
    return dq, projected


def hierarchical_acceleration(
    jacobians: list[np.ndarray],
    targets: list[np.ndarray],
    M_inv: np.ndarray,
    threshold: float,
    projected: list[np.ndarray] | None = None,
    null_space: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Hierarchical operational-space resolution at the acceleration level with dynamically
    consistent inverses J̄ = M⁻¹ J_preᵀ (J_pre M⁻¹ J_preᵀ)† (the inverse by truncated eigen-
    decomposition). ``targets`` are the desired task accelerations minus the drift J̇q̇. The torque
    is then M ddq + b: each lower task acts only through P_null^(j−1)ᵀ, inside the higher tasks' dynamic
    null space. Returns ddq and the final null-space projector P_null (joint space; None with
    ``null_space=False``, which skips it); the projected Jacobians J^(j|pre) = J^(j) P_null^(j−1) are
    appended to ``projected`` when it is given."""
    n = M_inv.shape[0]
    ddq = None  # zero before the first task
    P_null = None  # the identity before the first task
    last = len(jacobians) - 1
    for j, (J, a) in enumerate(zip(jacobians, targets)):
        J_pre = J if P_null is None else J @ P_null
        if projected is not None:
            projected.append(J_pre)
        X = M_inv @ J_pre.T
        J_bar = X @ truncated_inv_psd(J_pre @ X, threshold)
        if ddq is None:
            ddq = J_bar @ a
        else:
            ddq += J_bar @ (a - J @ ddq)
        if j < last or null_space:
            P_null = np.eye(n) - J_bar @ J_pre if P_null is None else P_null - J_bar @ J_pre
    return (np.zeros(n) if ddq is None else ddq), (P_null if null_space else None)
