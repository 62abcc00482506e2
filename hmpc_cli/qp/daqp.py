"""daqp (dual active set, dense): the adapter, with the LAPACK factorisation and the lazy rows."""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from hmpc_cli.errors import SolverError
from hmpc_cli.qp.data import QpData, QpResult
from hmpc_cli.qp.registry import require

DAQP_STATUS = {
    1: "Solved",
    2: "Solved",
    -1: "PrimalInfeasible",
    -2: "CyclingDetected",
    -3: "Unbounded",
    -4: "IterationLimit",
    -5: "NonConvex",
    -6: "InitialOverdetermined",
}
DAQP_ACTIVE, DAQP_LOWER, DAQP_EQUALITY = 1, 2, 5


class Adapter:
    """Dual active set. Bounds as daqp's simple bounds (the first n entries of its bound vectors),
    C's rows general. Warm start: the previous solution's active set (sign of its multipliers,
    moved on by one stage where the QP declares its stages).

    ``factorize``: daqp's own set-up factorises P with unblocked loops (slow for the condensed
    dynamic MPC's dense P); with ``lapack`` P = L Lᵀ is factorised here with LAPACK and
    daqp gets the equivalent least-distance problem min ½‖v‖², v = Lᵀx + L⁻¹q, whose identity
    Hessian it does not factorise (every constraint row then is a row of [I; C] L⁻ᵀ). ``daqp`` hands
    it P as it is. Default: ``lapack`` for a dense C (condensed), ``daqp`` otherwise (the kinematic
    MPC's banded P, whose own factorisation is the cheaper there: docs/measurements/2026-12-17-structure.md).

    ``lazy_rows`` (default: with ``lapack``): C's inequality rows enter only when needed — the QP is
    solved with the bounds, the equalities and the rows active at the previous tick; any other row the
    solution violates (beyond ``primal_tol``) is added and the QP solved again, until none is. The
    result is the optimum of the full QP (it is optimal for a relaxation and feasible for the full
    problem); the state-limit rows of the condensed MPC, rarely active, then cost one matrix-vector
    product instead of a 240×120 triangular solve per tick."""

    MAX_ROUNDS = 20

    def __init__(self, data: QpData, settings: dict) -> None:
        self.daqp = require("daqp")
        self.data = data
        settings = dict(settings)
        self.warm_start = bool(settings.pop("warm_start", True))
        self.factorize = settings.pop("factorize", "lapack" if data.C_full else "daqp")
        if self.factorize not in ("lapack", "daqp"):
            raise SolverError(f"daqp factorize must be 'lapack' or 'daqp' (got {self.factorize!r})")
        self.lazy = bool(settings.pop("lazy_rows", self.factorize == "lapack"))
        self.regularisation = float(settings.pop("regularisation", 1e-12))
        self.settings = settings
        self.primal_tol = float(settings.get("primal_tol", 1e-6))
        self.lam: np.ndarray | None = None  # over [bounds; all rows of C]
        self.identity = np.eye(data.n)
        self.zeros = np.zeros(data.n)
        self._M: np.ndarray | None = None  # R⁻¹ and the rows of C times it (``_factor``, ``_problem``)

    def _sense(self, rows: np.ndarray, equality: np.ndarray, lam: np.ndarray | None) -> np.ndarray:
        """daqp's sense of [bounds; C's ``rows``]: equalities, and the active set of the multipliers
        ``lam`` over [bounds; all rows of C] (a warm start; None: cold)."""
        n = self.data.n
        sense = np.zeros(n + rows.size, dtype=np.intc)  # C int, as daqp's sense
        if lam is not None:
            lam = np.concatenate([lam[:n], lam[n + rows]]) if rows.size else lam[:n]
            sense[lam > 0] = DAQP_ACTIVE
            sense[lam < 0] = DAQP_ACTIVE | DAQP_LOWER
        if rows.size:
            sense[n:][equality[rows]] = DAQP_EQUALITY
        return sense

    def _factor(self) -> np.ndarray:
        """R⁻¹ of P = RᵀR (LAPACK), P regularised only if it is not numerically positive definite.
        Computed in place in the first n rows of the buffer that then holds the constraint rows
        daqp gets (``_problem``): P = L Lᵀ in the transposed (Fortran-ordered) view of those rows, L⁻¹
        over it, and read row-wise that is L⁻ᵀ = R⁻¹ — no copy, no allocation."""
        d = self.data
        n = d.n
        if self._M is None:
            self._M = np.empty((n + d.m, n))
        H = d.hessian_dense()
        R_inv = self._M[:n]
        for attempt in range(2):
            R_inv[:] = H  # P is symmetric: its rows are the columns of the transposed view
            if attempt:
                R_inv.flat[:: n + 1] += max(self.regularisation * np.trace(H) / n, 1e-12)
            _, info = lapack.dpotrf(R_inv.T, lower=1, overwrite_a=1, clean=1)
            if info == 0:
                break
        else:
            raise np.linalg.LinAlgError("P is not positive definite")
        _, info = lapack.dtrtri(R_inv.T, lower=1, overwrite_c=1)
        if info != 0:
            raise np.linalg.LinAlgError("singular Cholesky factor")
        return R_inv

    def _problem(self, rows: np.ndarray, R_inv: np.ndarray | None):
        """(H, f, A, upper, lower, recover) of the problem daqp is given for C's ``rows``."""
        d = self.data
        A = d.constraints_dense()[rows]
        if R_inv is None:
            upper = np.concatenate([d.ub, d.u[rows]])
            lower = np.concatenate([d.lb, d.l[rows]])
            return d.hessian_dense(), d.q, A, upper, lower, lambda x: x
        x_shift = R_inv @ (R_inv.T @ d.q)  # = P⁻¹ q;  x = R⁻¹ v − P⁻¹ q
        M = self._M[: d.n + rows.size]  # its first n rows are R⁻¹ (``_factor``)
        if rows.size:
            np.matmul(A, R_inv, out=M[d.n :])
            A_shift = A @ x_shift
            upper = np.concatenate([d.ub + x_shift, d.u[rows] + A_shift])
            lower = np.concatenate([d.lb + x_shift, d.l[rows] + A_shift])
        else:  # the usual case: no row of C active
            upper, lower = d.ub + x_shift, d.lb + x_shift
        return self.identity, self.zeros, M, upper, lower, lambda v: R_inv @ v - x_shift

    def _initial_rows(self, equality: np.ndarray, lam: np.ndarray | None) -> np.ndarray:
        d = self.data
        if not self.lazy:
            return np.arange(d.m)
        keep = equality if lam is None else equality | (lam[d.n :] != 0)
        return np.flatnonzero(keep)

    def solve(self) -> QpResult:
        d = self.data
        # the bookkeeping first, then the factorisation: LAPACK's kernels evict numpy's code from
        # the caches, and every small operation after them pays for it (~3x on this machine)
        equality = d.equality_rows
        # the previous tick's multipliers, moved on by a stage where the QP declares its stages
        previous = self.lam if self.lam is None or d.shift is None else self.lam[d.shift]
        rows = self._initial_rows(equality, previous)
        start = previous if self.warm_start else None
        sense = self._sense(rows, equality, start)
        try:
            R_inv = self._factor() if self.factorize == "lapack" else None
        except np.linalg.LinAlgError:
            return QpResult(None, "NotPositiveDefinite", False, 0, 0.0)
        iterations = 0
        Cx = None
        for _ in range(self.MAX_ROUNDS):
            Cx = None
            H, f, A, upper, lower, recover = self._problem(rows, R_inv)
            v, _, exitflag, info = self.daqp.solve(H, f, A, upper, lower, sense, **self.settings)
            iterations += int(info.get("iterations", 0))
            if start is not None and exitflag not in (1, 2):  # an active set it cannot start from: cold
                v, _, exitflag, info = self.daqp.solve(
                    H, f, A, upper, lower, self._sense(rows, equality, None), **self.settings
                )
                iterations += int(info.get("iterations", 0))
            if exitflag not in (1, 2):  # 1 optimal, 2 optimal with soft constraints
                break
            x = recover(v)
            lam = np.zeros(d.n + d.m)
            lam[: d.n] = info["lam"][: d.n]
            if rows.size:
                lam[d.n + rows] = info["lam"][d.n :]
            self.lam = lam
            if rows.size == d.m:
                break
            Cx = d.constraints_dense() @ x
            violation = np.maximum(Cx - d.u, d.l - Cx)
            if rows.size:
                violation[rows] = 0.0  # the rows given: daqp's own tolerance holds them
            if violation.max() <= self.primal_tol:
                break
            rows = np.union1d(rows, np.flatnonzero(violation > self.primal_tol))
            start = lam if self.warm_start else None  # this tick's own solution, unshifted
            sense = self._sense(rows, equality, start)
        else:
            exitflag = -4  # rows still violated after MAX_ROUNDS: count it as an iteration limit
        solved = exitflag in (1, 2)
        if not solved:
            self.lam = None
        status = DAQP_STATUS.get(exitflag, f"exit{exitflag}")
        result = QpResult(x if solved else None, status, solved, iterations, 0.0)
        if solved and Cx is not None:
            result.Cx = Cx
        return result
