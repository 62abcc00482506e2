"""The QP layout and the solver boundary (the only package that imports a QP solver).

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
- ``riccati``: hmpc's own stage-wise interior point (``hmpc_cli.qp.riccati``: one Riccati recursion per
  iteration, time linear in the horizon); it takes a ``StageQp`` (the MPCs' ``stagewise``
  formulation) instead of a ``QpData``, and its solution is [x_1..x_N, u_0..u_{N−1}].

Only a solved status counts: ``QpResult.solved`` is False for anything else, and then ``x`` is None
(the controllers fall back); a solve never raises for a problem it cannot solve. Infinite bounds are
clipped at ±``INFINITY``.

Modules: ``data`` (``QpData``, ``QpResult``), ``stage`` (``StageQp``), ``registry`` (``QpSolver``,
the solver names), ``settings`` (the check of a scenario's ``solver_settings``), and one module per
solver with its ``Adapter``: ``clarabel``, ``daqp``, ``quadprog``, ``osqp``, ``piqp``, ``riccati``
(+ its compiled ``riccati_kernels``).
"""

from hmpc_cli.qp.data import INFINITY, QpData, QpResult
from hmpc_cli.qp.registry import SOLVERS, STAGEWISE_SOLVERS, QpSolver, available_solvers
from hmpc_cli.qp.settings import check_solver_settings
from hmpc_cli.qp.stage import StageQp

__all__ = [
    "INFINITY",
    "SOLVERS",
    "STAGEWISE_SOLVERS",
    "QpData",
    "QpResult",
    "QpSolver",
    "StageQp",
    "available_solvers",
    "check_solver_settings",
]
