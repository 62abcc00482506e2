"""The QP data every dense and sparse solver takes (``QpData``: values over fixed patterns) and the
result every solver returns (``QpResult``). The layout is in the package's docstring."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse

INFINITY = 1e9  # a bound at or beyond it is no bound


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
