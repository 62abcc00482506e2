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


MAX_ITERATIONS = 10_000_000  # an iteration limit beyond it is a typo (10**23 overflowed Clarabel's integer)


def check_ranges(settings: dict) -> None:
    """The ranges every solver shares, by the words of the setting's name: an iteration count (a word
    "iter", "iters" or "iterations": ``max_iter``, ``iter_limit``) a whole number in [1,
    ``MAX_ITERATIONS``], a tolerance (a word with "tol", or a name starting with "eps") and a time
    limit positive; every number finite. Before issue 30, ``max_iter: -5`` crashed Clarabel and OSQP
    with tracebacks, and piqp and daqp took ``-1`` silently and failed every QP."""
    import math

    for key, value in settings.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        words = key.lower().split("_")
        if not math.isfinite(value):
            raise SolverError(f"{key}: {value} is not a finite number")
        if any(word in ("iter", "iters", "iterations") for word in words):
            if float(value) != int(value) or not 1 <= value <= MAX_ITERATIONS:
                raise SolverError(f"{key}: {value:g} must be a whole number from 1 to {MAX_ITERATIONS:,}")
        elif (any("tol" in word for word in words) or words[0].startswith("eps") or "time" in words) and value <= 0:
            raise SolverError(f"{key}: {value:g} must be positive")


def check_solver_settings(solver: str, settings: dict) -> None:
    """Raise ``SolverError`` saying what is wrong when ``solver`` does not take ``settings``: by the
    adapter's own ``check_settings`` where it has one, else by trying them on a two-variable QP (names
    and values; whether that QP then solves is the experiment's business: max_iter: 2 is a fair
    question). Not checked for a solver that is not installed: that is reported where it is needed."""
    if not settings:
        return
    check_ranges(settings)
    if solver not in available_solvers():
        return
    adapter = adapter_class(solver)
    if hasattr(adapter, "check_settings"):
        adapter.check_settings(settings)
        return
    try:
        QpSolver(_trial_qp(), solver, **settings).solve()
    except Exception as exc:  # noqa: BLE001 - whatever a solver raises on settings it refuses is one line
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SolverError(f"{solver} rejects these settings: {first}") from None
