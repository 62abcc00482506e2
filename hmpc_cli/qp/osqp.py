"""OSQP (ADMM, first order, sparse): the adapter and its project defaults."""

from __future__ import annotations

import numpy as np

from hmpc_cli.qp.data import QpData, QpResult, _extended_data
from hmpc_cli.qp.registry import require

OSQP_DEFAULTS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "polishing": False,  # see the module docstring
    "warm_starting": True,
    "verbose": False,
    "max_iter": 20000,
    "adaptive_rho": True,
}


class Adapter:
    """l ≤ [C; I] x ≤ u as OSQP's one constraint block; values updated in place (Px, Ax)."""

    def __init__(self, data: QpData, settings: dict) -> None:
        self.osqp = require("osqp")
        self.data = data
        self.settings = {**OSQP_DEFAULTS, **settings}
        self.solver = None
        E, self.src = data.extended()
        self.E = E

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        return np.concatenate([d.l, d.lb]), np.concatenate([d.u, d.ub])

    def solve(self) -> QpResult:
        d = self.data
        d.sync_sparse()
        Ax = _extended_data(d, self.src)
        lo, hi = self._bounds()
        if np.any(lo > hi):
            # crossed bounds: OSQP's update would refuse them with only a printed error, and its solve
            # then return the previous problem's solution as solved
            return QpResult(None, "PrimalInfeasible", False, 0, 0.0)
        if self.solver is None:
            A = self.E.copy()
            A.data = Ax
            self.solver = self.osqp.OSQP()
            self.solver.setup(d.P.copy(), d.q.copy(), A, lo, hi, **self.settings)
        else:
            self.solver.update(q=d.q, l=lo, u=hi, Px=d.P_data, Ax=Ax)
        res = self.solver.solve(raise_error=False)
        status = str(res.info.status)
        solved = status == "solved"
        x = np.array(res.x) if solved else None
        return QpResult(x, "Solved" if solved else status.replace(" ", "_"), solved, int(res.info.iter), 0.0)
