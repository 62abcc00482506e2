"""Whether a solver takes the settings a scenario gives it (``solver_settings``), checked when the
scenario is loaded, before anything is simulated."""

from __future__ import annotations

import numpy as np
from scipy import sparse

from hmpc_cli.errors import SolverError
from hmpc_cli.qp.data import QpData
from hmpc_cli.qp.registry import QpSolver, adapter_class, available_solvers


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
    """Raise ``SolverError`` saying what is wrong when ``solver`` does not take ``settings``: by the
    adapter's own ``check_settings`` where it has one, else by trying them on a two-variable QP (names
    and values; whether that QP then solves is the experiment's business: max_iter: 2 is a fair
    question). Not checked for a solver that is not installed: that is reported where it is needed."""
    if not settings or solver not in available_solvers():
        return
    adapter = adapter_class(solver)
    if hasattr(adapter, "check_settings"):
        adapter.check_settings(settings)
        return
    try:
        QpSolver(_trial_qp(), solver, **settings).solve()
    except (SolverError, AttributeError, TypeError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SolverError(f"{solver} rejects these settings: {first}") from None
