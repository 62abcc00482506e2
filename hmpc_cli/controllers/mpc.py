"""What both MPCs share: the receding-horizon step around their QP, the fallback plan, the terminal box.

Every tick an MPC moves its nominal on to the present tick (one new last stage), or rolls it out
afresh from the anchor state when the shifted nominal has drifted from it by more than
``reanchor_tolerance_rad`` (or is no longer finite, or ``nominal: fresh`` asks for it every tick);
writes its QP's values along the nominal; solves; and keeps the solved plan. A tick whose QP is not
solved goes on with the previous plan moved on by one stage (``PlanBuffer``), else with the
nominal's command, and is counted (``StepStats``: ``solver_failed``, ``nominal_fallback``). The
phases are timed for the metrics (``nominal``, ``linearization`` where the MPC has one, ``build``,
``solve``).

An MPC subclasses ``RecedingHorizon`` and gives the hooks ``advance_nominal``, ``_nominal_drift``,
``_nominal_finite``, ``_roll_out``, ``_build``, ``_plan_of`` and ``_nominal_first``; its anchor (the
state the plan starts from) is its own: [q; q̇] for the dynamic MPC, (q, q̇) for the kinematic one.
"""

from __future__ import annotations

import time

import numpy as np

from hmpc_cli.controllers.base import StepStats
from hmpc_cli.qp import QpResult, StageQp


def per_joint(value: float | list[float], n: int) -> np.ndarray:
    """A per-joint setting (one value for all, or one per joint) as an array of n values."""
    return np.full(n, float(value)) if np.isscalar(value) else np.asarray(value, dtype=float)


def box_about(lo: np.ndarray, hi: np.ndarray, centre: np.ndarray, tolerance, scale: float = 1.0) -> None:
    """Narrow the bounds [lo, hi] (in place) to [(centre − tolerance) scale, (centre + tolerance) scale]
    where those are tighter: the terminal box about the nominal's last stage (positions, velocities,
    or velocities as the per-tick differences a sparse form bounds, ``scale`` = dt)."""
    np.maximum(lo, (centre - tolerance) * scale, out=lo)
    np.minimum(hi, (centre + tolerance) * scale, out=hi)


def fill_task_jacobians(out: np.ndarray, stack, projected: np.ndarray, full: bool) -> None:
    """A nominal stage's stacked task Jacobians into ``out``: each task's own (``task_jacobians:
    full``) or the nominal's projected J^(j|pre) (``projected``, stacked as the tasks: the paper's)."""
    out[:] = stack.J if full else projected


class PlanBuffer:
    """The last solved plan of an MPC (arrays of N stages each), kept for the fallback of a tick whose
    QP is not solved: the plan moved on by one stage, as long as two or more stages are left."""

    def __init__(self, *shapes: tuple[int, ...]) -> None:
        self.arrays = [np.zeros(shape) for shape in shapes]
        self.left = 0

    def store(self, *values: np.ndarray) -> None:
        for array, value in zip(self.arrays, values):
            array[:] = value
        self.left = len(self.arrays[0])

    def advance(self) -> bool:
        """Move the plan on by one stage; False (and the plan is spent) when fewer than two are left."""
        if self.left < 2:
            self.left = 0
            return False
        for array in self.arrays:
            array[:-1] = array[1:].copy()
        self.left -= 1
        return True

    def first(self) -> tuple[np.ndarray, ...]:
        return tuple(array[0].copy() for array in self.arrays)


def mark_fallback(stats: StepStats, used_plan: bool) -> None:
    stats.solver_failed = True
    stats.nominal_fallback = not used_plan
    stats.status = f"{'fallback_plan' if used_plan else 'fallback_nominal'}:{stats.status}"


class RecedingHorizon:
    """The receding-horizon step (module docstring). ``_linearisation_s``: None for an MPC whose
    nominal has no separate linearisation; else the seconds of it the hooks add up during a tick."""

    _linearisation_s: float | None = None

    def _setup_horizon(self, name: str, config, n: int, dt_s: float, end_index: int, *plan_shapes) -> None:
        warm_up()
        self.name = name
        self.config = config
        self.dt = dt_s
        self.end_index = end_index  # the tick at which the trajectory ends (the terminal box's)
        self.n = n
        self.N = config.horizon
        self.plans = PlanBuffer(*plan_shapes)
        self.last_stats = StepStats()

    def terminal_box_active(self, i: int) -> bool:
        """Whether the horizon from tick i reaches the end of the trajectory (then the last stage is boxed)."""
        return i + self.N >= self.end_index

    def _receding_step(self, i: int, anchor) -> tuple[tuple[np.ndarray, ...], StepStats]:
        """One tick at reference index i from ``anchor``: the first stage of the plan it goes on with
        (the solved plan's, the previous plan's next, or the nominal's), and the tick's stats."""
        t0 = time.perf_counter()
        if self._linearisation_s is not None:
            self._linearisation_s = 0.0
        rolled = self.config.nominal == "fresh"
        if not rolled:
            self.advance_nominal(i)
            # a nominal gone non-finite (NaN drift, or its newest stage) is rolled out afresh as well
            rolled = not (self._nominal_drift(anchor) <= self.config.reanchor_tolerance_rad and self._nominal_finite())
        if rolled:
            self._roll_out(i, anchor)
        t1 = time.perf_counter()
        self._build(i, anchor)
        t2 = time.perf_counter()
        result = self.solver.solve()
        t3 = time.perf_counter()
        stats = StepStats(status=result.status, iterations=result.iterations, solve_time_s=result.solve_time_s)
        stats.nominal_rollout = rolled
        if result.solved:
            self.plans.store(*self._plan_of(result, anchor))
            first = self.plans.first()
        else:
            used_plan = self.plans.advance()
            first = self.plans.first() if used_plan else self._nominal_first()
            mark_fallback(stats, used_plan)
        linearisation = self._linearisation_s
        if linearisation is None:
            stats.timings_s = {"nominal": t1 - t0}
        else:
            stats.timings_s = {"nominal": t1 - t0 - linearisation, "linearization": linearisation}
        stats.timings_s["build"] = t2 - t1
        stats.timings_s["solve"] = t3 - t2
        return first, stats

    # -- the hooks ----------------------------------------------------------------------------------
    def advance_nominal(self, i: int) -> None:
        """Move the nominal on to reference index i (one new last stage per tick)."""
        raise NotImplementedError

    def _nominal_drift(self, anchor) -> float:
        """How far (rad, max over joints) the nominal's present stage is from the anchor's positions."""
        raise NotImplementedError

    def _nominal_finite(self) -> bool:
        raise NotImplementedError

    def _roll_out(self, i: int, anchor) -> None:
        """Roll the nominal out afresh from the anchor at reference index i."""
        raise NotImplementedError

    def _build(self, i: int, anchor) -> None:
        """Write the QP's values for this tick (no solve)."""
        raise NotImplementedError

    def _plan_of(self, result: QpResult, anchor) -> tuple[np.ndarray, ...]:
        """The plan (the arrays ``PlanBuffer`` keeps) of a solved QP."""
        raise NotImplementedError

    def _nominal_first(self) -> tuple[np.ndarray, ...]:
        """The first stage of the nominal, as the plan's (the fallback when no solved plan is left)."""
        raise NotImplementedError


def warm_up() -> None:
    """The MPCs' stage kernels compiled (or loaded from numba's cache) before any timed step."""
    from hmpc_cli import kernels
    from hmpc_cli.controllers import stage_kernels as sk

    def exercise() -> None:
        n, N = 2, 2
        eye = np.eye(n)
        A, B, r, x_next, P, lin = np.zeros((4, 4)), np.zeros((4, 2)), np.zeros(4), np.zeros(4), eye.copy(), np.zeros(n)
        for semi_implicit in (False, True):
            sk.linear_stage(eye, eye, eye, np.ones(n), np.ones(4), np.ones(n), 1e-3, semi_implicit, A, B, r, x_next)
        sk.task_cost(eye, np.ones(n), np.ones(n), np.ones(n), True, np.zeros(n), P, lin)
        qp = StageQp(N, 2 * n, n)
        J, q_nom, residual = np.ones((N + 1, n, n)), np.ones((N + 1, n)), np.zeros((N + 1, n))
        centre, u_centre = np.zeros((N + 1, 2 * n)), np.zeros((N, n))
        for P_N, a_max in ((np.zeros((0, 0)), np.zeros(0)), (np.eye(2), np.ones(n))):
            sk.kinematic_stagewise(
                J, q_nom, residual, np.ones(n), np.zeros(n), True, P_N, np.ones(n), -np.ones(n), np.ones(n),
                np.ones(n), a_max, 0.9, True, 0.1, 0.1, np.zeros(n), np.zeros(n), 1e-3,
                qp.Q, qp.q, qp.r, qp.b, qp.x0, qp.lx, qp.ux, qp.lu, qp.uu, centre, u_centre,
            )  # fmt: skip
        x, u, none = np.zeros((N + 1, 2 * n)), np.zeros((N + 1, n)), np.zeros((0, 0))
        sk.correction_rate_reference(u[:N], u[0], np.ones(n), np.zeros((N, n)))
        for a_max in (np.zeros(0), np.ones(n)):
            sk.acceleration_box(lin, lin, -np.ones(n), np.ones(n), np.ones(n), 0.01, a_max, np.zeros(n), np.zeros(n))
        for nx in (2 * n, 3 * n):
            qp = StageQp(N, nx, n, nx - 2 * n)
            # the correction-rate term (rho) comes with the w-states (its weight is in the rate's), as in use
            rho = np.zeros((N, n)) if nx > 2 * n else none
            for target in (none, np.zeros((N, n))):
                sk.dynamic_stagewise(
                    np.zeros((N + 1, n, n)), u, x, u, 1.0, np.ones(n), np.ones(n), target, rho, np.zeros(2 * n),
                    np.zeros(n), x[1:], x[1:], np.ones(n), np.ones(n), np.ones(n), np.ones(n), np.ones(n), qp.Q, qp.q,
                    qp.r, qp.b, qp.x0, qp.lx, qp.ux, qp.lu, qp.uu, np.zeros((N + 1, nx)),
                )  # fmt: skip

    kernels.warm_up(sk, exercise)
