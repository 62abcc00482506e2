"""``hmpc bench``: per-step compute time of the MPCs, closed loop, across formulations, solvers and
horizons, with the baseline controllers' step time measured in the same run.

One *combination* is (scenario, controller, formulation, solver, horizon); each runs the scenario
closed loop for ``duration_s`` simulated seconds (or until its wall-clock budget is spent: the row
says how many steps it timed) in this process, one after the other, so that every figure of a table
comes from the same machine state. Formulations:

- ``sparse``: the MPC's banded form (the kinematic MPC's only form; the dynamic MPC's stage-wise
  equalities);
- ``condensed``: the dynamic MPC's dense form, states eliminated (eq. 20–23);
- ``paper``: the paper-style pipeline — the condensed form (dynamic MPC), quadprog (Goldfarb–Idnani,
  as QuadProg++), and the nominal and its linearisation recomputed from the measured state at every
  step (``nominal: fresh``). Its solver is always quadprog.

The scaling exponent b of each (scenario, controller, formulation, solver) is the least-squares fit
of log(median step time) = a + b log(N) over the horizons N ≥ ``SCALING_MIN_HORIZON`` (a point timed
on fewer steps than asked, its budget spent, is kept and the fit marked ``partial``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hmpc_cli.calibration import measure, measure_mix
from hmpc_cli.config import ScenarioConfig
from hmpc_cli.errors import ConfigError, SolverError
from hmpc_cli.formulations import FORMULATIONS as _TABLE
from hmpc_cli.scenario import load_scenario

DEFAULT_CONFIGS = ("configs/payload.yaml", "configs/singularity.yaml")
DEFAULT_CONTROLLERS = ("kinematic_mpc", "dynamic_mpc")
PEER = "crocoddyl_mpc"  # -c crocoddyl_mpc: Crocoddyl's nonlinear MPC (the optional extra) at every --horizon
DEFAULT_HORIZONS = (1, 5, 10, 20, 40)
# every MPC formulation of the table (formulations.FORMULATIONS) and the paper's set-up
FORMULATIONS = (*dict.fromkeys(f for forms in _TABLE.values() for f in forms), "paper")
MPC_KINDS = ("kinematic_mpc", "dynamic_mpc")
BASELINE_KINDS = ("osc", "hierarchical_ik", "qp_osc")  # one step: no horizon, no formulation
SCALING_MIN_HORIZON = 5
PHASES = ("nominal", "linearization", "build", "solve")

COLUMNS = [
    "scenario",
    "controller",
    "kind",
    "formulation",
    "solver",
    "horizon",
    "steps",
    "median_ms",
    "p90_ms",
    "p99_ms",
    "max_ms",
    *[f"{phase}_median_ms" for phase in PHASES],
    *[f"{phase}_p99_ms" for phase in PHASES],
    "iterations_median",
    "nominal_rollouts",
    "solver_failures",
    "median_vs_osc",
    "accumulated_position_error_m",
    "accumulated_orientation_error_rad",
    "stopped_early",
    "wall_s",
]
SCALING_COLUMNS = [
    "scenario",
    "controller",
    "formulation",
    "solver",
    "horizons",
    "exponent",
    "median_ms_at_max_horizon",
    "partial",
]


@dataclass
class BenchJob:
    scenario: str
    config_path: Path
    controller: str
    kind: str
    formulation: str  # "sparse", "condensed", "paper", or "-" for a baseline
    solver: str  # or "-"
    horizon: int | None
    overrides: list[str] = field(default_factory=list)
    config: ScenarioConfig | None = None


def _split(values: list[str] | None, default: tuple, option: str) -> list[str]:
    from hmpc_cli.overrides import split_names

    return split_names(values, option) or list(default)


def parse_horizons(spec: str | None) -> list[int]:
    from hmpc_cli.overrides import parse_values

    if spec is None:
        return list(DEFAULT_HORIZONS)
    if ".." in spec or "," in spec:
        values = parse_values("--horizon", spec)
    else:
        from hmpc_cli import yamlio

        values = [yamlio.loads(spec)]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in values):
        raise ConfigError(f"--horizon: '{spec}' must be whole numbers ≥ 1")
    return sorted(set(values))


def plan_bench(
    config_paths: list[Path],
    controllers: list[str] | None,
    horizons: list[int],
    solvers: list[str] | None,
    formulations: list[str] | None,
    duration_s: float | None,
    overrides: list[str],
    baselines: bool = True,
) -> list[BenchJob]:
    """Every combination, each config validated (so nothing runs when any is wrong)."""
    from hmpc_cli.formulations import AUTO, SOLVERS, takes
    from hmpc_cli.formulations import FORMULATIONS as FORMS_OF
    from hmpc_cli.qp import available_solvers

    installed = available_solvers()
    formulations = _split(formulations, FORMULATIONS, "--formulation")
    for f in formulations:
        if f not in FORMULATIONS:
            raise ConfigError(f"--formulation: '{f}' is not one of {', '.join(FORMULATIONS)}")
    if solvers:
        solvers = _split(solvers, (), "--solver")
        for s in solvers:
            if s not in SOLVERS:
                raise ConfigError(f"--solver: '{s}' is not one of {', '.join(SOLVERS)}")
            if s not in installed:
                raise SolverError(f"--solver: '{s}' is not installed; pip install -e '.[solvers]'")
    else:
        solvers = installed
    if "paper" in formulations and "quadprog" not in installed:
        raise SolverError("--formulation paper needs quadprog; pip install -e '.[solvers]'")
    wanted = _split(controllers, DEFAULT_CONTROLLERS, "--controller")
    jobs: list[BenchJob] = []
    found: set[str] = set()
    for path in config_paths:
        base = load_scenario(path, overrides)
        names = [n for n, c in base.controllers.items() if n in wanted and c.kind in MPC_KINDS]
        names = [n for n in names if n != PEER]
        found.update(names)
        if not names:
            continue
        extra = list(overrides) + ([f"simulation.duration_s={duration_s}"] if duration_s is not None else [])
        if baselines:  # the scenario's own baselines, and an OSC (default settings) where it has none
            baseline = [(n, c.kind) for n, c in base.controllers.items() if c.kind in BASELINE_KINDS]
            add_osc = [] if any(kind == "osc" for _, kind in baseline) else ["controllers.osc={}"]
            for name, kind in baseline + ([("osc", "osc")] if add_osc else []):
                jobs.append(BenchJob(base.name, Path(path), name, kind, "-", "-", None, extra + add_osc))
        if PEER in wanted:  # Crocoddyl's nonlinear MPC at every horizon, added where the scenario has none
            found.add(PEER)
            add = [] if PEER in base.controllers else [f"controllers.{PEER}={{kind: crocoddyl_mpc}}"]
            for N in horizons:
                o = [*extra, *add, f"controllers.{PEER}.horizon={N}"]
                jobs.append(BenchJob(base.name, Path(path), PEER, PEER, "nonlinear", "box_fddp", N, o))
        for name in names:
            kind = base.controllers[name].kind
            for formulation in formulations:
                # the paper's: the controller's dense form, quadprog, the nominal rolled out every tick
                form = AUTO[kind].dense if formulation == "paper" else formulation
                if form not in FORMS_OF[kind]:
                    continue
                combos = ["quadprog"] if formulation == "paper" else [s for s in solvers if takes(kind, form, s)]
                for solver in combos:
                    for N in horizons:
                        o = [f"controllers.{name}.horizon={N}", f"controllers.{name}.solver={solver}"]
                        if formulation == "paper":
                            o.append(f"controllers.{name}.nominal=fresh")
                        o.append(f"controllers.{name}.formulation={form}")
                        jobs.append(BenchJob(base.name, Path(path), name, kind, formulation, solver, N, extra + o))
    # an explicit --controller must exist somewhere; the default pair runs wherever it is defined
    missing = [c for c in wanted if c not in found] if controllers or not found else []
    if missing:
        raise ConfigError(
            f"--controller: {', '.join(missing)} is in none of {', '.join(str(p) for p in config_paths)} "
            f"(MPC controllers only; {PEER}: Crocoddyl's, added to each scenario)"
        )
    for job in jobs:
        job.config = load_scenario(job.config_path, job.overrides)
    return jobs


def run_job(job: BenchJob, budget_s: float) -> dict:
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    t0 = time.perf_counter()
    rollout = simulate(job.config, job.controller, deadline_s=t0 + budget_s)
    wall = time.perf_counter() - t0
    metrics = compute_metrics(rollout)
    ms = rollout.compute_time_s * 1e3
    row = {
        "scenario": job.scenario,
        "controller": job.controller,
        "kind": job.kind,
        "formulation": job.formulation,
        "solver": job.solver,
        "horizon": job.horizon if job.horizon is not None else "",
        "steps": rollout.steps,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "iterations_median": float(np.median(rollout.iterations)),
        "nominal_rollouts": int(rollout.nominal_rollout.sum()),
        "solver_failures": int(rollout.solver_failed.sum()),
        "accumulated_position_error_m": metrics["accumulated_position_error_m"],
        "accumulated_orientation_error_rad": metrics["accumulated_orientation_error_rad"],
        "stopped_early": rollout.stopped_at_s is not None or rollout.diverged_at_s is not None,
        "wall_s": wall,
    }
    for phase in PHASES:
        values = rollout.timings_s.get(phase)
        ok = values is not None and np.isfinite(values).any()
        row[f"{phase}_median_ms"] = float(np.nanmedian(values) * 1e3) if ok else math.nan
        row[f"{phase}_p99_ms"] = float(np.nanpercentile(values, 99) * 1e3) if ok else math.nan
    return row


def calibration(steps: int = 5000, mix: bool = False) -> dict:
    """A calibration row (``hmpc_cli.calibration``): the machine's speed and jitter, timed ``steps``
    times; ``mix``: the step's own mix (``calibration_mix``) instead of the BLAS reference."""
    machine = measure_mix(steps) if mix else measure(steps)
    row = {c: math.nan for c in COLUMNS}
    row.update(
        scenario="-",
        controller="calibration_mix" if mix else "calibration",
        kind="calibration",
        formulation="-",
        solver="-",
        horizon="",
        steps=steps,
        **{key: machine[key] for key in ("median_ms", "p90_ms", "p99_ms", "max_ms", "wall_s")},
        stopped_early=False,
    )
    return row


def run_bench(jobs: list[BenchJob], budget_s: float, advance: Callable[[BenchJob], None] | None = None) -> list[dict]:
    """Every job timed, interleaved: the baselines first, then each horizon's combinations one after
    the other (so that two solvers at one N are timed minutes apart, not a whole sweep apart, on a
    machine whose speed drifts); the rows come back in the planned order."""
    order = sorted(range(len(jobs)), key=lambda j: (jobs[j].horizon or 0, j))
    timed: dict[int, dict] = {}
    first = [calibration(), calibration(2000, mix=True)]
    for j in order:
        if advance is not None:
            advance(jobs[j])
        timed[j] = run_job(jobs[j], budget_s)
    rows = [*first, *(timed[j] for j in range(len(jobs)))]
    # again at the end: the machine may have changed during the run
    rows += [calibration(), calibration(2000, mix=True)]
    osc = {r["scenario"]: r["median_ms"] for r in rows if r["kind"] == "osc"}
    for r in rows:
        r["median_vs_osc"] = r["median_ms"] / osc[r["scenario"]] if r["scenario"] in osc else math.nan
    return rows


def scaling(rows: list[dict]) -> list[dict]:
    """The exponent b of median ∝ N^b per (scenario, controller, formulation, solver)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["horizon"] != "" and r["horizon"] >= SCALING_MIN_HORIZON and r["solver_failures"] < r["steps"]:
            groups.setdefault((r["scenario"], r["controller"], r["formulation"], r["solver"]), []).append(r)
    out = []
    for (scenario, controller, formulation, solver), group in groups.items():
        if len(group) < 2:
            continue
        N = np.array([g["horizon"] for g in group], float)
        t = np.array([g["median_ms"] for g in group], float)
        exponent = float(np.polyfit(np.log(N), np.log(t), 1)[0])
        out.append(
            {
                "scenario": scenario,
                "controller": controller,
                "formulation": formulation,
                "solver": solver,
                "horizons": " ".join(str(int(n)) for n in N),
                "exponent": exponent,
                "median_ms_at_max_horizon": float(t[np.argmax(N)]),
                # some point timed on fewer steps than asked (its wall-clock budget ran out)
                "partial": any(bool(g["stopped_early"]) for g in group),
            }
        )
    return out


def write_csv(path: Path, rows: list[dict], columns: list[str]) -> None:
    import pandas as pd

    pd.DataFrame(rows, columns=columns).to_csv(path, index=False, float_format="%.6g")


def write_outputs(out: Path, rows: list[dict], scale: list[dict]) -> list[Path]:
    """``out`` (the table), ``<stem>_scaling.csv`` and ``<stem>.png``, each written to a temporary
    name first and renamed, so a failure leaves nothing half-written; existing files are refused
    before anything runs (``check_outputs``)."""
    targets = output_paths(out)
    tmp = [p.with_name(f".partial-{p.name}") for p in targets]
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_csv(tmp[0], rows, COLUMNS)
        write_csv(tmp[1], scale, SCALING_COLUMNS)
        plot(tmp[2], rows)
        for t, p in zip(tmp, targets):
            t.rename(p)
    finally:
        for t in tmp:
            t.unlink(missing_ok=True)
    return targets


def output_paths(out: Path) -> list[Path]:
    return [out, out.with_name(f"{out.stem}_scaling.csv"), out.with_name(f"{out.stem}.png")]


def check_outputs(out: Path) -> None:
    if out.suffix != ".csv":
        raise ConfigError(f"--out: '{out}' must end in .csv")
    existing = [str(p) for p in output_paths(out) if p.exists()]
    if existing:
        raise ConfigError(f"--out: {', '.join(existing)} already exists (an earlier bench is never overwritten)")


def prepare_outputs(out: Path) -> list[Path]:
    """Check ``--out`` before anything is timed: a new .csv in a folder that is (made and) writable.
    Returns the folders it made (for the caller to remove if the bench does not complete)."""
    from hmpc_cli.results import check_writable, make_folders, remove_empty

    check_outputs(out)
    made = make_folders(out.parent, "--out")
    try:
        check_writable(out.parent, option="--out")
    except BaseException:
        remove_empty(made)
        raise
    return made


def plot(path: Path, rows: list[dict]) -> None:
    from hmpc_cli.plots import pyplot

    plt = pyplot()

    mpc = [r for r in rows if r["horizon"] != ""]
    scenarios = sorted({(r["scenario"], r["controller"]) for r in mpc})
    fig, axes = plt.subplots(1, max(1, len(scenarios)), figsize=(6 * max(1, len(scenarios)), 4.5), squeeze=False)
    for ax, (scenario, controller) in zip(axes[0], scenarios):
        group = [r for r in mpc if r["scenario"] == scenario and r["controller"] == controller]
        for key in sorted({(r["formulation"], r["solver"]) for r in group}):
            same = [r for r in group if (r["formulation"], r["solver"]) == key]
            pts = sorted((r["horizon"], r["median_ms"], r["p99_ms"]) for r in same)
            N, med, p99 = zip(*pts)
            (line,) = ax.plot(N, med, "o-", label=f"{key[0]} / {key[1]}")
            ax.plot(N, p99, ":", color=line.get_color(), alpha=0.6)
        for r in rows:
            if r["scenario"] == scenario and r["kind"] in BASELINE_KINDS:
                ax.axhline(r["median_ms"], color="grey", lw=0.8, ls="--")
                ax.text(ax.get_xlim()[0], r["median_ms"], f" {r['controller']}", fontsize=7, va="bottom", color="grey")
        ax.axhline(1.0, color="red", lw=1.0, label="1 ms (1 kHz)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("horizon N")
        ax.set_ylabel("step time [ms] (median; dotted: p99)")
        ax.set_title(f"{scenario}: {controller}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)


@dataclass
class BenchPlan:
    """``hmpc bench``'s combinations, checked and planned, and where its table goes."""

    out: Path
    jobs: list[BenchJob]
    budget_s: float
    made: list[Path]  # the folders planning made for ``out``: removed again if the bench fails


def plan_to(
    out,
    config_paths,
    controllers,
    horizon: str | None,
    solvers,
    formulations,
    duration_s: float | None,
    budget_s: float,
    overrides: list[str],
    results_dir: str | Path = "results",
) -> BenchPlan:
    """Check the times and plan every combination (``out`` default ``<results_dir>/bench/<time>.csv``);
    nothing runs yet, and on an error no folder this call made is left."""
    from hmpc_cli.results import remove_empty, results_root

    if duration_s is not None and not (math.isfinite(duration_s) and duration_s >= 0):
        raise ConfigError(f"--duration: expected seconds ≥ 0 (got {duration_s})")
    if not (math.isfinite(budget_s) and budget_s > 0):
        raise ConfigError(f"--budget: expected positive seconds (got {budget_s})")
    paths = config_paths or [Path(p) for p in DEFAULT_CONFIGS]
    out = Path(out) if out else results_root(results_dir) / "bench" / f"{time.strftime('%Y%m%d-%H%M%S')}.csv"
    made = prepare_outputs(out)
    try:
        jobs = plan_bench(
            paths, controllers, parse_horizons(horizon), solvers, formulations, duration_s or None, overrides
        )
    except BaseException:
        remove_empty(made)
        raise
    return BenchPlan(out, jobs, budget_s, made)


def execute(plan: BenchPlan, advance: Callable[[BenchJob], None] | None = None) -> tuple[list[dict], list[dict]]:
    """Run a planned bench and write its table, scaling fit and plot to ``plan.out``: (rows, scale)."""
    from hmpc_cli.errors import OutputError
    from hmpc_cli.results import remove_empty

    try:
        rows = run_bench(plan.jobs, plan.budget_s, advance)
        scale = scaling(rows)
        try:
            write_outputs(plan.out, rows, scale)
        except OSError as exc:  # a full disk (ENOSPC) names no file: name the output
            if exc.filename:
                raise
            raise OutputError(
                f"--out {plan.out}: {exc.strerror or type(exc).__name__} (while writing the table)"
            ) from None
    except BaseException:
        remove_empty(plan.made)
        raise
    return rows, scale
