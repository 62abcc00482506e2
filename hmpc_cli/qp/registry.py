"""The solver registry and ``QpSolver``, the one front every controller calls.

Each solver is a module of this package with an ``Adapter`` class (``Adapter(data, settings)``,
``Adapter.solve() -> QpResult``; optionally ``check_settings(settings)`` and
``tolerance_settings(tolerance)``), imported when a solver of that name is first built, so only the
solvers a run uses are loaded. Adding a solver: a module here, its name in ``SOLVERS`` and the
Python module it needs in ``SOLVER_MODULES``.
"""

from __future__ import annotations

import importlib
import time

from hmpc_cli.errors import SolverError
from hmpc_cli.formulations import SOLVERS, STAGE_SOLVERS  # the one table
from hmpc_cli.qp.data import QpData, QpResult
from hmpc_cli.vectors import finite

SOLVER_MODULES = {**{name: name for name in SOLVERS}, "riccati": "numba"}  # what each needs installed
STAGEWISE_SOLVERS = STAGE_SOLVERS  # the solvers of a StageQp (every other takes a QpData)


def adapter_class(solver: str):
    return importlib.import_module(f"hmpc_cli.qp.{solver}").Adapter


class QpSolver:
    """Solve a QP's current values (a ``QpData``, or a ``StageQp`` for the stage-wise solvers) with the
    named solver. ``tolerance``: the solver's accuracy, for the adapters that translate it into their
    settings (``Adapter.tolerance_settings``: Clarabel, riccati); the others keep their own."""

    def __init__(self, data, solver: str = "clarabel", tolerance: float | None = None, **settings) -> None:
        if solver not in SOLVERS:
            raise SolverError(f"solver '{solver}' is not one of {', '.join(SOLVERS)}")
        if (solver in STAGEWISE_SOLVERS) != (not isinstance(data, QpData)):
            raise SolverError(
                f"solver '{solver}' does not take this QP: riccati solves the stage-wise formulation only "
                "(formulation: stagewise), every other solver the sparse or condensed ones"
            )
        self.data = data
        self.name = solver
        adapter = adapter_class(solver)
        if tolerance is not None and hasattr(adapter, "tolerance_settings"):
            settings = {**adapter.tolerance_settings(tolerance), **settings}
        self.settings = settings
        self._impl = adapter(data, settings)

    def solve(self) -> QpResult:
        """The solution of the current values, timed. Never raises for a problem it cannot solve: the
        result then says so (``solved`` False, ``x`` None), and the caller falls back."""
        t0 = time.perf_counter()
        if not self.data.finite():  # a blown-up nominal or state: a failed step, never a solver call on garbage
            return QpResult(None, "NonFiniteData", False, 0, time.perf_counter() - t0)
        result = self._impl.solve()
        result.solve_time_s = time.perf_counter() - t0
        if result.solved and (result.x is None or not finite(result.x)):
            result.solved = False
            result.x = None
            result.status = f"{result.status}:non_finite"
        return result


def available_solvers() -> list[str]:
    """The solvers whose Python modules are installed."""
    found = []
    for name, module in SOLVER_MODULES.items():
        try:
            __import__(module)
            found.append(name)
        except ImportError:
            pass
    return found


def require(module: str):
    """The solver's Python module, or a ``SolverError`` that says how to install it."""
    try:
        return __import__(module)
    except ImportError:
        raise SolverError(
            f"solver '{module}' is not installed; install the optional extra: pip install -e '.[solvers]'"
        ) from None
