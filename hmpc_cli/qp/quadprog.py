"""quadprog (Goldfarb–Idnani dual active set, dense; the paper's QuadProg++ algorithm): the adapter."""

from __future__ import annotations

import numpy as np

from hmpc_cli.errors import SolverError
from hmpc_cli.qp.data import INFINITY, QpData, QpResult
from hmpc_cli.qp.registry import require


class Adapter:
    @staticmethod
    def check_settings(settings: dict) -> None:
        unknown = set(settings) - {"regularisation"}
        if unknown:
            raise SolverError(f"quadprog has no setting {', '.join(sorted(unknown))} (it takes: regularisation)")
        value = settings.get("regularisation", 1e-9)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
            raise SolverError(f"quadprog rejects these settings: regularisation must be a number >= 0 (got {value!r})")

    def __init__(self, data: QpData, settings: dict) -> None:
        self.quadprog = require("quadprog")
        self.data = data
        self.regularisation = float(settings.get("regularisation", 1e-9))

    def solve(self) -> QpResult:
        P, q, C, lower, upper = self.data.dense()
        eq = np.concatenate([self.data.equality_rows, np.zeros(self.data.n, bool)])
        finite_l = ~eq & (lower > -INFINITY)
        finite_u = ~eq & (upper < INFINITY)
        # quadprog: min ½xᵀGx − aᵀx  s.t.  Mᵀx ≥ b, the first meq rows equalities
        M = np.vstack([C[eq], C[finite_l], -C[finite_u]])
        b = np.concatenate([upper[eq], lower[finite_l], -upper[finite_u]])
        G = P + self.regularisation * np.eye(P.shape[0])
        try:
            x, *_, iterations, _, _ = self.quadprog.solve_qp(G, -q, M.T, b, int(eq.sum()))
        except ValueError as exc:  # quadprog raises ValueError for infeasible / not PD
            status = "PrimalInfeasible" if "inconsistent" in str(exc) else "NumericalError"
            return QpResult(None, status, False, 0, 0.0)
        return QpResult(np.asarray(x), "Solved", True, int(np.sum(iterations)), 0.0)
