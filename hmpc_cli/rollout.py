"""The record of one rollout: plain arrays, no behaviour beyond slicing.

Its own module so that the data's consumers (``metrics``, documented as pure; ``results``;
``snapshots``) import only NumPy through it, not the simulator, Pinocchio and every controller
(``runner`` fills it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Rollout:
    controller: str
    kind: str
    mode: str
    dt: float
    t: np.ndarray
    position_desired: np.ndarray
    position: np.ndarray
    quaternion_desired: np.ndarray
    quaternion: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_command: np.ndarray
    dq_command: np.ndarray
    tau_demanded: np.ndarray
    tau_applied: np.ndarray
    compute_time_s: np.ndarray
    timings_s: dict[str, np.ndarray]  # split of compute_time_s by phase (MPCs: nominal, build, solve)
    q_nominal: np.ndarray  # MPCs: the nominal's next joint position per tick (NaN otherwise)
    iterations: np.ndarray
    solver_failed: np.ndarray
    nominal_fallback: np.ndarray
    nominal_rollout: np.ndarray  # MPCs: ticks whose nominal was rolled out afresh
    status: list[str]
    limits: dict[str, np.ndarray | None] = field(default_factory=dict)
    diverged_at_s: float | None = None
    stopped_at_s: float | None = None  # a rollout cut short by a wall-clock deadline (benchmarks)

    @property
    def steps(self) -> int:
        return len(self.t)

    def truncated(self, k: int) -> Rollout:
        """The first k steps (for a rollout stopped early)."""
        out = {}
        for name, value in self.__dict__.items():
            if name == "timings_s":
                out[name] = {phase: times[:k] for phase, times in value.items()}
            elif isinstance(value, (np.ndarray, list)) and name != "limits":
                out[name] = value[:k]
            else:
                out[name] = value
        return Rollout(**out)
