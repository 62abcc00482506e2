"""The dynamic MPC's cost model (``DynamicCost``: its weights, tiled and scaled, built once from the
config) and what each tick adds to it (``TickTerms``); the formulations (``dynamic_qp``) are built
from them. The terms are the controller's docstring's (``dynamic_mpc``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hmpc_cli.controllers.mpc import per_joint


@dataclass
class DynamicCost:
    """The dynamic MPC's cost model, built once from its config (``from_config``; the controller's
    docstring gives the terms): the weights per joint or per task row, the per-tick constants tiled
    over the horizon, and the scaled terms (the QP's objective is scaled by 1/dt², ``cost_scale``)."""

    n: int
    N: int
    w: np.ndarray  # Q_e of every stacked task row
    Q_d: np.ndarray  # on the velocity (in the horizon's normalised time by default)
    Q_p: np.ndarray  # on q_s − q̂_s
    Q_u: np.ndarray
    Q_c: np.ndarray  # on the correction's rate (normalised time)
    Q_r: np.ndarray  # Q_t + Q_c: the rate terms' one Hessian
    Q_n: np.ndarray  # on u_k − û_k
    damped_to_nominal: bool
    keep_residual: bool
    cost_scale: float = field(init=False)
    posture_weighted: bool = field(init=False)
    correction_weighted: bool = field(init=False)
    rate_weighted: bool = field(init=False)
    torque_weighted: bool = field(init=False)
    dt: float = 1e-3

    @classmethod
    def from_config(cls, config, n: int, dt_s: float, w: np.ndarray) -> DynamicCost:
        N = config.horizon
        sigma = N * dt_s if config.normalized_time else 1.0
        # the rate terms: Q_t on u_k − u_{k−1}, Q_c on the correction's (u_k − û_k) − (u_{k−1} − û_{k−1}).
        # Together (Q_t + Q_c)‖Δu_k‖² − 2 Q_c ρ_kᵀ Δu_k + const., ρ_k = û_k − û_{k−1} the nominal's own rate:
        # one Hessian (Q_r = Q_t + Q_c) and a linear term (``DynamicMpc.rate_reference``); the
        # correction's rate is read, as Q_d, in the horizon's normalised time (σ d/dt = (σ/dt) Δ per tick)
        Q_c = per_joint(config.correction_rate_weight, n) * (sigma / dt_s) ** 2
        return cls(
            n=n,
            N=N,
            w=w,
            Q_d=per_joint(config.damping_weight, n) * sigma**2,
            Q_p=per_joint(config.nominal_position_weight, n),
            Q_u=per_joint(config.torque_weight, n),
            Q_c=Q_c,
            Q_r=per_joint(config.torque_rate_weight, n) + Q_c,
            Q_n=per_joint(config.nominal_torque_weight, n),
            damped_to_nominal=config.damping_reference == "nominal",
            keep_residual=config.keep_residual,
            dt=dt_s,
        )

    def __post_init__(self) -> None:
        n, N = self.n, self.N
        self.posture_weighted = bool(np.any(self.Q_p))
        self.correction_weighted = bool(np.any(self.Q_c))
        self.rate_weighted = bool(np.any(self.Q_r))
        # the paper's Q_u = 0 and no rate or deviation weight: no torque terms to add
        self.torque_weighted = bool(np.any(self.Q_u) or np.any(self.Q_n) or self.rate_weighted)
        self.P_dq_diag = np.tile(2.0 * self.Q_d, N)
        # the rate term Σ_k (u_k − u_{k−1})ᵀ Q_r (u_k − u_{k−1}), u_{−1} the last applied torque: its
        # Hessian has 4 Q_r on each stage's diagonal (two differences meet there), 2 Q_r on the last
        # stage's (one), and −2 Q_r between neighbours
        rate_diag = np.tile(4.0 * self.Q_r, N)
        rate_diag[-n:] = 2.0 * self.Q_r
        self.P_u_diag = np.tile(2.0 * (self.Q_u + self.Q_n), N) + rate_diag
        self.P_u_off = np.tile(-2.0 * self.Q_r, max(N - 1, 0))  # between u_k and u_{k+1}
        self.sqrt_w2 = np.sqrt(2.0 * self.w)
        self.sqrt_qd2 = np.sqrt(2.0 * self.Q_d)
        self.cost_scale = 1.0 / self.dt**2
        self.sqrt_w2_scaled = self.sqrt_w2 * np.sqrt(self.cost_scale)
        self.P_u_diag_scaled = self.P_u_diag * self.cost_scale
        self.P_u_off_scaled = self.P_u_off * self.cost_scale
        self.Q_u2_scaled = 2.0 * self.Q_u * self.cost_scale
        self.Q_r2_scaled = 2.0 * self.Q_r * self.cost_scale


@dataclass
class TickTerms:
    """What one tick's QP needs beside the cost model and the linearisation: the torque applied at
    the last tick (u_{−1}), the state bounds of stages 1..N (the terminal box on the last when
    active), the velocities Q_d damps towards (None: rest) and the correction-rate term's linear part
    (None: no such term)."""

    tau_prev: np.ndarray
    state_lo: np.ndarray
    state_hi: np.ndarray
    damping_target: np.ndarray | None
    rate_reference: np.ndarray | None
