"""Reference trajectories of the task frame.

A trajectory is a sequence of rest-to-rest moves between poses, with dwell times. Along a move of
duration T the position follows a straight line with a time scaling s(τ), τ = t / T (``TIME_SCALINGS``:
the paper's cubic 3τ² − 2τ³, zero velocity at both ends but an acceleration step at each; the quintic
10τ³ − 15τ⁴ + 6τ⁵, zero velocity and acceleration at both ends, which is also the rest-to-rest
minimum-jerk profile; the septic, zero jerk at both ends too) and the orientation a quaternion slerp
with the same s, i.e. R(s) = R_a exp(s log(R_aᵀ R_b)), the shortest rotation. The
whole reference is sampled once on the simulation grid (``Reference``), so controllers index
arrays in the hot loop and the MPCs can read ahead over their horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


def _cubic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 3 * tau**2 - 2 * tau**3, 6 * tau - 6 * tau**2, 6 - 12 * tau


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t2 = tau**2
    return t2 * tau * (10 - 15 * tau + 6 * t2), 30 * t2 * (1 - tau) ** 2, 60 * tau * (1 - tau) * (1 - 2 * tau)


def _septic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t3 = tau**3
    s = t3 * tau * (35 - 84 * tau + 70 * tau**2 - 20 * t3)
    ds = 140 * t3 * (1 - tau) ** 3
    dds = 420 * tau**2 * (1 - tau) ** 2 * (1 - 2 * tau)
    return s, ds, dds


# name -> s(τ), ds/dτ, d²s/dτ² on [0, 1]; peak |ds/dτ|: cubic 1.5, quintic 1.875, septic 2.1875
TIME_SCALINGS = {"cubic": _cubic, "quintic": _quintic, "minimum_jerk": _quintic, "septic": _septic}


@dataclass(frozen=True)
class Move:
    t_start: float
    duration: float
    p_from: np.ndarray
    p_to: np.ndarray
    R_from: np.ndarray
    rotvec: np.ndarray  # log(R_fromᵀ R_to), in the frame of R_from


@dataclass(frozen=True)
class PosePath:
    """Poses (position, rotation) joined by moves; piecewise, evaluated anywhere in time."""

    moves: tuple[Move, ...]
    p_end: np.ndarray
    R_end: np.ndarray
    duration: float
    time_scaling: str = "quintic"  # a name of TIME_SCALINGS

    @classmethod
    def from_poses(
        cls,
        p0: np.ndarray,
        R0: np.ndarray,
        targets: list[tuple[np.ndarray, np.ndarray, float, float]],
        start_dwell_s: float = 0.0,
        time_scaling: str = "quintic",
    ) -> PosePath:
        """``targets``: (position, rotation, move duration, dwell after arrival) per waypoint;
        ``time_scaling``: the profile of every move (``TIME_SCALINGS``)."""
        if time_scaling not in TIME_SCALINGS:
            raise ValueError(f"time_scaling {time_scaling!r} is not one of {', '.join(TIME_SCALINGS)}")
        moves = []
        t = start_dwell_s
        p_a, R_a = np.asarray(p0, float), np.asarray(R0, float)
        for p_b, R_b, duration, dwell in targets:
            rotvec = Rotation.from_matrix(R_a.T @ R_b).as_rotvec()
            moves.append(Move(t, duration, p_a, np.asarray(p_b, float), R_a, rotvec))
            t += duration + dwell
            p_a, R_a = np.asarray(p_b, float), np.asarray(R_b, float)
        return cls(tuple(moves), p_a, R_a, t, time_scaling)

    def sample(self, times: np.ndarray) -> Reference:
        times = np.asarray(times, float)
        K = len(times)
        pos = np.repeat(self.p_end[None, :], K, axis=0)
        vel = np.zeros((K, 3))
        acc = np.zeros((K, 3))
        rot = np.repeat(self.R_end[None, :, :], K, axis=0)
        omega = np.zeros((K, 3))
        domega = np.zeros((K, 3))
        scaling = TIME_SCALINGS[self.time_scaling]
        first = self.moves[0]
        before = times < first.t_start
        pos[before] = first.p_from
        rot[before] = first.R_from
        for i, mv in enumerate(self.moves):
            t_next = self.moves[i + 1].t_start if i + 1 < len(self.moves) else np.inf
            sel = (times >= mv.t_start) & (times < t_next)
            if not np.any(sel):
                continue
            tau = np.clip((times[sel] - mv.t_start) / mv.duration, 0.0, 1.0)
            moving = (times[sel] - mv.t_start) < mv.duration
            s, ds, dds = scaling(tau)
            ds = np.where(moving, ds / mv.duration, 0.0)
            dds = np.where(moving, dds / mv.duration**2, 0.0)
            delta = mv.p_to - mv.p_from
            pos[sel] = mv.p_from + s[:, None] * delta
            vel[sel] = ds[:, None] * delta
            acc[sel] = dds[:, None] * delta
            rot[sel] = mv.R_from @ Rotation.from_rotvec(s[:, None] * mv.rotvec).as_matrix()
            axis_world = mv.R_from @ mv.rotvec
            omega[sel] = ds[:, None] * axis_world
            domega[sel] = dds[:, None] * axis_world
        return Reference(times, pos, vel, acc, rot, omega, domega)


@dataclass(frozen=True)
class Reference:
    """The desired task-frame motion sampled on the simulation grid (world frame)."""

    t: np.ndarray
    position: np.ndarray  # (K, 3) m
    velocity: np.ndarray  # (K, 3) m/s
    acceleration: np.ndarray  # (K, 3) m/s²
    rotation: np.ndarray  # (K, 3, 3)
    angular_velocity: np.ndarray  # (K, 3) rad/s
    angular_acceleration: np.ndarray  # (K, 3) rad/s²

    def __len__(self) -> int:
        return len(self.t)

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """Unit quaternions, signs made continuous along the path."""
        quat = Rotation.from_matrix(self.rotation).as_quat()
        return make_continuous(quat)


def make_continuous(quat: np.ndarray) -> np.ndarray:
    """Flip quaternion signs so that consecutive samples lie in the same hemisphere."""
    out = quat.copy()
    for k in range(1, len(out)):
        if np.dot(out[k], out[k - 1]) < 0:
            out[k] = -out[k]
    return out


def rpy_to_matrix(rpy: list[float] | np.ndarray) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return Rotation.from_euler("xyz", rpy).as_matrix()
