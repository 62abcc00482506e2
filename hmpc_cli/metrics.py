"""Summary figures of a rollout (pure functions). Column names are stable; see ``METRIC_COLUMNS``.

- ``accumulated_*_error``: the paper's err = Σ_k ‖e_k‖₂ over all steps (Fig. 4a), in m and rad.
- ``rms_*`` / ``max_*``: root-mean-square and maximum of ‖e_k‖₂.
- ``max_torque_ratio``: max over steps and joints of |demanded τ| / limit (> 1: the actuator clipped).
- ``saturated_steps``: steps where any joint's demanded torque exceeded its limit.
- ``max_velocity_ratio``: max |measured q̇| / limit; ``max_command_velocity_ratio`` the same for the
  commanded joint velocity of a position-controlled robot (empty for torque control).
- ``velocity_fault``: a real controller would have stopped the robot (either ratio > 1);
  ``first_fault_s`` when.
- ``max_acceleration_ratio``: max |q̈| / acceleration limit, q̈ the finite difference of the measured q̇
  (empty when the robot has no acceleration limits).
- Smoothness of the applied torque (what a drive sees; Δτ_k = τ_k − τ_{k−1}, each joint over its
  limit): ``torque_step_mean_ratio`` the mean over ticks of maxⱼ |Δτ_k,j| / limitⱼ,
  ``torque_step_max_ratio`` its maximum; ``chatter_share`` the share of ticks where some joint's
  torque step reverses sign with both steps above ``CHATTER_STEP_RATIO`` of its limit (bang-bang
  ringing at the sampling rate: 1.0; a smooth signal: 0); ``torque_at_limit_share`` the share of ticks
  where some joint's *demanded* torque is at least ``AT_LIMIT_RATIO`` of its limit (the plan rides
  its limits).
- Oscillation at any period (chatter_share sees only reversals from one tick to the next):
  ``torque_hf_ratio`` per joint the RMS over the run of the applied τ/limit minus its centred
  ``HF_WINDOW``-tick moving average (what is left is the content above ~1/(window dt): ~40 Hz at
  1 kHz), max over joints (a ±limit square wave at 100 Hz: ~0.9; a slow ramp or a single step: ~0);
  ``torque_hf_peak_ratio`` the same RMS over the worst 1 s of the run (a burst the whole run dilutes);
  ``torque_limit_share`` the share of ticks where some joint's *applied* |τ| is at least
  ``LIMIT_SHARE_RATIO`` of its limit (a limit cycle between the limits sits there half the time).
- ``acceleration_chatter_share``: the same reversal test on the measured joint acceleration (the
  finite difference of q̇, each step over 10 % of the acceleration limit, or of the run's largest
  |q̈| on that joint when the robot has none): joints that buzz.
- ``compute_time_*_ms``: the controller's compute() per step; ``deadline_misses``: steps over dt.
- ``solver_failures``, ``nominal_fallback_steps``: QP steps not solved (each one's command is the last
  solved plan moved on by a stage), and those of them with no plan left, which sent the nominal's command.
- ``{nominal,linearization,build,solve}_time_{median,p99}_ms``: the MPCs' split of the compute
  time (nominal rollout, dynamics linearisation, QP build, QP solve; empty for controllers without
  a QP); ``solver_iterations_median``;
  ``nominal_rollouts``: ticks whose nominal was rolled out afresh (the rest were shifted).
- ``diverged_at_s``: when the simulation was stopped because the state blew up (empty if never).
"""

from __future__ import annotations

import numpy as np

from hmpc_cli.rollout import Rollout

METRIC_COLUMNS = [
    "controller",
    "kind",
    "mode",
    "steps",
    "duration_s",
    "accumulated_position_error_m",
    "accumulated_orientation_error_rad",
    "rms_position_error_m",
    "rms_orientation_error_rad",
    "max_position_error_m",
    "max_orientation_error_rad",
    "max_torque_ratio",
    "saturated_steps",
    "max_velocity_ratio",
    "max_command_velocity_ratio",
    "velocity_fault",
    "first_fault_s",
    "max_acceleration_ratio",
    "torque_step_mean_ratio",
    "torque_step_max_ratio",
    "chatter_share",
    "torque_at_limit_share",
    "torque_hf_ratio",
    "torque_hf_peak_ratio",
    "torque_limit_share",
    "acceleration_chatter_share",
    "compute_time_median_ms",
    "compute_time_p99_ms",
    "compute_time_max_ms",
    "deadline_misses",
    "solver_failures",
    "nominal_fallback_steps",
    "nominal_time_median_ms",
    "nominal_time_p99_ms",
    "linearization_time_median_ms",
    "linearization_time_p99_ms",
    "build_time_median_ms",
    "build_time_p99_ms",
    "solve_time_median_ms",
    "solve_time_p99_ms",
    "solver_iterations_median",
    "nominal_rollouts",
    "diverged_at_s",
]
PHASES = ("nominal", "linearization", "build", "solve")
CHATTER_STEP_RATIO = 0.1  # a torque step counts towards chatter above this share of the limit
AT_LIMIT_RATIO = 0.999
HF_WINDOW = 25  # ticks of the centred moving average that torque_hf_ratio subtracts (odd: centred)
HF_PEAK_SPAN_S = 1.0  # the stretch of torque_hf_peak_ratio, in seconds
LIMIT_SHARE_RATIO = 0.99


def step_ratios(signal: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """|x_k − x_{k−1}| / scale per tick k ≥ 1 and joint ((K − 1) × n)."""
    return np.abs(np.diff(signal, axis=0)) / scale


def chatter_share(signal: np.ndarray, scale: np.ndarray, ratio: float = CHATTER_STEP_RATIO) -> float:
    """Share of ticks at which some joint's step reverses sign with both steps above ``ratio`` ×
    ``scale`` (of the K − 2 ticks that have a step before and after; NaN when there are none)."""
    if len(signal) < 3:
        return float("nan")
    steps = np.diff(signal, axis=0) / scale
    before, after = steps[:-1], steps[1:]
    reversal = (before * after < 0) & (np.abs(before) > ratio) & (np.abs(after) > ratio)
    return float(reversal.any(axis=1).mean())


def _moving_sums(x: np.ndarray, window: int) -> np.ndarray:
    """Σ of x over ticks j .. j + window − 1, for every j (rows) and column."""
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    return c[window:] - c[:-window]


def high_frequency_residual(signal: np.ndarray, scale: np.ndarray, window: int = HF_WINDOW) -> np.ndarray:
    """signal/scale minus its centred ``window``-tick moving average, over the ticks where the whole
    window lies inside the run (a linear signal is its own centred average: a ramp leaves 0; what is
    left is the content above about 1 / (window dt))."""
    x = np.asarray(signal, dtype=float) / scale
    if len(x) < window:
        return np.zeros((0, x.shape[1]))
    mean = _moving_sums(x, window) / window  # the mean of ticks j .. j + window − 1
    half = window // 2
    return x[half : half + len(mean)] - mean


def high_frequency_ratio(signal: np.ndarray, scale: np.ndarray, window: int = HF_WINDOW) -> float:
    """Max over joints of the RMS of ``high_frequency_residual`` over the run (NaN when the run is
    shorter than the window)."""
    residual = high_frequency_residual(signal, scale, window)
    if not len(residual):
        return float("nan")
    return float(np.sqrt(np.mean(residual**2, axis=0)).max())


def peak_high_frequency_ratio(signal: np.ndarray, scale: np.ndarray, span: int, window: int = HF_WINDOW) -> float:
    """The same RMS over the worst ``span``-tick stretch of the run (max over joints and stretches):
    a burst of oscillation that the whole run's RMS would dilute (NaN when the run is too short)."""
    residual = high_frequency_residual(signal, scale, window)
    if len(residual) < span:
        return float("nan")
    return float(np.sqrt(_moving_sums(residual**2, span).max() / span))


def limit_share(signal: np.ndarray, scale: np.ndarray, ratio: float = LIMIT_SHARE_RATIO) -> float:
    """Share of ticks where some joint's |signal| is at least ``ratio`` × ``scale``."""
    return _nan_if_empty((np.abs(signal) >= ratio * scale).any(axis=1), np.mean)


def smoothness(r: Rollout) -> dict:
    """The torque and acceleration smoothness figures (see the module docstring)."""
    limit = r.limits["torque_nm"]
    out = {
        "torque_step_mean_ratio": float("nan"),
        "torque_step_max_ratio": float("nan"),
        "chatter_share": chatter_share(r.tau_applied, limit),
        "torque_at_limit_share": limit_share(r.tau_demanded, limit, AT_LIMIT_RATIO),
        "torque_hf_ratio": high_frequency_ratio(r.tau_applied, limit),
        "torque_hf_peak_ratio": peak_high_frequency_ratio(r.tau_applied, limit, int(round(HF_PEAK_SPAN_S / r.dt))),
        "torque_limit_share": limit_share(r.tau_applied, limit),
        "acceleration_chatter_share": float("nan"),
    }
    if r.steps > 1:
        per_tick = step_ratios(r.tau_applied, limit).max(axis=1)
        out["torque_step_mean_ratio"] = float(per_tick.mean())
        out["torque_step_max_ratio"] = float(per_tick.max())
    if r.steps > 3:
        ddq = np.diff(r.dq, axis=0) / r.dt
        accel = r.limits.get("acceleration_rad_s2")
        if accel is None:
            accel = np.abs(ddq).max(axis=0)
        out["acceleration_chatter_share"] = chatter_share(ddq, np.where(accel > 0, accel, 1.0))
    return out


def _nan_if_empty(values: np.ndarray, fn) -> float:
    return float(fn(values)) if values.size else float("nan")


def compute_metrics(r: Rollout) -> dict:
    lim = r.limits
    pos_norm = np.linalg.norm(r.position_error, axis=1)
    ori_norm = np.linalg.norm(r.orientation_error, axis=1)
    torque_ratio = np.abs(r.tau_demanded) / lim["torque_nm"]
    velocity_ratio = np.abs(r.dq) / lim["velocity_rad_s"]
    measured_over = velocity_ratio.max(axis=1) if r.steps else np.zeros(0)
    if r.mode == "position" and r.steps:
        command_ratio = np.abs(r.dq_command) / lim["velocity_rad_s"]
        command_over = np.nanmax(command_ratio, axis=1)
        max_command = float(np.nanmax(command_over))
    else:
        command_over = np.zeros_like(measured_over)
        max_command = float("nan")
    fault_steps = np.flatnonzero((measured_over > 1.0) | (command_over > 1.0))
    accel = lim.get("acceleration_rad_s2")
    if accel is not None and r.steps > 1:
        ddq = np.diff(r.dq, axis=0) / r.dt
        max_accel = float((np.abs(ddq) / accel).max())
    else:
        max_accel = float("nan")
    ct_ms = r.compute_time_s * 1e3
    return {
        "controller": r.controller,
        "kind": r.kind,
        "mode": r.mode,
        "steps": r.steps,
        "duration_s": r.steps * r.dt,
        "accumulated_position_error_m": float(pos_norm.sum()),
        "accumulated_orientation_error_rad": float(ori_norm.sum()),
        "rms_position_error_m": _nan_if_empty(pos_norm, lambda v: np.sqrt(np.mean(v**2))),
        "rms_orientation_error_rad": _nan_if_empty(ori_norm, lambda v: np.sqrt(np.mean(v**2))),
        "max_position_error_m": _nan_if_empty(pos_norm, np.max),
        "max_orientation_error_rad": _nan_if_empty(ori_norm, np.max),
        "max_torque_ratio": _nan_if_empty(torque_ratio, np.max),
        "saturated_steps": int((torque_ratio > 1.0 + 1e-12).any(axis=1).sum()),
        "max_velocity_ratio": _nan_if_empty(velocity_ratio, np.max),
        "max_command_velocity_ratio": max_command,
        "velocity_fault": bool(fault_steps.size),
        "first_fault_s": float(r.t[fault_steps[0]]) if fault_steps.size else float("nan"),
        "max_acceleration_ratio": max_accel,
        **smoothness(r),
        "compute_time_median_ms": _nan_if_empty(ct_ms, np.median),
        "compute_time_p99_ms": _nan_if_empty(ct_ms, lambda v: np.percentile(v, 99)),
        "compute_time_max_ms": _nan_if_empty(ct_ms, np.max),
        "deadline_misses": int((r.compute_time_s > r.dt).sum()),
        "solver_failures": int(r.solver_failed.sum()),
        "nominal_fallback_steps": int(r.nominal_fallback.sum()),
        **_phase_times(r),
        "solver_iterations_median": float(np.median(r.iterations)) if "solve" in r.timings_s else float("nan"),
        "nominal_rollouts": int(r.nominal_rollout.sum()),
        "diverged_at_s": float(r.diverged_at_s) if r.diverged_at_s is not None else float("nan"),
    }


def _phase_times(r: Rollout) -> dict:
    out = {}
    for phase in PHASES:
        ms = r.timings_s.get(phase, np.zeros(0)) * 1e3
        out[f"{phase}_time_median_ms"] = _nan_if_empty(ms, np.median)
        out[f"{phase}_time_p99_ms"] = _nan_if_empty(ms, lambda v: np.percentile(v, 99))
    return out


def accumulated_errors(r: Rollout) -> tuple[np.ndarray, np.ndarray]:
    """Running Σ‖e‖ of the position and orientation tasks over time (Fig. 4a)."""
    return (np.cumsum(np.linalg.norm(r.position_error, axis=1)), np.cumsum(np.linalg.norm(r.orientation_error, axis=1)))
