"""One run: every chosen controller of a scenario simulated, and the run directory's files written.

Used by ``hmpc run`` (one run) and by ``hmpc sweep`` (one run per grid point, in worker processes).
The caller owns the directory's life cycle (``results.RunDirectory``: temporary, renamed into place).
"""

from __future__ import annotations

import datetime as dt
import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hmpc_cli import plots as run_plots
from hmpc_cli import results
from hmpc_cli.config import ScenarioConfig, to_plain
from hmpc_cli.errors import HmpcError
from hmpc_cli.metrics import compute_metrics
from hmpc_cli.robots.robot import build_robot_setup
from hmpc_cli.rollout import Rollout
from hmpc_cli.runner import build_models, check_reach, simulate, warn_unreachable
from hmpc_cli.snapshots import write_snapshots

# name -> progress callback (done, total) for that controller's rollout, or None
ProgressFactory = Callable[[str], Callable[[int, int], None] | None]


def resolved_plain(config: ScenarioConfig, setup) -> dict:
    """The scenario as plain data with the values the run used where the file left them to the robot
    (its joint limits from the URDF or the built-in facts), so config.yaml alone reproduces the run."""
    plain = to_plain(config)
    robot, limits = plain["robot"], setup.limits
    robot["torque_limits_nm"] = limits.torque_nm.tolist()
    robot["velocity_limits_rad_s"] = limits.velocity_rad_s.tolist()
    if limits.acceleration_rad_s2 is not None:
        robot["acceleration_limits_rad_s2"] = limits.acceleration_rad_s2.tolist()
    if np.isfinite(limits.lower_rad).all() and np.isfinite(limits.upper_rad).all():
        robot["position_limits_rad"] = {"lower": limits.lower_rad.tolist(), "upper": limits.upper_rad.tolist()}
    if robot.get("initial_q_rad") is None:
        robot["initial_q_rad"] = np.asarray(setup.initial_q, float).tolist()
    return plain


def measure_machine() -> dict[str, float]:
    """Both calibration rows (``hmpc_cli.calibration``) before a run: the BLAS reference's median and
    p99 (``median_ms``, ``p99_ms``) and the step mix's (``mix_median_ms``, ``mix_p99_ms``)."""
    from hmpc_cli.calibration import measure, measure_mix

    blas, mix = measure(1000), measure_mix(300)
    return {"median_ms": blas["median_ms"], "p99_ms": blas["p99_ms"], "mix_median_ms": mix["median_ms"],
            "mix_p99_ms": mix["p99_ms"]}  # fmt: skip


def prepare(config: ScenarioConfig, config_path: Path | str) -> tuple:
    """The robot and the (controller, plant) models of a run, its path's reach checked: refused here,
    not mid-run (errors name ``config_path``)."""
    try:
        setup = build_robot_setup(config)
        models = build_models(setup, config.simulation.dt_s)
        check_reach(config, models[0], setup.limits)
        warn_unreachable(config, models[0], setup)
    except HmpcError as exc:
        raise type(exc)(f"{config_path}: {exc}") from None
    return setup, models


def simulate_each(
    config: ScenarioConfig,
    names: list[str],
    setup,
    models,
    progress: ProgressFactory | None = None,
    workers: int = 1,
) -> dict[str, tuple[Rollout, float]]:
    """Each controller of ``names`` simulated: name -> (rollout, its wall seconds). ``workers`` more
    than one: side by side in as many processes (``hmpc_cli.workers``; the same rollouts, bit for bit),
    else one after the other here on ``setup`` and ``models`` (``prepare``'s)."""
    if workers > 1 and len(names) > 1:
        from hmpc_cli.workers import simulate_in_workers

        return simulate_in_workers(config, names, min(workers, len(names)), progress)
    done = {}
    for name in names:
        t0 = time.perf_counter()
        rollout = simulate(config, name, progress(name) if progress else None, setup=setup, models=models)
        done[name] = (rollout, round(time.perf_counter() - t0, 3))
    return done


def simulate_all(
    config: ScenarioConfig,
    names: list[str],
    config_path: Path | str,
    progress: ProgressFactory | None = None,
    workers: int = 1,
) -> list[Rollout]:
    """Every controller of ``names`` simulated, in memory (nothing written); ``workers`` as ``simulate_each``'s."""
    setup, models = prepare(config, config_path)
    done = simulate_each(config, names, setup, models, progress, workers)
    return [done[name][0] for name in names]


def write_run(
    config: ScenarioConfig,
    names: list[str],
    directory: Path,
    config_path: Path,
    overrides: list[str],
    progress: ProgressFactory | None = None,
    done: dict[str, tuple[Rollout, float]] | None = None,
    plots: bool = True,
    workers: int = 1,
    **meta,
) -> tuple[list[dict], list[Rollout], dict]:
    """Simulate ``names`` and write config.yaml, timeseries, metrics.csv, plots and meta.json into
    ``directory``; returns the metrics rows, the rollouts and the machine's calibration
    (``measure_machine``). ``done``: rollouts already simulated (a sweep's reused runs), name ->
    (rollout, its wall seconds); those are written, not simulated again. ``plots``: False skips the
    PNGs and snapshots (``--no-plots``; the data files are the same). ``workers``: as
    ``simulate_each``'s."""
    setup, models = prepare(config, config_path)
    done = done or {}
    started = dt.datetime.now()
    t_start = time.perf_counter()
    results.write_config(directory / "config.yaml", resolved_plain(config, setup))
    machine = measure_machine()  # how fast this machine was: step times elsewhere are only comparable with it
    pending = [name for name in names if name not in done]
    fresh = simulate_each(config, pending, setup, models, progress, workers)
    rollouts, rows, wall = [], [], {}
    for name in names:
        rollout, wall[name] = done[name] if name in done else fresh[name]
        rollouts.append(rollout)
        rows.append(compute_metrics(rollout))
        results.write_timeseries(directory / f"timeseries_{name}.parquet", rollout)
    results.write_metrics(directory / "metrics.csv", rows)
    # the rows again once the simulations are done: a machine that changed speed mid-run shows here
    machine_end = measure_machine() if pending else None
    if plots:
        run_plots.write_plots(directory, rollouts, machine["median_ms"])
        try:  # a picture: a renderer that cannot draw this robot costs the picture, never the run
            write_snapshots(
                directory / "snapshots.png",
                rollouts,
                setup,
                config.payload.size_m if config.payload else None,
                config.payload.com_offset_m if config.payload else None,
            )
        except Exception as exc:  # noqa: BLE001
            logging.getLogger("hmpc").warning("snapshots.png not written: %s", exc)
    simulated = float(sum(r.t[-1] + r.dt for r in rollouts if len(r.t)))
    # the reused simulations at their own wall time: the run's cost, wherever it was paid
    total = time.perf_counter() - t_start + sum(wall[name] for name in done if name in wall)
    results.write_meta(
        directory / "meta.json",
        scenario=config.name,
        config_file=str(config_path),
        overrides=overrides,
        controllers=names,
        started=started.isoformat(),
        finished=dt.datetime.now().isoformat(),
        status="completed",
        simulated_s=round(simulated, 6),
        wall_s=round(total, 3),
        real_time_factor=round(simulated / total, 3) if total > 0 else None,
        simulation_wall_s=wall,
        simulation_workers=max(1, min(workers, len(pending))),
        calibration_ms={"median": round(machine["median_ms"], 4), "p99": round(machine["p99_ms"], 4)},
        calibration_mix_ms={
            "median": round(machine["mix_median_ms"], 4),
            "p99": round(machine["mix_p99_ms"], 4),
        },
        calibration_end_ms=None
        if machine_end is None
        else {"median": round(machine_end["median_ms"], 4), "mix_median": round(machine_end["mix_median_ms"], 4)},
        **meta,
    )
    return rows, rollouts, machine
