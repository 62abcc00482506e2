"""What the commands show on the terminal: the console (stderr; stdout carries only the output
path) and the rich tables of a run's metrics, a comparison and a bench."""

from __future__ import annotations


def print_comparison(console, table, differ: list[str]) -> None:
    from rich.markup import escape
    from rich.table import Table

    from hmpc_cli.compare import HEADLINE, best_rows

    shown = [c for c in HEADLINE if c[1] in table.columns]
    best = {column: best_rows(table, column) for _, column, _ in shown}
    out = Table(title="comparison (*: the best of its controller kind; comparison.csv has every column)")
    for header in ["run", "controller", *(h for h, _, _ in shown), *differ[:4]]:
        out.add_column(escape(header), justify="right", no_wrap=header in ("run", "controller"))
    for i, row in table.iterrows():
        cells = [str(row["run"]), str(row["controller"])]
        for _, column, fmt in shown:
            value = row[column]
            text = "" if isinstance(value, float) and value != value else fmt.format(value)
            cells.append(f"{text} *" if i in best[column] and text else text)
        cells += [escape(str(row[key])) for key in differ[:4]]
        out.add_row(*cells)
    console.print(out)
    if len(differ) > 4:
        console.print(f"and {len(differ) - 4} more differing keys in comparison.csv: {', '.join(differ[4:])}")


# a bench row's combination, as the tables show it: (header, key, format)
_COMBINATION = [
    ("scenario", "scenario", "{}"),
    ("controller", "controller", "{}"),
    ("form", "formulation", "{}"),
    ("solver", "solver", "{}"),
]


def print_bench(console, rows: list[dict], scale: list[dict]) -> None:
    from rich.table import Table

    table = Table(title="step time per tick [ms] (closed loop; split: medians)")
    columns = [
        *_COMBINATION,
        ("N", "horizon", "{}"),
        ("median", "median_ms", "{:.3f}"),
        ("p90", "p90_ms", "{:.3f}"),
        ("p99", "p99_ms", "{:.3f}"),
        ("max", "max_ms", "{:.2f}"),
        ("nominal", "nominal_median_ms", "{:.3f}"),
        ("lin.", "linearization_median_ms", "{:.3f}"),
        ("build", "build_median_ms", "{:.3f}"),
        ("solve", "solve_median_ms", "{:.3f}"),
        ("×OSC", "median_vs_osc", "{:.1f}"),
        ("steps", "steps", "{}"),
    ]
    print_table(console, table, columns, rows)
    if scale:
        scaling_columns = [
            *_COMBINATION,
            ("N", "horizons", "{}"),
            ("b", "exponent", "{:.2f}"),
            ("median at max N [ms]", "median_ms_at_max_horizon", "{:.3f}"),
            ("partial", "partial", "{}"),
        ]
        print_table(console, Table(title="scaling: median ∝ N^b (fit over N ≥ 5)"), scaling_columns, scale)


def print_table(console, table, columns: list[tuple[str, str, str]], rows: list[dict]) -> None:
    """Columns (header, key, format) of ``rows`` into a rich table; NaN cells stay empty."""
    from rich.markup import escape

    for i, (header, _, _) in enumerate(columns):  # the first column names the row: never cut
        # escaped: "[m]" would be read as rich markup and vanish
        table.add_column(escape(header), justify="right", no_wrap=i == 0, min_width=None if i else 8)
    for row in rows:
        cells = []
        for _, key, fmt in columns:
            value = row[key]
            cells.append("" if isinstance(value, float) and value != value else fmt.format(value))
        table.add_row(*cells)
    console.print(table)


def make_console(quiet: bool):
    from rich.console import Console

    console = Console(stderr=True, quiet=quiet)
    if not console.is_terminal:
        console.width = 170
    return console


def print_summary(console, rows: list[dict], calibration: dict | None = None) -> None:
    """A run's headline metrics; with the machine's calibration the step times scaled to the
    reference machine beside the measured ones, and both calibration rows in the caption (a deadline
    miss is then the machine's or the controller's at a glance)."""
    from rich.table import Table

    from hmpc_cli.calibration import REFERENCE_MS, scale_factor

    factor = scale_factor(calibration["median_ms"]) if calibration else None
    rows = [dict(r) for r in rows]
    caption = None
    if factor is not None:
        for r in rows:
            r["median_scaled_ms"] = r["compute_time_median_ms"] * factor
            r["p99_scaled_ms"] = r["compute_time_p99_ms"] * factor
        mix = calibration.get("mix_median_ms", float("nan"))
        caption = (
            f"calibration {calibration['median_ms']:.3f} ms (step mix {mix:.3f} ms); scaled: × {factor:.2f}, "
            f"the step times on a machine whose calibration reads {REFERENCE_MS} ms"
        )
    table = Table(title="metrics (see metrics.csv for all columns)", caption=caption)
    columns = [
        ("controller", "controller", "{}"),
        ("Σ‖e_pos‖ [m]", "accumulated_position_error_m", "{:.4g}"),
        ("Σ‖e_ori‖ [rad]", "accumulated_orientation_error_rad", "{:.4g}"),
        ("max τ/lim", "max_torque_ratio", "{:.3g}"),
        ("saturated", "saturated_steps", "{}"),
        ("Δτ/lim mean", "torque_step_mean_ratio", "{:.3g}"),
        ("chatter", "chatter_share", "{:.2%}"),
        ("HF τ/lim", "torque_hf_ratio", "{:.3g}"),
        ("at limit", "torque_limit_share", "{:.2%}"),
        ("max q̇/lim", "max_velocity_ratio", "{:.3g}"),
        ("fault", "velocity_fault", "{}"),
        ("median [ms]", "compute_time_median_ms", "{:.3f}"),
        ("p99 [ms]", "compute_time_p99_ms", "{:.3f}"),
    ]
    if factor is not None:
        columns += [("median scaled", "median_scaled_ms", "{:.3f}"), ("p99 scaled", "p99_scaled_ms", "{:.3f}")]
    columns.append(("failed QPs", "solver_failures", "{}"))
    print_table(console, table, columns, rows)


class SweepConsole:
    """``hmpc sweep``'s terminal: the planned points, the confirmation of a large grid, a progress bar,
    and the warning for a damaged point set aside (said even with --quiet)."""

    def __init__(self, console) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.console = console
        self.progress = Progress(
            TextColumn("runs"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console
        )
        self.task = None

    def hooks(self):
        from hmpc_cli.api import SweepHooks

        return SweepHooks(
            planned=self.planned,
            confirm=self.confirm,
            started=self.started,
            finished_point=lambda _name: self.progress.advance(self.task),
            damaged=self.damaged,
        )

    def planned(self, names: list[str], points: list[str]) -> None:
        self.console.print(f"{len(points)} runs of {', '.join(names)}:")
        for point in points:
            self.console.print(f"  {point}")

    def confirm(self, count: int) -> bool:
        import sys

        import typer

        from hmpc_cli.errors import ConfigError

        if not sys.stdin.isatty():
            raise ConfigError(f"hmpc sweep: {count} runs; confirm with --yes")
        if not typer.confirm(f"run {count} simulations?"):
            raise typer.Exit(1)
        return True

    def started(self, total: int, done: int) -> None:
        self.progress.start()
        self.task = self.progress.add_task("runs", total=total, completed=done)

    def damaged(self, moved) -> None:
        import typer

        typer.echo(
            f"hmpc: warning: damaged run (no intact metrics.csv) moved aside to {moved}; running it again", err=True
        )

    def stop(self) -> None:
        self.progress.stop()
