"""PIQP (proximal interior point, sparse, bounds native): the adapter."""

from __future__ import annotations

import numpy as np
from scipy import sparse

from hmpc_cli.qp.data import QpData, QpResult
from hmpc_cli.qp.registry import require


class Adapter:
    """PIQP (proximal interior point, sparse): C's equality rows as A x = b, the others as
    h_l ≤ G x ≤ h_u, the bounds natively; set up once, then values updated. Its multistage KKT
    solver (``kkt_solver: sparse_multistage``) exploits the stage-wise band of an MPC."""

    def __init__(self, data: QpData, settings: dict) -> None:
        self.piqp = require("piqp")
        self.data = data
        self.settings = {"eps_abs": 1e-9, "eps_rel": 1e-10, **settings}
        self.solver = None

    def _rows(self, rows: np.ndarray) -> tuple[sparse.csc_matrix, np.ndarray]:
        d = self.data
        marker = d.C.copy()
        marker.data = np.arange(1, d.C.nnz + 1, dtype=float)
        sub = sparse.csc_matrix(marker[rows])
        sub.sort_indices()
        return sub, sub.data.astype(np.int64) - 1

    def solve(self) -> QpResult:
        d = self.data
        d.sync_sparse()
        if self.solver is None:
            self.eq = np.flatnonzero(d.equality_rows)
            self.ineq = np.flatnonzero(~d.equality_rows)
            self.A, self.A_src = self._rows(self.eq)
            self.G, self.G_src = self._rows(self.ineq)
            self.A.data = d.C_data[self.A_src]
            self.G.data = d.C_data[self.G_src]
            self.P = d.P.copy()
            solver = self.piqp.SparseSolver()
            for key, value in self.settings.items():
                if key == "kkt_solver":
                    value = getattr(self.piqp.KKTSolver, value)
                setattr(solver.settings, key, value)
            solver.setup(self.P, d.q, self.A, d.u[self.eq], self.G, d.l[self.ineq], d.u[self.ineq], d.lb, d.ub)
            self.solver = solver
        else:
            if not d.equality_rows[self.eq].all():
                return QpResult(None, "EqualityRowsChanged", False, 0, 0.0)  # its cones are fixed: a failed step
            self.P.data[:] = d.P_data
            self.A.data[:] = d.C_data[self.A_src]
            self.G.data[:] = d.C_data[self.G_src]
            self.solver.update(
                P=self.P,
                c=d.q,
                A=self.A,
                b=d.u[self.eq],
                G=self.G,
                h_l=d.l[self.ineq],
                h_u=d.u[self.ineq],
                x_l=d.lb,
                x_u=d.ub,
            )
        status = self.solver.solve()
        res = self.solver.result
        solved = status == self.piqp.PIQP_SOLVED
        x = np.array(res.x) if solved else None
        return QpResult(x, "Solved" if solved else str(status).split(".")[-1], solved, int(res.info.iter), 0.0)
