"""Task errors, truncated-SVD pseudo-inverses and the hierarchical resolutions (numpy; the resolutions
compiled, ``task_kernels``).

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

from hmpc_cli import task_kernels

_gesdd = lapack.dgesdd  # the LAPACK routine np.linalg.svd calls, without numpy's dispatch around it
_syevd = lapack.dsyevd  # the one np.linalg.eigh calls, likewise (at 3×3 the dispatch is most of the cost)


class Task:
    """One task of the stack, world-aligned: its ``dim`` rows, its Jacobian J(q) (``jacobian``: dim ×
    joints, in task units per rad), its drift J̇(q, q̇) q̇ (``drift``: task units per s²), its error
    e = desired − actual and the reference's velocity and acceleration at a time index (``evaluate``:
    task units, per s, per s²), its PD gains (kp in 1/s², kd in 1/s, ``dim`` values each) and its MPC
    weight Q_e. A new kind of task is one subclass and one schema entry (``config.TASK_MODELS``), and
    its name in ``TASK_KINDS``."""

    dim: int
    constant_jacobian = False  # True: J does not depend on q (the stack writes it once)

    def __init__(self, kp, kd, weight: float) -> None:
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self.weight = float(weight)
        if self.kp.shape != (self.dim,) or self.kd.shape != (self.dim,):
            raise ValueError(f"{type(self).__name__}: kp and kd need {self.dim} values each")

    def jacobian(self, model, out: np.ndarray) -> None:
        """Write J(q) at the model's current kinematics into ``out`` (dim × joints)."""
        raise NotImplementedError

    def drift(self, model, out: np.ndarray) -> None:
        """Write J̇q̇ at the model's current kinematics (``update_kinematics`` with q̇) into ``out``."""
        raise NotImplementedError

    def evaluate(self, reference, k: int, model, error, velocity, acceleration) -> None:
        """Write the task's error, desired velocity and desired acceleration at reference index k
        into the given arrays (``dim`` values each); the model's kinematics are up to date."""
        raise NotImplementedError


class FrameTask(Task):
    """A task on rows of the task frame's 6-row world-aligned Jacobian (linear [m/rad], then angular
    [rad/rad]) and of its drift: ``rows``, a slice of them."""

    rows: slice

    @property
    def dim(self) -> int:
        return self.rows.stop - self.rows.start

    def jacobian(self, model, out: np.ndarray) -> None:
        out[:] = model.J[self.rows]

    def drift(self, model, out: np.ndarray) -> None:
        out[:] = model.dJdq[self.rows]


class PositionTask(FrameTask):
    """The task point's position in the world frame [m]."""

    rows = slice(0, 3)

    def evaluate(self, reference, k, model, error, velocity, acceleration) -> None:
        np.subtract(reference.position[k], model.position, out=error)
        velocity[:] = reference.velocity[k]
        acceleration[:] = reference.acceleration[k]


class OrientationTask(FrameTask):
    """The task frame's orientation: the error is the rotation vector log(R_d Rᵀ) [rad]."""

    rows = slice(3, 6)

    def evaluate(self, reference, k, model, error, velocity, acceleration) -> None:
        error[:] = orientation_error(reference.rotation[k], model.rotation)
        velocity[:] = reference.angular_velocity[k]
        acceleration[:] = reference.angular_acceleration[k]


class HeightTask(FrameTask):
    """The task point's height, its world z [m], alone (one row): the reference path's z."""

    rows = slice(2, 3)

    def evaluate(self, reference, k, model, error, velocity, acceleration) -> None:
        error[0] = reference.position[k, 2] - model.position[2]
        velocity[0] = reference.velocity[k, 2]
        acceleration[0] = reference.acceleration[k, 2]


class PostureTask(Task):
    """Every joint towards a posture (``target``, rad), at rest: J = I, no drift; the error is
    target − q [rad]. Full rank: it is the lowest priority (the schema keeps it last)."""

    constant_jacobian = True

    def __init__(self, kp, kd, weight: float, target) -> None:
        self.target = np.asarray(target, dtype=float)
        self.dim = len(self.target)
        super().__init__(kp, kd, weight)

    def jacobian(self, model, out: np.ndarray) -> None:
        out[:] = 0.0
        out.flat[:: self.dim + 1] = 1.0

    def drift(self, model, out: np.ndarray) -> None:
        out[:] = 0.0

    def evaluate(self, reference, k, model, error, velocity, acceleration) -> None:
        np.subtract(self.target, model.q, out=error)
        velocity[:] = 0.0
        acceleration[:] = 0.0


TASK_KINDS: dict[str, type[Task]] = {
    "position": PositionTask,
    "orientation": OrientationTask,
    "height": HeightTask,
    "posture": PostureTask,
}


def make_task(config, posture) -> Task:
    """The task of a task config (``config.TaskConfig``); ``posture``: the robot's posture [rad], the
    target of a posture task that names none (``target_rad``)."""
    cls = TASK_KINDS[config.kind]
    if cls is PostureTask:
        target = config.target_rad if getattr(config, "target_rad", None) is not None else posture
        return PostureTask(config.kp, config.kd, config.mpc_weight, target)
    return cls(config.kp, config.kd, config.mpc_weight)


def orientation_error(R_desired: np.ndarray, R: np.ndarray) -> np.ndarray:
    """log(R_d Rᵀ) as a rotation vector (Pinocchio's log3: far cheaper per call than SciPy's Rotation)."""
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
    free (a posture task, the lowest priority). Returns it and the projected Jacobians J^(j|pre).

    Task by task: J_pre = J P_null, dq += J_pre† (v − J dq), P_null −= J_pre† J_pre (P_null = I before
    the first task), J_pre† by the truncated SVD. Computed by ``Hierarchy`` (compiled); this form
    takes lists and allocates, for tests and one-off calls."""
    hierarchy = Hierarchy([len(v) for v in targets], jacobians[0].shape[1])
    dq, _ = hierarchy.velocity(np.vstack(jacobians), np.concatenate(targets), threshold, null_velocity)
    return dq.copy(), [J.copy() for J in hierarchy.projected_list]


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
    ``null_space=False``); the projected Jacobians J^(j|pre) = J^(j) P_null^(j−1) are appended to
    ``projected`` when it is given.

    Task by task: J_pre = J P_null, J̄ = M⁻¹ J_preᵀ (J_pre M⁻¹ J_preᵀ)†, ddq += J̄ (a − J ddq), P_null −=
    J̄ J_pre. Computed by ``Hierarchy`` (compiled); this form takes lists and allocates."""
    hierarchy = Hierarchy([len(a) for a in targets], M_inv.shape[0])
    ddq, P_null = hierarchy.acceleration(np.vstack(jacobians), np.concatenate(targets), M_inv, threshold)
    if projected is not None:
        projected.extend(J.copy() for J in hierarchy.projected_list)
    return ddq.copy(), (P_null.copy() if null_space else None)


class Hierarchy:
    """The hierarchical resolutions of one task stack (its tasks' row counts ``dims``, ``n`` joints) on
    its stacked Jacobian and targets, into arrays kept from call to call (a controller resolves its
    stack every tick: no allocation, the compiled kernels of ``task_kernels``). After a call,
    ``projected`` holds the tasks' J^(j|pre) stacked (``projected_list``: each task's rows, views) and
    ``P_null`` the final null-space projector; both are overwritten by the next call."""

    def __init__(self, dims: list[int], n: int) -> None:
        if task_kernels.njit is None:  # pragma: no cover - numba is a core dependency
            raise ImportError("hmpc_cli.tasks needs numba")
        warm_up()
        self.ends = np.cumsum(np.asarray(dims, dtype=np.int64)).astype(np.int64)
        m = int(self.ends[-1]) if len(dims) else 0
        self.result = np.zeros(n)
        self.P_null = np.eye(n)
        self.projected = np.zeros((m, n))
        starts = [0, *self.ends[:-1].tolist()]
        self.projected_list = [self.projected[s:e] for s, e in zip(starts, self.ends.tolist())]
        self._no_null = np.zeros(n)

    def velocity(
        self, J: np.ndarray, targets: np.ndarray, threshold: float, null_velocity: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(dq, P_null) of ``hierarchical_velocity`` for the stacked J (m × n) and targets (m)."""
        use_null = null_velocity is not None
        task_kernels.hierarchical_velocity(
            J, self.ends, targets, float(threshold), null_velocity if use_null else self._no_null, use_null,
            self.result, self.P_null, self.projected,
        )  # fmt: skip
        return self.result, self.P_null

    def acceleration(
        self, J: np.ndarray, targets: np.ndarray, M_inv: np.ndarray, threshold: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ddq, P_null) of ``hierarchical_acceleration`` for the stacked J (m × n) and targets (m)."""
        task_kernels.hierarchical_acceleration(
            J, self.ends, targets, M_inv, float(threshold), self.result, self.P_null, self.projected
        )
        return self.result, self.P_null


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) before any timed step
    (``kernels.warm_up``: once per process, one process at a time), on a two-task problem."""
    from hmpc_cli import kernels

    kernels.warm_up(task_kernels, _resolve_tiny)


def _resolve_tiny() -> None:
    J = np.vstack([np.eye(2, 3), np.ones((1, 3))])
    ends, targets = np.array([2, 3], dtype=np.int64), np.ones(3)
    out, P, projected = np.zeros(3), np.zeros((3, 3)), np.zeros((3, 3))
    task_kernels.hierarchical_velocity(J, ends, targets, 1e-6, np.ones(3), True, out, P, projected)
    task_kernels.hierarchical_acceleration(J, ends, targets, np.eye(3), 1e-6, out, P, projected)
    ones, M = np.ones(3), np.eye(3)
    task_kernels.osc_torque(J, ends, ones, ones, ones, ones, ones, ones, ones, ones, M, ones, 1e-6, 1.0, 1.0, ones,
                            np.zeros((3, 3)), out, P, projected, np.zeros(3))  # fmt: skip
