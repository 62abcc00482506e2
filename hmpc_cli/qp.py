"""The QP layout and the solver boundary (the only module that imports a QP solver).

Every MPC poses its problem as

    minimise ½ xᵀ P x + qᵀ x   subject to   l ≤ C x ≤ u,

rows with l = u being equalities. ``QpData`` fixes the sparsity patterns of P (upper triangle,
CSC) and C (CSC) for the whole run; controllers write new *values* into ``P_data``, ``C_data``,
``q``, ``l`` and ``u`` in place each step, through index maps built once, and never build a sparse
matrix in the loop. A ``QpSolver`` solves the current data:

- ``clarabel`` (default): interior point, sparse; the solver object is built on the first solve
  and then only updated (``presolve_enable = False``), so its KKT pattern is reused.
- ``daqp``: dual active set (dense), optional extra.
- ``quadprog``: Goldfarb–Idnani dual active set, the paper's QuadProg++ algorithm (dense),
  optional extra; it needs P positive definite, so a regularisation of 1e-9 is added to its diagonal.

Only a solved status counts: ``QpResult.solved`` is False for anything else, and then ``x`` must not
be used (the controllers fall back). Infinite bounds are clipped at ±``INFINITY``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from hmpc_cli.errors import SolverError

INFINITY = 1e9
SOLVERS = ("clarabel", "daqp", "quadprog")
TIGHT_CLARABEL = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "tol_ktratio": 1e-7}


def tolerance_settings(tolerance: float) -> dict[str, float]:
    """Clarabel's gap and feasibility tolerances set to ``tolerance`` (its KKT ratio 100 × that)."""
    return {"tol_gap_abs": tolerance, "tol_gap_rel": tolerance, "tol_feas": tolerance, "tol_ktratio": 100 * tolerance}


class QpData:
    """QP values over fixed sparsity patterns. ``P_pattern`` is upper triangular."""

    def __init__(self, P_pattern: sparse.spmatrix, C_pattern: sparse.spmatrix) -> None:
        P = sparse.triu(sparse.csc_matrix(P_pattern), format="csc")
        P.sort_indices()
        C = sparse.csc_matrix(C_pattern)
        C.sort_indices()
        self.P = P
        self.C = C
        self.n = P.shape[0]
        self.m = C.shape[0]
        if C.shape[1] != self.n:
            raise ValueError("P and C disagree on the number of variables")
        self.P_data = P.data  # views: writing into them changes P / C
        self.C_data = C.data
        self.q = np.zeros(self.n)
        self.l = np.full(self.m, -INFINITY)
        self.u = np.full(self.m, INFINITY)

    def positions(self, which: str, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Positions in the data array of P or C of the structural entries (rows, cols), which
        must all be in the pattern. Built once, at setup; O(k log nnz), no dense index matrix."""
        M = self.P if which == "P" else self.C
        entry_cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
        keys = entry_cols.astype(np.int64) * M.shape[0] + M.indices
        query = np.asarray(cols, dtype=np.int64) * M.shape[0] + np.asarray(rows, dtype=np.int64)
        pos = np.searchsorted(keys, query)
        if np.any(pos >= keys.size) or np.any(keys[np.minimum(pos, keys.size - 1)] != query):
            raise ValueError(f"entries outside the sparsity pattern of {which}")
        return pos

    def dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(P full symmetric, q, C, l, u) as dense arrays (tests, dense solvers)."""
        P = self.P.toarray()
        P = P + np.triu(P, 1).T
        return P, self.q.copy(), self.C.toarray(), self.l.copy(), self.u.copy()

    @property
    def equality_rows(self) -> np.ndarray:
        return self.l == self.u


@dataclass
class QpResult:
    x: np.ndarray | None
    status: str
    solved: bool
    iterations: int
    solve_time_s: float


class QpSolver:
    """Solve a ``QpData``'s current values with the named solver."""

    def __init__(self, data: QpData, solver: str = "clarabel", tolerance: float | None = None, **settings) -> None:
        if solver not in SOLVERS:
            raise SolverError(f"solver '{solver}' is not one of {', '.join(SOLVERS)}")
        self.data = data
        self.name = solver
        if tolerance is not None and solver == "clarabel":
            settings = {**tolerance_settings(tolerance), **settings}
        self.settings = settings
        self._impl = {"clarabel": _Clarabel, "daqp": _Daqp, "quadprog": _Quadprog}[solver](data, settings)

    def solve(self) -> QpResult:
        t0 = time.perf_counter()
        d = self.data
        finite = all(np.all(np.isfinite(a)) for a in (d.P_data, d.q, d.C_data, d.l, d.u))
        if not finite:  # a blown-up nominal or state: a failed step, never a solver call on garbage
            return QpResult(None, "NonFiniteData", False, 0, time.perf_counter() - t0)
        result = self._impl.solve()
        result.solve_time_s = time.perf_counter() - t0
        if result.solved and (result.x is None or not np.all(np.isfinite(result.x))):
            result.solved = False
            result.status = f"{result.status}:non_finite"
        return result


def available_solvers() -> list[str]:
    found = []
    for name, module in (("clarabel", "clarabel"), ("daqp", "daqp"), ("quadprog", "quadprog")):
        try:
            __import__(module)
            found.append(name)
        except ImportError:
            pass
    return found


def _require(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise SolverError(
            f"solver '{module}' is not installed; install the optional extra: pip install -e '.[solvers]'"
        ) from None


class _Clarabel:
    """A = [C_eq; C_in; −C_in], b = [u_eq; u_in; −l_in], cones: zero (eq), nonnegative (in).

    The equality/inequality split is fixed at the first solve (rows whose l = u then)."""

    def __init__(self, data: QpData, settings: dict) -> None:
        self.clarabel = _require("clarabel")
        self.data = data
        self.user_settings = settings
        self.solver = None

    def _build(self) -> None:
        d = self.data
        eq = np.flatnonzero(d.equality_rows)
        ineq = np.flatnonzero(~d.equality_rows)
        self.eq, self.ineq = eq, ineq
        marker = d.C.copy()
        marker.data = np.arange(1, d.C.nnz + 1, dtype=float)
        stacked = sparse.vstack([marker[eq], marker[ineq], -marker[ineq]], format="csc")
        stacked.sort_indices()
        self.src = np.abs(stacked.data).astype(np.int64) - 1
        self.sign = np.sign(stacked.data)
        A = stacked.copy()
        A.data = self.sign * d.C_data[self.src]
        settings = self.clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # tighter than Clarabel's 1e-8 defaults: one more iteration buys ~100x in x (checked against daqp)
        for key, value in TIGHT_CLARABEL.items():
            setattr(settings, key, value)
        for key, value in self.user_settings.items():
            setattr(settings, key, value)
        cones = []
        if eq.size:
            cones.append(self.clarabel.ZeroConeT(int(eq.size)))
        if ineq.size:
            cones.append(self.clarabel.NonnegativeConeT(int(2 * ineq.size)))
        self.solver = self.clarabel.DefaultSolver(d.P.copy(), d.q.copy(), A, self._b(), cones, settings)

    def _b(self) -> np.ndarray:
        d = self.data
        return np.concatenate([d.u[self.eq], d.u[self.ineq], -d.l[self.ineq]])

    def solve(self) -> QpResult:
        d = self.data
        if self.solver is None:
            self._build()
        else:
            if not np.array_equal(d.equality_rows[self.eq], np.ones(self.eq.size, bool)):
                raise SolverError("the equality rows of a Clarabel QP changed during the run")
            self.solver.update(P=d.P_data.copy(), q=d.q.copy(), A=self.sign * d.C_data[self.src], b=self._b())
        sol = self.solver.solve()
        status = str(sol.status).split(".")[-1]
        solved = sol.status == self.clarabel.SolverStatus.Solved
        x = np.array(sol.x) if solved else None
        return QpResult(x, status, solved, int(sol.iterations), 0.0)


class _Daqp:
    def __init__(self, data: QpData, settings: dict) -> None:
        self.daqp = _require("daqp")
        self.data = data
        self.settings = settings

    def solve(self) -> QpResult:
        from ctypes import c_int

        P, q, C, lower, upper = self.data.dense()
        sense = np.where(self.data.equality_rows, 5, 0).astype(c_int)
        x, _, exitflag, info = self.daqp.solve(P, q, C, upper, lower, sense, **self.settings)
        solved = exitflag in (1, 2)  # 1 optimal, 2 optimal with soft constraints
        status = {
            1: "Solved",
            2: "Solved",
            -1: "PrimalInfeasible",
            -2: "CyclingDetected",
            -3: "Unbounded",
            -4: "IterationLimit",
            -5: "NonConvex",
            -6: "InitialOverdetermined",
        }.get(exitflag, f"exit{exitflag}")
        return QpResult(np.array(x) if solved else None, status, solved, int(info.get("iterations", 0)), 0.0)


class _Quadprog:
    def __init__(self, data: QpData, settings: dict) -> None:
        self.quadprog = _require("quadprog")
        self.data = data
        self.regularisation = float(settings.get("regularisation", 1e-9))

    def solve(self) -> QpResult:
        P, q, C, lower, upper = self.data.dense()
        eq = self.data.equality_rows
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
