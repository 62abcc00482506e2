"""Clarabel (interior point, sparse): the adapter, its project defaults and the tolerance helper."""

from __future__ import annotations

import numpy as np
from scipy import sparse

from hmpc_cli.qp.data import QpData, QpResult, _extended_data
from hmpc_cli.qp.registry import require

TIGHT_CLARABEL = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "tol_ktratio": 1e-7}
# Clarabel's iterative refinement of each KKT solve costs about as much as the solve itself on the
# MPCs' QPs, at the same iteration counts (docs/measurements/2026-12-17-structure.md) and, checked
# against a 1e-10 reference and daqp, buys no accuracy there (tests/unit/test_dynamic_mpc.py,
# test_kinematic_mpc.py). A solver setting passed by the caller takes precedence.
CLARABEL_BASE = {"iterative_refinement_enable": False}


def tolerance_settings(tolerance: float) -> dict[str, float]:
    """Clarabel's gap and feasibility tolerances set to ``tolerance`` (its KKT ratio 100 × that)."""
    return {"tol_gap_abs": tolerance, "tol_gap_rel": tolerance, "tol_feas": tolerance, "tol_ktratio": 100 * tolerance}


class Adapter:
    """A = [C_eq; C_in; I; −C_in; −I], b = [u_eq; u_in; ub; −l_in; −lb], cones: zero (eq), nonnegative.

    The equality/inequality split is fixed at the first solve (rows whose l = u then)."""

    @staticmethod
    def tolerance_settings(tolerance: float) -> dict[str, float]:
        return tolerance_settings(tolerance)

    def __init__(self, data: QpData, settings: dict) -> None:
        self.clarabel = require("clarabel")
        self.data = data
        self.user_settings = settings
        self.solver = None

    def _build(self) -> None:
        d = self.data
        E, src = d.extended()
        eq = np.flatnonzero(d.equality_rows)
        ineq = np.concatenate([np.flatnonzero(~d.equality_rows), d.m + np.arange(d.n)])
        self.eq, self.ineq = eq, ineq
        marker = E.copy()
        marker.data = np.arange(1, E.nnz + 1, dtype=float)
        stacked = sparse.vstack([marker[eq], marker[ineq], -marker[ineq]], format="csc")
        stacked.sort_indices()
        self.ext_src = src
        self.src = np.abs(stacked.data).astype(np.int64) - 1
        self.sign = np.sign(stacked.data)
        A = stacked.copy()
        A.data = self._a_values()
        settings = self.clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # tighter than Clarabel's 1e-8 defaults: one more iteration buys ~100x in x (checked against daqp)
        for key, value in {**CLARABEL_BASE, **TIGHT_CLARABEL}.items():
            setattr(settings, key, value)
        for key, value in self.user_settings.items():
            setattr(settings, key, value)
        cones = []
        if eq.size:
            cones.append(self.clarabel.ZeroConeT(int(eq.size)))
        if ineq.size:
            cones.append(self.clarabel.NonnegativeConeT(int(2 * ineq.size)))
        self.solver = self.clarabel.DefaultSolver(d.P.copy(), d.q.copy(), A, self._b(), cones, settings)

    def _a_values(self) -> np.ndarray:
        return self.sign * _extended_data(self.data, self.ext_src)[self.src]

    def _b(self) -> np.ndarray:
        d = self.data
        lo = np.concatenate([d.l, d.lb])
        hi = np.concatenate([d.u, d.ub])
        return np.concatenate([hi[self.eq], hi[self.ineq], -lo[self.ineq]])

    def solve(self) -> QpResult:
        d = self.data
        d.sync_sparse()
        if self.solver is None:
            self._build()
        else:
            eq = self.eq[self.eq < d.m]
            if not d.equality_rows[eq].all():
                return QpResult(None, "EqualityRowsChanged", False, 0, 0.0)  # its cones are fixed: a failed step
            self.solver.update(P=d.P_data.copy(), q=d.q.copy(), A=self._a_values(), b=self._b())
        sol = self.solver.solve()
        status = str(sol.status).split(".")[-1]
        solved = sol.status == self.clarabel.SolverStatus.Solved
        x = np.array(sol.x) if solved else None
        return QpResult(x, status, solved, int(sol.iterations), 0.0)
