"""The ``hmpc`` command line. The only module that prints and sets exit codes.

Errors the user can fix (config, model, solver set-up) print one line ``error: ...`` on stderr
and exit 1; usage errors exit 2 (typer); Ctrl-C exits 130. Heavy modules (pinocchio, pybullet,
matplotlib) are imported inside the commands so that ``hmpc --help`` stays fast.
"""

from __future__ import annotations

import datetime as dt
import sys
from pathlib import Path
from typing import Annotated

import typer

from hmpc_cli.errors import ConfigError, HmpcError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Experiment runner for real-time MPC and hierarchical task control of industrial manipulators.",
)


@app.callback()
def _root() -> None:
    """hmpc: run scenario files (YAML) and write metrics, timeseries and plots under results/."""


def _fail(message: str, code: int = 1) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def select_controllers(config, chosen: list[str] | None, path: Path) -> list[str]:
    available = list(config.controllers)
    if not chosen:
        return available
    unknown = [c for c in chosen if c not in config.controllers]
    if unknown:
        import difflib

        close = difflib.get_close_matches(unknown[0], available, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ConfigError(
            f"{path}: --controller: '{unknown[0]}' is not a controller of this scenario "
            f"(available: {', '.join(available)}){hint}"
        )
    return list(dict.fromkeys(chosen))


@app.command()
def run(
    config_path: Annotated[Path, typer.Argument(metavar="CONFIG", help="scenario file (YAML)")],
    overrides: Annotated[
        list[str] | None,
        typer.Argument(
            metavar="[KEY=VALUE]...", help="dotted overrides, e.g. simulation.duration_s=5 payload.mass_kg=8"
        ),
    ] = None,
    controller: Annotated[
        list[str] | None,
        typer.Option("--controller", "-c", help="run only this controller of the file (repeatable)"),
    ] = None,
    results_dir: Annotated[Path, typer.Option("--results-dir", help="results root")] = Path("results"),
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar or table")] = False,
) -> None:
    """Simulate every controller of CONFIG (or those given with --controller) and write
    results/<scenario>/<run_id>/: config.yaml, meta.json, timeseries_<controller>.csv, metrics.csv, plots."""
    try:
        run_dir = _run(config_path, overrides or [], controller, results_dir, quiet)
    except HmpcError as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        typer.echo("interrupted: no result was written", err=True)
        raise typer.Exit(130) from None
    typer.echo(str(run_dir))


def _run(config_path: Path, overrides: list[str], chosen: list[str] | None, results_dir: Path, quiet: bool) -> Path:
    from hmpc_cli.config import load_scenario, to_plain

    config = load_scenario(config_path, overrides)
    names = select_controllers(config, chosen, config_path)

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from hmpc_cli import results
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.runner import simulate

    try:
        setup = build_robot_setup(config)
    except HmpcError as exc:
        raise type(exc)(f"{config_path}: {exc}") from None
    console = Console(stderr=True, quiet=quiet)
    if not console.is_terminal:
        console.width = 150
    started = dt.datetime.now()
    rollouts, rows = [], []
    with results.RunDirectory(results_dir, config.name, started) as run_dir:
        results.write_config(run_dir.tmp / "config.yaml", to_plain(config))
        with Progress(
            TextColumn("{task.description:<18}"),
            BarColumn(),
            TextColumn("{task.percentage:>5.1f}%"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            transient=False,
        ) as progress:
            for name in names:
                task = progress.add_task(name, total=1.0)

                def report(done: int, total: int, task=task) -> None:
                    progress.update(task, completed=done / total)

                rollout = simulate(config, name, report, setup=setup)
                rollouts.append(rollout)
                rows.append(compute_metrics(rollout))
                results.write_timeseries(run_dir.tmp / f"timeseries_{name}.csv", rollout)
        results.write_metrics(run_dir.tmp / "metrics.csv", rows)
        results.write_plots(run_dir.tmp, rollouts)
        results.write_meta(
            run_dir.tmp / "meta.json",
            scenario=config.name,
            config_file=str(config_path),
            overrides=overrides,
            controllers=names,
            started=started.isoformat(),
            finished=dt.datetime.now().isoformat(),
            status="completed",
        )
    _print_summary(console, rows)
    return run_dir.final


def _print_summary(console, rows: list[dict]) -> None:
    from rich.table import Table

    table = Table(title="metrics (see metrics.csv for all columns)")
    columns = [
        ("controller", "controller", "{}"),
        ("Σ‖e_pos‖ [m]", "accumulated_position_error_m", "{:.4g}"),
        ("Σ‖e_ori‖ [rad]", "accumulated_orientation_error_rad", "{:.4g}"),
        ("max τ/limit", "max_torque_ratio", "{:.3g}"),
        ("saturated", "saturated_steps", "{}"),
        ("max q̇/limit", "max_velocity_ratio", "{:.3g}"),
        ("fault", "velocity_fault", "{}"),
        ("median [ms]", "compute_time_median_ms", "{:.3f}"),
        ("p99 [ms]", "compute_time_p99_ms", "{:.3f}"),
        ("fallbacks", "fallback_steps", "{}"),
    ]
    for header, _, _ in columns:
        table.add_column(header, justify="right")
    for row in rows:
        table.add_row(*[fmt.format(row[key]) for _, key, fmt in columns])
    console.print(table)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:  # pragma: no cover - interrupted outside a command
        sys.exit(130)


if __name__ == "__main__":
    main()
