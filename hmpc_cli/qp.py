"""The QP layout and the solver boundary (the only module that imports a QP solver).

Every MPC poses its problem as

    minimise ½ xᵀ P x + qᵀ x   subject to   l ≤ C x ≤ u,   lb ≤ x ≤ ub,

rows of C with l = u being equalities, and the bounds on the variables kept apart from C (the
active-set and proximal solvers treat them natively, far cheaper than general rows). ``QpData``
fixes the sparsity patterns of P (upper triangle, CSC) and C (CSC) for the whole run; controllers
write new *values* into ``P_data``, ``C_data``, ``q``, ``l``, ``u``, ``lb`` and ``ub`` in place each
step, through index maps built once, and never build a sparse matrix in the loop. A pattern that is
full (every entry structural) also has a dense view (``C_dense``) over the same memory; a condensed
formulation hands its dense matrices over by reference instead (``set_hessian_dense``,
``set_constraints_dense``: windows into its own buffers), copied into the sparse data only when a
sparse solver asks. A ``QpSolver`` solves the current data:

- ``clarabel`` (default): interior point, sparse; the solver object is built on the first solve
  and then only updated (``presolve_enable = False``), so its KKT pattern is reused.
- ``daqp``: dual active set (dense), optional extra; bounds as daqp's simple bounds, warm-started
  from the previous solve's active set (a warm start it refuses is retried cold).
- ``quadprog``: Goldfarb–Idnani dual active set, the paper's QuadProg++ algorithm (dense),
  optional extra; it needs P positive definite, so a regularisation of 1e-9 is added to its diagonal.
  No warm start (as the paper's pipeline).
- ``osqp``: ADMM (first order, sparse), optional extra; set up once, then values updated, warm-started
  from the previous solution; tolerances 1e-7 by default. Not polished by default: OSQP 1.0 prints
  "Polishing not needed" on stdout at every solve without an active constraint, whatever ``verbose``
  says (osqp/osqp issue 785), and stdout is the run directory's line; ``{polishing: true}`` in
  ``solver_settings`` turns it on.
- ``piqp``: PIQP (proximal interior point, sparse, bounds native), optional extra; set up once,
  then values updated.
- ``riccati``: hmpc's own stage-wise interior point (``hmpc_cli.riccati``: one Riccati recursion per
  iteration, time linear in the horizon); it takes a ``StageQp`` (the MPCs' ``stagewise``
  formulation) instead of a ``QpData``, and its solution is [x_1..x_N, u_0..u_{N−1}].

Only a solved status counts: ``QpResult.solved`` is False for anything else, and then ``x`` must not
be used (the controllers fall back). Infinite bounds are clipped at ±``INFINITY``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.linalg import lapack

from hmpc_cli.errors import SolverError

INFINITY = 1e9
SOLVERS = ("clarabel", "daqp", "quadprog", "osqp", "piqp", "riccati")
SOLVER_MODULES = {**{name: name for name in SOLVERS}, "riccati": "numba"}
STAGEWISE_SOLVERS = ("riccati",)  # the solvers of a StageQp (every other takes a QpData)
RICCATI_SETTINGS = ("max_iter", "warm_start")
TIGHT_CLARABEL = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9, "tol_ktratio": 1e-7}
# Clarabel's iterative refinement of each KKT solve costs as much as the solve itself on the MPCs'
# QPs (time per iteration 0.20 -> 0.11 ms for the sparse dynamic MPC at N = 10, 0.058 -> 0.038 ms for
# the kinematic one, same iteration counts) and, checked against a 1e-10 reference and daqp, buys
# no accuracy there (tests/unit/test_dynamic_mpc.py, test_kinematic_mpc.py). A solver setting
# passed by the caller takes precedence.
CLARABEL_BASE = {"iterative_refinement_enable": False}


def tolerance_settings(tolerance: float) -> dict[str, float]:
    """Clarabel's gap and feasibility tolerances set to ``tolerance`` (its KKT ratio 100 × that)."""
    return {"tol_gap_abs": tolerance, "tol_gap_rel": tolerance, "tol_feas": tolerance, "tol_ktratio": 100 * tolerance}


class QpData:
    """QP values over fixed sparsity patterns. ``P_pattern`` is upper triangular (or is made so)."""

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
        self.lb = np.full(self.n, -INFINITY)
        self.ub = np.full(self.n, INFINITY)
        # dense images (for the dense solvers), filled on demand through flat index maps
        self._P_rows, self._P_cols = _entries(P)
        self._C_rows, self._C_cols = _entries(C)
        self.P_flat = self._P_rows * self.n + self._P_cols
        self.P_flat_t = self._P_cols * self.n + self._P_rows
        self._C_flat = self._C_rows * self.n + self._C_cols
        self._P_dense = np.zeros((self.n, self.n))
        self.C_full = C.nnz == self.m * self.n
        # a full CSC pattern's data is the matrix in column-major order: a dense view, no copy
        self.C_dense = self.C_data.reshape(self.n, self.m).T if self.C_full else None
        self._C_dense = self.C_dense if self.C_full else np.zeros((self.m, self.n))
        self._P_dense_ref: np.ndarray | None = None
        self._P_data_stale = False
        self._C_data_stale = False
        self._ones_n = np.ones(self.n)
        self._ones_m = np.ones(self.m)
        self._ones_P = np.ones(self.P_data.size)
        self._ones_C = np.ones(self.C_data.size)
        # warm starts across ticks: for each constraint of this tick ([bounds; rows of C]), the
        # constraint of the previous tick it continues (stage s+1 then is stage s now), or −1
        self.shift: np.ndarray | None = None

    def set_stage_shift(self, bound_blocks: list[tuple[int, int, int]], row_blocks: list[tuple[int, int, int]]) -> None:
        """Declare stage-wise blocks (offset, stages, width) of the bounds and of C's rows: entry
        offset + s·width + j continues offset + (s+1)·width + j of the previous tick; the last stage
        continues itself. Entries outside every block continue themselves."""
        shift = np.arange(self.n + self.m)
        for base, blocks in ((0, bound_blocks), (self.n, row_blocks)):
            for offset, stages, width in blocks:
                s = np.minimum(np.arange(stages) + 1, stages - 1)
                idx = base + offset + (s[:, None] * width + np.arange(width)).ravel()
                shift[base + offset : base + offset + stages * width] = idx
        self.shift = shift

    def set_hessian_dense(self, P: np.ndarray) -> None:
        """Set P from a dense symmetric matrix (a condensed formulation), held by reference until the
        next call: the dense solvers take it as it is; ``P_data`` is filled from it only when a
        sparse solver asks (``sync_sparse``)."""
        self._P_dense_ref = P
        self._P_data_stale = True

    def set_constraints_dense(self, C: np.ndarray) -> None:
        """Set a full pattern's C from a dense matrix (any strides: a window into a larger buffer,
        say), held by reference like ``set_hessian_dense``: the dense solvers read it as it is;
        ``C_data`` (and ``C_dense``, its view) are filled from it only when a sparse solver asks."""
        if not self.C_full:
            raise ValueError("a dense C needs a full pattern")
        self._C_dense = C
        self._C_data_stale = C is not self.C_dense

    def sync_sparse(self) -> None:
        """Bring ``P_data`` and ``C_data`` up to date with the dense matrices set by
        ``set_hessian_dense`` and ``set_constraints_dense``."""
        if self._P_data_stale:
            self.P_data[:] = self._P_dense_ref[self._P_rows, self._P_cols]
            self._P_data_stale = False
        if self._C_data_stale:
            self.C_dense[:] = self._C_dense
            self._C_data_stale = False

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

    def finite(self) -> bool:
        """Whether every value of the QP is finite. A sum is finite only if every term is (the
        bounds' INFINITY stays far from overflow; a sum that overflows has terms near 1e308, garbage
        as well); the sums are products with vectors of ones (BLAS: any strides, as a dense matrix
        set by reference may be a window into a larger buffer; no overflow warnings; a one is never
        skipped as a zero may be)."""
        n_ones, m_ones = self._ones_n, self._ones_m
        P = self._P_dense_ref
        P_rows = P @ n_ones if P is not None else None
        C_rows = self._C_dense @ n_ones if self.C_full else None
        total = n_ones @ ((P_rows + self.q) if P_rows is not None else self.q) + n_ones @ (self.lb + self.ub)
        total += m_ones @ ((C_rows + self.l) if C_rows is not None else self.l) + m_ones @ self.u
        if P is None:
            total += self._ones_P @ self.P_data
        if not self.C_full:
            total += self._ones_C @ self.C_data
        return math.isfinite(total)

    # -- dense images ------------------------------------------------------------------------------
    def hessian_dense(self) -> np.ndarray:
        """P, full symmetric (the matrix set by ``set_hessian_dense``, else a buffer owned by the data
        and overwritten by the next call)."""
        if self._P_dense_ref is not None:
            return self._P_dense_ref
        out = self._P_dense
        out.flat[self.P_flat_t] = self.P_data
        out.flat[self.P_flat] = self.P_data
        return out

    def constraints_dense(self) -> np.ndarray:
        """C dense, in a buffer owned by the data (the view itself for a full pattern, or the matrix
        set by ``set_constraints_dense``)."""
        if not self.C_full:
            self._C_dense.flat[self._C_flat] = self.C_data
        return self._C_dense

    def hessian_times(self, x: np.ndarray) -> np.ndarray:
        """The full symmetric P times x (from the upper triangle)."""
        return self.P @ x + self.P.T @ x - self.P.diagonal() * x

    def constraints_times(self, x: np.ndarray) -> np.ndarray:
        return self._C_dense @ x if self.C_full else self.C @ x

    def dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(P full symmetric, q, [C; I], [l; lb], [u; ub]) as dense copies (tests, checks)."""
        C = np.vstack([self.constraints_dense(), np.eye(self.n)])
        return (
            self.hessian_dense().copy(),
            self.q.copy(),
            C,
            np.concatenate([self.l, self.lb]),
            np.concatenate([self.u, self.ub]),
        )

    def extended(self) -> tuple[sparse.csc_matrix, np.ndarray]:
        """The pattern of [C; I] (CSC) and, per entry, its source: an index into ``C_data``, or −1
        for the identity's ones. The sparse solvers see the bounds as these rows."""
        marker = self.C.copy()
        marker.data = np.arange(1, self.C.nnz + 1, dtype=float)
        ident = sparse.identity(self.n, format="csc") * -1.0
        E = sparse.vstack([marker, ident], format="csc")
        E.sort_indices()
        src = np.where(E.data > 0, E.data - 1, -1).astype(np.int64)
        return E, src

    @property
    def equality_rows(self) -> np.ndarray:
        return self.l == self.u


def _entries(M: sparse.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr)).astype(np.int64)
    return M.indices.astype(np.int64), cols


def _extended_data(data: QpData, src: np.ndarray) -> np.ndarray:
    out = np.ones(src.size)
    from_C = src >= 0
    out[from_C] = data.C_data[src[from_C]]
    return out


@dataclass
class QpResult:
    x: np.ndarray | None
    status: str
    solved: bool
    iterations: int
    solve_time_s: float
    Cx: np.ndarray | None = None  # C x, where the solver computed it anyway (else None)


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
        if (solver in STAGEWISE_SOLVERS) != (not isinstance(data, QpData)):
            raise SolverError(
                f"solver '{solver}' does not take this QP: riccati solves the stage-wise formulation only "
                "(formulation: stagewise), every other solver the sparse or condensed ones"
            )
        if solver == "riccati":
            settings = {**({"tolerance": tolerance} if tolerance is not None else {}), **settings}
        impl = {
            "riccati": _Riccati,
            "clarabel": _Clarabel,
            "daqp": _Daqp,
            "quadprog": _Quadprog,
            "osqp": _Osqp,
            "piqp": _Piqp,
        }
        self._impl = impl[solver](data, settings)

    def solve(self) -> QpResult:
        t0 = time.perf_counter()
        d = self.data
        if not d.finite():  # a blown-up nominal or state: a failed step, never a solver call on garbage
            return QpResult(None, "NonFiniteData", False, 0, time.perf_counter() - t0)
        result = self._impl.solve()
        result.solve_time_s = time.perf_counter() - t0
        if result.solved and (result.x is None or not np.isfinite(result.x).all()):
            result.solved = False
            result.status = f"{result.status}:non_finite"
        return result


def _trial_qp() -> QpData:
    """A two-variable QP with a row and bounds: what a solver's settings are tried on."""
    d = QpData(sparse.identity(2, format="csc"), sparse.csc_matrix(np.ones((1, 2))))
    d.P_data[:] = 1.0
    d.C_data[:] = 1.0
    d.q[:] = [1.0, -1.0]
    d.l[:], d.u[:] = -1.0, 1.0
    d.lb[:], d.ub[:] = -2.0, 2.0
    return d


def check_solver_settings(solver: str, settings: dict) -> None:
    """Raise ``SolverError`` saying what is wrong when ``solver`` does not take ``settings`` (names
    and values, tried on a two-variable QP). Not checked for a solver that is not installed: that
    is reported where the solver is needed."""
    if not settings or solver not in available_solvers():
        return
    if solver == "riccati":
        unknown = set(settings) - set(RICCATI_SETTINGS)
        if unknown:
            raise SolverError(
                f"riccati has no setting {', '.join(sorted(unknown))} (it takes: {', '.join(RICCATI_SETTINGS)})"
            )
        max_iter = settings.get("max_iter", 1)
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise SolverError(f"riccati rejects these settings: max_iter must be a positive integer (got {max_iter!r})")
        if not isinstance(settings.get("warm_start", True), bool):
            raise SolverError("riccati rejects these settings: warm_start must be true or false")
        return
    if solver == "quadprog" and set(settings) - {"regularisation"}:
        unknown = ", ".join(sorted(set(settings) - {"regularisation"}))
        raise SolverError(f"quadprog has no setting {unknown} (it takes: regularisation)")
    try:  # whether it then solves is the experiment's business (max_iter: 2 is a fair question)
        QpSolver(_trial_qp(), solver, **settings).solve()
    except (SolverError, AttributeError, TypeError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SolverError(f"{solver} rejects these settings: {first}") from None


def available_solvers() -> list[str]:
    found = []
    for name, module in SOLVER_MODULES.items():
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


class _Riccati:
    """``hmpc_cli.riccati.RiccatiSolver`` on a ``StageQp``; x = [x_1..x_N, u_0..u_{N−1}]."""

    def __init__(self, data, settings: dict) -> None:
        _require("numba")
        from hmpc_cli.riccati import RiccatiSolver, warm_up

        warm_up()  # compiled (or loaded from the cache) now, not in the first timed step
        self.solver = RiccatiSolver(data, **settings)

    def solve(self) -> QpResult:
        status, solved, iterations = self.solver.solve()
        x = np.concatenate([self.solver.x.reshape(-1), self.solver.u.reshape(-1)]) if solved else None
        return QpResult(x, status, solved, iterations, 0.0)


class _Clarabel:
    """A = [C_eq; C_in; I; −C_in; −I], b = [u_eq; u_in; ub; −l_in; −lb], cones: zero (eq), nonnegative.

    The equality/inequality split is fixed at the first solve (rows whose l = u then)."""

    def __init__(self, data: QpData, settings: dict) -> None:
        self.clarabel = _require("clarabel")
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
                raise SolverError("the equality rows of a Clarabel QP changed during the run")
            self.solver.update(P=d.P_data.copy(), q=d.q.copy(), A=self._a_values(), b=self._b())
        sol = self.solver.solve()
        status = str(sol.status).split(".")[-1]
        solved = sol.status == self.clarabel.SolverStatus.Solved
        x = np.array(sol.x) if solved else None
        return QpResult(x, status, solved, int(sol.iterations), 0.0)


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


class _Daqp:
    """Dual active set. Bounds as daqp's simple bounds (the first n entries of its bound vectors),
    C's rows general. Warm start: the previous solution's active set (sign of its multipliers,
    moved on by one stage where the QP declares its stages).

    ``factorize``: daqp's own set-up factorises P with unblocked loops (~1 ms for the condensed
    dynamic MPC's dense P at n = 120); with ``lapack`` P = L Lᵀ is factorised here with LAPACK and
    daqp gets the equivalent least-distance problem min ½‖v‖², v = Lᵀx + L⁻¹q, whose identity
    Hessian it does not factorise (every constraint row then is a row of [I; C] L⁻ᵀ). ``daqp`` hands
    it P as it is. Default: ``lapack`` for a dense C (condensed), ``daqp`` otherwise (the kinematic
    MPC's banded P: 0.20 ms median solve at N = 20 against 0.37 ms through LAPACK).

    ``lazy_rows`` (default: with ``lapack``): C's inequality rows enter only when needed — the QP is
    solved with the bounds, the equalities and the rows active at the previous tick; any other row the
    solution violates (beyond ``primal_tol``) is added and the QP solved again, until none is. The
    result is the optimum of the full QP (it is optimal for a relaxation and feasible for the full
    problem); the state-limit rows of the condensed MPC, rarely active, then cost one matrix-vector
    product instead of a 240×120 triangular solve per tick."""

    MAX_ROUNDS = 20

    def __init__(self, data: QpData, settings: dict) -> None:
        self.daqp = _require("daqp")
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


class _Quadprog:
    def __init__(self, data: QpData, settings: dict) -> None:
        self.quadprog = _require("quadprog")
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


OSQP_DEFAULTS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "polishing": False,  # see the module docstring
    "warm_starting": True,
    "verbose": False,
    "max_iter": 20000,
    "adaptive_rho": True,
}


class _Osqp:
    """l ≤ [C; I] x ≤ u as OSQP's one constraint block; values updated in place (Px, Ax)."""

    def __init__(self, data: QpData, settings: dict) -> None:
        self.osqp = _require("osqp")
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


class _Piqp:
    """PIQP (proximal interior point, sparse): C's equality rows as A x = b, the others as
    h_l ≤ G x ≤ h_u, the bounds natively; set up once, then values updated. Its multistage KKT
    solver (``kkt_solver: sparse_multistage``) exploits the stage-wise band of an MPC."""

    def __init__(self, data: QpData, settings: dict) -> None:
        self.piqp = _require("piqp")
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
                raise SolverError("the equality rows of a PIQP problem changed during the run")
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
