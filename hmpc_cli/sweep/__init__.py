"""Sweeps: axes expanded into runs, runs executed in worker processes, results summarised.

An axis is ``key=SPEC`` with SPEC one of ``a..b`` (integers, both ends included), ``a..b:step``
(both ends included when the step lands on b), or ``a,b,c`` (a list, any YAML values). Several
axes form a grid (their product) or, with ``zip``, are paired element by element. ``horizon`` is
the shorthand axis for the ``horizon`` of every selected MPC controller.

A sweep lives in ``results/<scenario>/sweeps/<sweep_id>/``: ``sweep.yaml`` (its definition, enough
to resume it), one run directory per point (the layout of ``hmpc run``, each written to a temporary
directory and renamed into place when complete), ``summary.csv`` (one row per run and controller:
the axis values and the metrics.csv columns) and plots of the metrics against each axis.

Modules: ``grid`` (axes, points, jobs, the definition), ``execution`` (workers, the cache, local and
Dask scheduling, resume triage), ``summary`` (summary.csv and the plots). Their public names are
re-exported here.
"""

from hmpc_cli.sweep.execution import (
    CACHE,
    Schedule,
    cache_file,
    check_scheduler,
    clean_partials,
    completed,
    execute_job,
    lock_sweep,
    run_jobs,
    run_jobs_dask,
    simulate_unit,
    triage,
)
from hmpc_cli.sweep.grid import (
    MAX_AXIS_VALUES,
    MAX_POINTS,
    MAX_POINTS_WITHOUT_CONFIRMATION,
    MAX_RUN_NAME,
    Job,
    SweepDefinition,
    definition_from_args,
    fingerprint,
    horizon_controllers,
    is_axis,
    parse_values,
    plan_jobs,
    point_overrides,
    run_name,
    unit_key,
)
from hmpc_cli.sweep.summary import summarise, write_sweep_plots

__all__ = [
    "CACHE",
    "MAX_AXIS_VALUES",
    "MAX_POINTS",
    "MAX_POINTS_WITHOUT_CONFIRMATION",
    "MAX_RUN_NAME",
    "Job",
    "Schedule",
    "SweepDefinition",
    "cache_file",
    "check_scheduler",
    "clean_partials",
    "lock_sweep",
    "completed",
    "definition_from_args",
    "execute_job",
    "fingerprint",
    "horizon_controllers",
    "is_axis",
    "parse_values",
    "plan_jobs",
    "point_overrides",
    "run_jobs",
    "run_jobs_dask",
    "run_name",
    "simulate_unit",
    "summarise",
    "triage",
    "unit_key",
    "write_sweep_plots",
]
