"""A sweep from its definition to its summary: the grid checked, its folder made (or a resumed one
locked and triaged), the points run by the local pool or Dask, summary.csv and its plots written.
``api.sweep`` (and through it ``hmpc sweep``) builds the definition and calls ``run_sweep``."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hmpc_cli.errors import ConfigError, HmpcError
from hmpc_cli.sweep.grid import MAX_POINTS, MAX_POINTS_WITHOUT_CONFIRMATION, SweepDefinition


@dataclass
class SweepHooks:
    """What a caller sees of a sweep as it goes (the command's console): all optional."""

    planned: Callable[[list[str], list[str]], None] | None = None  # (controllers, point names)
    confirm: Callable[[int], bool] | None = None  # a large grid: go on? (None: refused without yes)
    started: Callable[[int, int], None] | None = None  # (total, already done)
    finished_point: Callable[[str], None] | None = None
    damaged: Callable[[Path], None] | None = None  # a damaged point moved aside, to run again


@dataclass
class SweepResult:
    """``hmpc sweep``'s result: summary.csv as a DataFrame (one row per point and controller, the axis
    values first) and the sweep folder."""

    summary: object  # pandas.DataFrame
    folder: Path


def run_sweep(
    definition: SweepDefinition,
    root: Path,
    sweep_dir: Path | None = None,
    jobs: int = 0,
    backend: str = "local",
    scheduler: str | None = None,
    yes: bool = False,
    hooks: SweepHooks | None = None,
    state: dict | None = None,
) -> SweepResult:
    """Run ``definition`` into a new folder under ``root/<scenario>/sweeps/`` or, with ``sweep_dir``,
    the missing points of that one (its ``sweep.yaml`` is ``definition``). ``state`` (filled as it
    goes: sweep_dir, total, done, lock) tells an interrupted caller where the sweep stands; the lock
    is the caller's to release (``release``)."""
    from hmpc_cli import results
    from hmpc_cli import sweep as sw
    from hmpc_cli.scenario import joint_count, simulated_steps

    hooks = hooks or SweepHooks()
    state = {} if state is None else state
    resume = sweep_dir
    cores = os.cpu_count() or 1
    count = definition.count()
    if count > MAX_POINTS:
        raise ConfigError(f"hmpc sweep: {count} runs; at most {MAX_POINTS} in one sweep")
    if count > MAX_POINTS_WITHOUT_CONFIRMATION and not yes:  # before validating every point
        if hooks.confirm is None:
            raise ConfigError(f"hmpc sweep: {count} runs; confirm with --yes")
        if not hooks.confirm(count):
            raise ConfigError(f"hmpc sweep: {count} runs not confirmed; nothing was run")
    base, names, all_jobs = sw.plan_jobs(definition)
    fingerprint = sw.fingerprint(all_jobs)
    if resume is not None and definition.fingerprint not in (None, fingerprint):
        raise ConfigError(
            f"{resume}: the scenario {definition.config} (or its robot's URDF) changed since this sweep started, "
            "so its completed runs would not match the rest; restore the file or start a new sweep"
        )
    if hooks.planned:
        hooks.planned(names, [job.name for job in all_jobs])
    if backend == "dask" and scheduler is not None:
        sw.check_scheduler(scheduler)
    created = sweep_dir is None
    # the run's up-front free-space estimate, for every point (issue 30: a full disk showed up mid-sweep)
    steps = simulated_steps(base)
    needed = results.estimated_bytes(steps, len(names), joint_count(base)) * len(all_jobs)
    made: list[Path] = []
    if sweep_dir is None:
        parent = root / base.name / "sweeps"
        made = results.make_folders(parent)
        try:
            results.check_writable(parent, needed)
        except BaseException:
            results.remove_empty(made)
            raise
        sweep_dir = results.make_unique_dir(parent, results.stamp())
        definition.fingerprint = fingerprint
        (sweep_dir / "sweep.yaml").write_text(definition.dump())
    state.update(sweep_dir=sweep_dir, total=len(all_jobs))
    state["lock"] = sw.lock_sweep(sweep_dir)  # held until released: one sweep per folder at a time
    sw.clean_partials(sweep_dir, only_dead=True)
    done_names, damaged = sw.triage(sweep_dir, all_jobs, names)
    for moved in damaged:
        if hooks.damaged:
            hooks.damaged(moved)
    todo = [j for j in all_jobs if j.name not in done_names]
    state["done"] = len(all_jobs) - len(todo)
    workers = min(jobs or cores, max(1, len(todo)))

    def advance(name: str) -> None:
        state["done"] += 1
        if hooks.finished_point:
            hooks.finished_point(name)

    if hooks.started:
        hooks.started(len(all_jobs), state["done"])
    try:
        if todo and backend == "dask":
            sw.run_jobs_dask(definition.config, names, todo, sweep_dir, scheduler, workers, advance)
        elif todo:
            sw.run_jobs(definition.config, names, todo, sweep_dir, workers, advance)
    except HmpcError as exc:
        _discard_if_empty(state, created, made, all_jobs)
        if state["done"]:
            import shlex

            resume_command = f"hmpc sweep --resume {shlex.quote(str(sweep_dir))}"
            raise type(exc)(
                f"{exc} ({state['done']} of {state['total']} runs complete; resume with: {resume_command})"
            ) from None
        raise
    except BaseException:
        _discard_if_empty(state, created, made, all_jobs)
        raise
    summary = sw.summarise(sweep_dir, definition, all_jobs)
    sw.write_sweep_plots(sweep_dir, summary, list(definition.axes), base.simulation.dt_s)
    return SweepResult(summary, sweep_dir)


def _discard_if_empty(state: dict, created: bool, made: list[Path], jobs: list) -> None:
    """A sweep this call created that completed no run: removed (nothing to resume). The runs complete
    are counted on disk too: a worker may have put a point in place that this process had not heard of
    when the sweep was stopped (a Ctrl-C in that window removed a finished point with the folder)."""
    import contextlib
    import shutil

    from hmpc_cli import sweep as sw
    from hmpc_cli.results import remove_empty

    if "sweep_dir" in state:
        with contextlib.suppress(OSError):
            state["done"] = max(state.get("done", 0), len(sw.completed(state["sweep_dir"], jobs)))
    if created and state.get("done", 0) == 0:
        shutil.rmtree(state["sweep_dir"], ignore_errors=True)
        remove_empty(made)


def release(state: dict) -> None:
    """The sweep folder's lock (``lock_sweep``) released, once the sweep ended either way."""
    if state.get("lock") is not None:
        os.close(state.pop("lock"))
