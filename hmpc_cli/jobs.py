"""One run: every chosen controller of a scenario simulated, and the run directory's files written.

Used by ``hmpc run`` (one run) and by ``hmpc sweep`` (one run per grid point, in worker processes).
The caller owns the directory's life cycle (``results.RunDirectory``: temporary, renamed into place).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from pathlib import Path

from hmpc_cli import results
from hmpc_cli.config import ScenarioConfig, to_plain
from hmpc_cli.errors import HmpcError
from hmpc_cli.metrics import compute_metrics
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.runner import simulate

# name -> progress callback (done, total) for that controller's rollout, or None
ProgressFactory = Callable[[str], Callable[[int, int], None] | None]


def write_run(
    config: ScenarioConfig,
    names: list[str],
    directory: Path,
    config_path: Path,
    overrides: list[str],
    progress: ProgressFactory | None = None,
    **meta,
) -> list[dict]:
    """Simulate ``names`` and write config.yaml, timeseries, metrics.csv, plots and meta.json into
    ``directory``; returns the metrics rows."""
    try:
        setup = build_robot_setup(config)
    except HmpcError as exc:
        raise type(exc)(f"{config_path}: {exc}") from None
    started = dt.datetime.now()
    results.write_config(directory / "config.yaml", to_plain(config))
    rollouts, rows = [], []
    for name in names:
        rollout = simulate(config, name, progress(name) if progress else None, setup=setup)
        rollouts.append(rollout)
        rows.append(compute_metrics(rollout))
        results.write_timeseries(directory / f"timeseries_{name}.parquet", rollout)
    results.write_metrics(directory / "metrics.csv", rows)
    results.write_plots(directory, rollouts)
    results.write_meta(
        directory / "meta.json",
        scenario=config.name,
        config_file=str(config_path),
        overrides=overrides,
        controllers=names,
        started=started.isoformat(),
        finished=dt.datetime.now().isoformat(),
        status="completed",
        **meta,
    )
    return rows
