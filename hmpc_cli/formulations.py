"""Which QP formulations each MPC has, which solvers take each, and what ``auto`` picks: the one
table that config validation (``config._MpcConfig``), the controllers' ``FORMS``, ``hmpc bench`` and
the solver registry read (plain data: importing it loads no solver).

- A QpData (sparse or dense P and C) is taken by every solver of ``QP_SOLVERS``; a StageQp (per-stage
  matrices) by those of ``STAGE_SOLVERS``.
- ``auto``: with ``formulation: auto`` and ``solver: auto``, the controller's dense form below
  ``stagewise_from`` steps of horizon and the stage-wise one from there; ``solver: auto`` then takes
  the form's ``auto`` solver; ``solver: riccati`` alone implies the stage-wise form, a dense solver
  named alone the dense form. The choices come from ``hmpc bench``: since 2026-12-17 the stage-wise
  form from N = 1 for both MPCs (riccati 19-35 % faster than daqp's dense forms at N = 1..20,
  docs/measurements/2026-12-17-calibration.md; before, from N = 20).
"""

from __future__ import annotations

from dataclasses import dataclass

QP_SOLVERS = ("clarabel", "daqp", "quadprog", "osqp", "piqp")
STAGE_SOLVERS = ("riccati",)
SOLVERS = QP_SOLVERS + STAGE_SOLVERS


@dataclass(frozen=True)
class Formulation:
    solvers: tuple[str, ...]  # the solvers that take its QP
    auto: str  # the one ``solver: auto`` picks for it


@dataclass(frozen=True)
class AutoChoice:
    dense: str  # the formulation below ``stagewise_from``
    stagewise_from: int  # horizon (steps) from which the stage-wise form is the faster


FORMULATIONS: dict[str, dict[str, Formulation]] = {
    "dynamic_mpc": {
        "sparse": Formulation(QP_SOLVERS, "clarabel"),
        "condensed": Formulation(QP_SOLVERS, "daqp"),
        "stagewise": Formulation(STAGE_SOLVERS, "riccati"),
    },
    "kinematic_mpc": {
        "sparse": Formulation(QP_SOLVERS, "daqp"),
        "stagewise": Formulation(STAGE_SOLVERS, "riccati"),
    },
}
AUTO: dict[str, AutoChoice] = {
    "kinematic_mpc": AutoChoice("sparse", 1),
    "dynamic_mpc": AutoChoice("condensed", 1),
}


def takes(kind: str, formulation: str, solver: str) -> bool:
    """Whether ``solver`` solves the QP of MPC ``kind`` in ``formulation``."""
    return solver in FORMULATIONS[kind][formulation].solvers
