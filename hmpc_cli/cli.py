"""The ``hmpc`` command line. The only module that prints and sets exit codes.

Errors the user can fix (config, model, solver set-up) print one line ``error: ...`` on stderr
and exit 1; usage errors exit 2 (typer); Ctrl-C exits 130. Heavy modules (pinocchio, pybullet,
matplotlib) are imported inside the commands so that ``hmpc --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import enum
import logging
import sys
from pathlib import Path
from typing import Annotated

import typer

from hmpc_cli.console import make_console, print_bench, print_comparison, print_summary
from hmpc_cli.errors import ConfigError, HmpcError, Interrupted
from hmpc_cli.formulations import SOLVERS as SOLVER_CHOICES  # plain data: --help loads no solver


def _controllers_option(what: str):
    """``-c``: the same in every command (comma-separated, repeated, or both; ``_names`` splits)."""
    return Annotated[list[str] | None, typer.Option("--controller", "-c", help=f"{what} (comma-separated or repeated)")]


ResultsDir = Annotated[str, typer.Option("--results-dir", help="results root")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar or table")]

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,  # plain click help: typer 0.29 shows flags as "--quiet <bool>" in its rich one
    help="Experiment runner for real-time MPC and hierarchical task control of industrial manipulators.",
)


class Backend(str, enum.Enum):
    """Where a sweep's runs execute (``--help`` lists the choices)."""

    local = "local"
    dask = "dask"


@app.callback()
def _root() -> None:
    """hmpc: run scenario files (YAML) and write metrics, timeseries and plots under results/."""


def _fail(message: str, code: int = 1) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _raise_interrupted(signum: int, _frame) -> None:
    raise Interrupted(signum)


def _guarded(action, interrupted: str, describe=None) -> None:
    """Run a command's work: print the path it returns; one-line errors (exit 1); Ctrl-C exits 130,
    SIGTERM and SIGHUP the same way (128 + the signal), after the same clean-up. An OS error (a
    folder removed mid-run, a full disk) is one line naming the path, never a traceback."""
    import signal

    previous = {}
    for signum in (signal.SIGTERM, signal.SIGHUP):
        # not in the main thread (an embedding program): its handlers are left alone
        with contextlib.suppress(ValueError, OSError):
            previous[signum] = signal.signal(signum, _raise_interrupted)
    try:
        path = action()
    except HmpcError as exc:
        _fail(str(exc))
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        _fail(f"{where}{exc.strerror or exc}")
    except KeyboardInterrupt as exc:
        typer.echo(describe() if describe is not None else interrupted, err=True)
        raise typer.Exit(128 + getattr(exc, "signum", signal.SIGINT)) from None
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    typer.echo(str(path))


@app.command(short_help="Simulate a scenario's controllers into a run directory.")
def run(
    config_path: Annotated[Path, typer.Argument(metavar="CONFIG", help="scenario file (YAML)")],
    overrides: Annotated[
        list[str] | None,
        typer.Argument(metavar="KEY=VALUE", help="dotted overrides, e.g. simulation.duration_s=5 payload.mass_kg=8"),
    ] = None,
    controller: _controllers_option("run only these controllers of the file") = None,
    results_dir: ResultsDir = "results",
    no_plots: Annotated[
        bool, typer.Option("--no-plots", help="no PNGs or snapshots (data files only; faster)")
    ] = False,
    jobs: Annotated[
        int,
        typer.Option(
            "--jobs",
            "-j",
            help="controllers simulated side by side in this many processes (0: one per core; 1: in turn)",
        ),
    ] = 0,
    quiet: Quiet = False,
) -> None:
    """Simulate every controller of CONFIG (or those given with --controller) and write
    results/<scenario>/<run_id>/: config.yaml, meta.json, timeseries_<controller>.parquet, metrics.csv, plots."""
    _guarded(
        lambda: _run(config_path, overrides or [], controller, results_dir, quiet, not no_plots, jobs),
        "interrupted: no result was written",
    )


def _names(values: list[str] | None, option: str = "--controller") -> list[str] | None:
    from hmpc_cli.overrides import split_names

    return split_names(values, option)


def _run(
    config_path: Path,
    overrides: list[str],
    chosen: list[str] | None,
    results_dir: str,
    quiet: bool,
    plots: bool = True,
    jobs: int = 0,
) -> Path:
    from hmpc_cli import api

    if jobs < 0:
        raise ConfigError(f"{config_path}: --jobs {jobs}: expected 0 (one per core) or more")
    try:
        overrides = api.override_texts(overrides)
        chosen = _names(chosen)
    except ConfigError as exc:
        raise ConfigError(f"{config_path}: {exc}") from None
    config = api.load(config_path, overrides)

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = make_console(quiet)
    with Progress(
        TextColumn("{task.description:<18}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
        auto_refresh=False,  # a refresh thread would take the GIL mid-tick and inflate the step times
    ) as progress:

        def progress_for(name: str):
            task = progress.add_task(name, total=1.0)
            return lambda done, total: progress.update(task, completed=done / total, refresh=True)

        result = api.run(config, chosen, results_dir=results_dir, plots=plots, progress=progress_for, jobs=jobs)
    print_summary(console, result.metrics.to_dict("records"), result.calibration)
    return result.folder


@app.command(short_help="Run a scenario over a grid of overrides into a sweep directory.")
def sweep(
    config_path: Annotated[Path | None, typer.Argument(metavar="CONFIG", help="scenario file (YAML)")] = None,
    args: Annotated[
        list[str] | None,
        typer.Argument(
            metavar="KEY=SPEC|KEY=VALUE",
            help="axes: key=a..b (integers, both ends included), key=a..b:step (ends included when the step "
            "lands on them), key=a,b,c; anything else is a plain override applied to every run",
        ),
    ] = None,
    horizon: Annotated[
        str | None, typer.Option("--horizon", help="MPC horizon axis, e.g. 1..20 (inclusive) or 5,10,20")
    ] = None,
    controller: _controllers_option("only these controllers") = None,
    zip_axes: Annotated[bool, typer.Option("--zip", help="pair the axes element by element instead of a grid")] = False,
    jobs: Annotated[int, typer.Option("--jobs", "-j", help="worker processes (0: one per core)")] = 0,
    yes: Annotated[bool, typer.Option("--yes", "-y", help="run a large grid without asking")] = False,
    resume: Annotated[Path | None, typer.Option("--resume", help="a sweep directory: run what is missing")] = None,
    backend: Annotated[
        Backend, typer.Option("--backend", help="local (process pool) or dask (Dask distributed; optional extra)")
    ] = Backend.local,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="with --backend dask: a scheduler address (default: a local cluster)"),
    ] = None,
    results_dir: ResultsDir = "results",
    no_plots: Annotated[
        bool, typer.Option("--no-plots", help="no PNGs or snapshots per point (summary and its plots still)")
    ] = False,
    quiet: Quiet = False,
) -> None:
    """Run CONFIG over a grid of overrides, in parallel worker processes, into
    results/<scenario>/sweeps/<sweep_id>/ (one run directory per point, summary.csv, plots)."""
    state: dict = {}
    try:
        _guarded(
            lambda: _sweep(
                config_path,
                args or [],
                horizon,
                _names(controller),
                zip_axes,
                jobs,
                yes,
                resume,
                results_dir,
                quiet,
                backend.value,
                scheduler,
                state,
                no_plots,
            ),
            "interrupted",
            lambda: _sweep_interrupted(state),
        )
    finally:
        from hmpc_cli.api import release

        release(state)  # the sweep folder's lock


def _sweep_interrupted(state: dict) -> str:
    """What an interrupted sweep says: where it is and the command that finishes it."""
    import shlex

    sweep_dir = state.get("sweep_dir")
    if sweep_dir is None:
        return "interrupted: nothing was written"
    if not sweep_dir.exists():
        return "interrupted before any run completed: nothing was kept"
    done, total = state.get("done", 0), state.get("total", 0)
    return (
        f"interrupted: {done} of {total} runs complete in {sweep_dir}\n"
        f"resume with: hmpc sweep --resume {shlex.quote(str(sweep_dir))}"
    )


def _sweep(
    config_path, args, horizon, chosen, zip_axes, jobs, yes, resume, results_dir, quiet, backend, scheduler, state,
    no_plots=False,
) -> Path:  # fmt: skip
    from hmpc_cli import api
    from hmpc_cli.console import SweepConsole

    shown = SweepConsole(make_console(quiet))
    axes = [*(args or []), *([f"horizon={horizon}"] if horizon is not None else [])]
    try:
        result = api.sweep(
            config_path, axes, controllers=chosen, zip=zip_axes, jobs=jobs, results_dir=results_dir,
            plots=not no_plots, resume=resume, backend=backend, scheduler=scheduler, yes=yes, hooks=shown.hooks(),
            state=state,
        )  # fmt: skip
    finally:
        shown.stop()
    return result.folder


@app.command(short_help="Compare runs and sweeps: metrics, differing keys, plots.")
def compare(
    dirs: Annotated[list[Path], typer.Argument(metavar="DIR...", help="run directories, sweep directories, or both")],
    controller: _controllers_option("only these controllers") = None,
    out: Annotated[
        str | None, typer.Option("--out", help="output folder (default: <results-dir>/comparisons/<time>)")
    ] = None,
    results_dir: ResultsDir = "results",
    quiet: Quiet = False,
) -> None:
    """Compare runs: write comparison.csv (every metric per run and controller, and each config key that
    differs), comparison_errors.png and comparison_torques.png, and print the headline metrics."""
    _guarded(lambda: _compare(dirs, _names(controller), out, results_dir, quiet), "interrupted: nothing was written")


def _compare(dirs: list[Path], chosen: list[str] | None, out: str | None, results_dir: str, quiet: bool) -> Path:
    from hmpc_cli import api

    result = api.compare(dirs, chosen, out=out, results_dir=results_dir)
    print_comparison(make_console(quiet), result.table, result.differing)
    return result.folder


@app.command(short_help="Render a run as a video, its controllers side by side.")
def animate(
    run_dir: Annotated[Path, typer.Argument(metavar="RUN_DIR", help="a run directory (hmpc run's output)")],
    controller: _controllers_option("only these controllers") = None,
    fps: Annotated[float, typer.Option("--fps", help="frames per second of run time")] = 30.0,
    out: Annotated[str | None, typer.Option("--out", help="F.mp4 or F.gif (default: RUN_DIR/animation.mp4)")] = None,
    jobs: Annotated[int, typer.Option("--jobs", "-j", help="worker processes (0: one per core)")] = 0,
    quiet: Quiet = False,
) -> None:
    """Render RUN_DIR as a video: each controller's robot side by side, moving with the run's time
    series, with the reference path and the tool's axis (MP4 or GIF, headless)."""
    _guarded(lambda: _animate(run_dir, _names(controller), fps, out, jobs, quiet), "interrupted: nothing was written")


def _animate(run_dir: Path, chosen, fps: float, out: str | None, jobs: int, quiet: bool) -> Path:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from hmpc_cli.animate import animate as render

    with Progress(
        TextColumn("frames"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=make_console(quiet),
    ) as progress:
        task = progress.add_task("frames", total=None)
        return render(
            run_dir, chosen, fps, out, jobs, lambda done, total: progress.update(task, completed=done, total=total)
        )


@app.command(short_help="Time the MPCs' steps by horizon, formulation and solver.")
def bench(
    args: Annotated[
        list[str] | None,
        typer.Argument(
            metavar="CONFIG|KEY=VALUE",
            help="scenario files (default: configs/payload.yaml, configs/singularity.yaml), then dotted overrides "
            "applied to every scenario, as in hmpc run",
            show_default=False,
        ),
    ] = None,
    controller: _controllers_option(
        "MPC controllers by name (crocoddyl_mpc: Crocoddyl's nonlinear MPC, added at every horizon)"
    ) = None,
    horizon: Annotated[
        str | None, typer.Option("--horizon", help="horizons: 1,5,10,20,40 (default) or a..b or a..b:step")
    ] = None,
    solver: Annotated[
        list[str] | None,
        typer.Option(
            "--solver",
            help=f"QP solvers, comma-separated or repeated: {', '.join(SOLVER_CHOICES)} (default: every installed one)",
        ),
    ] = None,
    formulation: Annotated[
        list[str] | None,
        typer.Option(
            "--formulation",
            help="QP forms, comma-separated or repeated: sparse, condensed, stagewise, paper (condensed + quadprog + "
            "fresh nominal) (default: all)",
        ),
    ] = None,
    duration_s: Annotated[
        float | None, typer.Option("--duration", help="simulated seconds per combination (0: the scenario's own)")
    ] = 5.0,
    budget_s: Annotated[
        float, typer.Option("--budget", help="wall-clock seconds per combination (then timed on the steps done)")
    ] = 30.0,
    out: Annotated[
        Path | None, typer.Option("--out", help="the table (CSV); default <results-dir>/bench/<time>.csv")
    ] = None,
    results_dir: Annotated[
        str, typer.Option("--results-dir", help="results root (when --out is not given)")
    ] = "results",
    overrides: Annotated[
        list[str] | None, typer.Option("--set", hidden=True, help="an override (as a KEY=VALUE argument)")
    ] = None,
    quiet: Quiet = False,
) -> None:
    """Time the MPCs closed loop, one combination (scenario, controller, formulation, solver, horizon)
    after the other in this process, with each scenario's OSC / hierarchical-IK step time measured in
    the same run. Writes the table (median, p90, p99, max and the nominal / linearization / build /
    solve split per step), <out>_scaling.csv (the exponent of time against the horizon) and <out>.png."""
    given = args or []
    config_paths = [Path(a) for a in given if "=" not in a] or None
    overrides = [a for a in given if "=" in a] + (overrides or [])
    _guarded(
        lambda: _bench(
            config_paths,
            controller,
            horizon,
            solver,
            formulation,
            duration_s,
            budget_s,
            out,
            overrides,
            quiet,
            results_dir,
        ),
        "interrupted: no bench table was written",
    )


def _bench(
    config_paths, controller, horizon, solver, formulation, duration_s, budget_s, out, overrides, quiet, results_dir
) -> Path:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from hmpc_cli import bench as b

    plan = b.plan_to(
        out, config_paths, controller, horizon, solver, formulation, duration_s, budget_s, overrides, results_dir
    )
    console = make_console(quiet)
    with Progress(
        TextColumn("{task.description:<60}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        auto_refresh=False,  # no refresh thread taking the GIL mid-tick: redrawn between combinations
    ) as progress:
        task = progress.add_task("bench", total=len(plan.jobs))

        def advance(job) -> None:
            if progress.tasks[task].description != "bench":
                progress.advance(task)
            label = f"{job.scenario}/{job.controller} {job.formulation} {job.solver} N={job.horizon or '-'}"
            progress.update(task, description=label, refresh=True)

        rows, scale = b.execute(plan, advance)
        progress.update(task, completed=len(plan.jobs), description="bench")
    print_bench(console, rows, scale)
    return plan.out


def main() -> None:
    handler = logging.StreamHandler(sys.stderr)  # warnings of the library modules (a URDF's missing meshes)
    handler.setFormatter(logging.Formatter("hmpc: warning: %(message)s"))
    logger = logging.getLogger("hmpc")
    logger.addHandler(handler)
    logger.propagate = False
    try:  # typer 0.29 carries its own click; the exceptions are its
        from typer._click import exceptions as click_errors
    except ImportError:  # pragma: no cover - a typer on the public click
        from click import exceptions as click_errors
    try:
        code = app(standalone_mode=False)
    except click_errors.UsageError as exc:  # a missing argument, an unknown option or command
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `hmpc`: the help, as before
            exc.show()
            sys.exit(0)
        command = exc.ctx.command_path if exc.ctx is not None else "hmpc"
        # one line and exit 1, as every usage error hmpc checks itself (issue 30)
        typer.echo(f"error: {command}: {exc.format_message()} (see {command} --help)", err=True)
        sys.exit(1)
    except click_errors.ClickException as exc:  # pragma: no cover - click's other errors, in the same form
        typer.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(1)
    except (KeyboardInterrupt, typer.Abort):  # pragma: no cover - interrupted outside a command
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
