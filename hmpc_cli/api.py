"""The Python API: what the ``hmpc`` commands do, for notebooks, studies and other programs.

    from hmpc_cli import api

    config = api.load("configs/payload.yaml", payload__mass_kg=8)        # a validated ScenarioConfig
    result = api.run(config, controllers=["osc", "dynamic_mpc"])          # in memory, nothing written
    result.metrics                                                        # one row per controller
    result.timeseries["osc"]                                              # the timeseries_osc.parquet columns
    saved = api.run("configs/payload.yaml", results_dir="results")        # as `hmpc run`: saved.folder
    again = api.open_run(saved.folder)                                    # a run directory read back
    table = api.compare([saved.folder, "results/payload/<other run>"]).table
    sweep = api.sweep("configs/payload.yaml", {"horizon": [5, 10, 20]})  # as `hmpc sweep`: sweep.summary

The commands call these functions (``hmpc_cli.cli`` only parses, prints and sets exit codes), so a
run made here and one made by the command of the same config hold the same metrics. Errors are
``hmpc_cli.errors.HmpcError``: ``ConfigError`` (a config, a key, a value, a missing file) and
``OutputError`` (a results folder that cannot be written), each one line naming what is wrong.

Overrides are dotted keys, given as ``{"payload.mass_kg": 8}``, as ``["payload.mass_kg=8"]`` (the
command line's form) or, to ``load``, as keywords with ``__`` for the dots (``payload__mass_kg=8``).
This module's names (``__all__``) are the stable surface; the rest of the package may change.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hmpc_cli.config import ScenarioConfig
from hmpc_cli.errors import ConfigError, HmpcError
from hmpc_cli.rollout import Rollout

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ComparisonResult",
    "RunResult",
    "ScenarioConfig",
    "SweepResult",
    "compare",
    "load",
    "open_run",
    "run",
    "sweep",
]

Overrides = Mapping[str, Any] | Iterable[str] | None
Progress = Callable[[str], Callable[[int, int], None] | None]  # controller -> (done, total) callback


def override_texts(overrides: Overrides) -> list[str]:
    """Overrides in the command line's ``key=value`` form, each key once."""
    from hmpc_cli.scenario import override_text

    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        texts = [override_text(str(key), value) for key, value in overrides.items()]
    elif isinstance(overrides, str):
        raise ConfigError(f"overrides: give a list of 'key=value' texts or a mapping, not the text '{overrides}'")
    else:
        texts = [str(text) for text in overrides]
    seen: dict[str, str] = {}
    for text in texts:  # a key given twice is refused (the last would silently win)
        key = text.split("=", 1)[0].strip()
        if key in seen:
            raise ConfigError(f"override '{text}': '{key}' is given twice (first as '{seen[key]}')")
        seen[key] = text
    return texts


def load(path: str | Path, overrides: Overrides = None, **keys: Any) -> ScenarioConfig:
    """A scenario file read, overridden and validated (``hmpc run``'s first step). ``keys``: more
    overrides, ``__`` standing for the dots (``payload__mass_kg=8``)."""
    from hmpc_cli.scenario import load_scenario, override_text

    texts = override_texts(overrides) + [override_text(k.replace("__", "."), v) for k, v in keys.items()]
    try:
        texts = override_texts(texts)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    config = load_scenario(path, texts)
    _SOURCES[id(config)] = (Path(path), texts)
    return config


# where a config that ``load`` returned came from: a run of it records its file and overrides
_SOURCES: dict[int, tuple[Path, list[str]]] = {}


@dataclass
class RunResult:
    """One run: the metrics (a DataFrame, one row per controller, the columns of metrics.csv), the
    rollouts (plain arrays, float64) and the time series (``timeseries[name]``: the DataFrame of
    ``timeseries_<name>.parquet``), and the run folder when one was written (else None)."""

    config: ScenarioConfig
    metrics: pd.DataFrame
    rollouts: dict[str, Rollout]
    folder: Path | None = None
    _frames: dict[str, pd.DataFrame] = field(default_factory=dict, repr=False)

    @property
    def controllers(self) -> list[str]:
        return list(self.rollouts)

    @property
    def timeseries(self) -> Mapping[str, pd.DataFrame]:
        """Each controller's time series, made on first use."""
        from hmpc_cli.results import timeseries_frame

        for name, rollout in self.rollouts.items():
            if name not in self._frames:
                self._frames[name] = timeseries_frame(rollout)
        return self._frames


def _source(config_or_path: ScenarioConfig | str | Path, overrides: Overrides) -> tuple[ScenarioConfig, Path, list]:
    """(config, its file, its overrides) from a path (loaded with ``overrides``) or a loaded config."""
    if isinstance(config_or_path, ScenarioConfig):
        if overrides:
            raise ConfigError("run: overrides go with a scenario file; for a loaded config give them to load()")
        path, texts = _SOURCES.get(id(config_or_path), (Path(f"<{config_or_path.name}>"), []))
        return config_or_path, path, texts
    texts = override_texts(overrides)
    return load(config_or_path, texts), Path(config_or_path), texts


def run(
    config_or_path: ScenarioConfig | str | Path,
    controllers: Sequence[str] | None = None,
    overrides: Overrides = None,
    results_dir: str | Path | None = None,
    plots: bool = True,
    progress: Progress | None = None,
) -> RunResult:
    """Simulate the controllers (default: every one of the scenario) and compute their metrics.
    With ``results_dir``, write the run directory as ``hmpc run --results-dir`` does
    (``<results_dir>/<scenario>/<run id>/``, ``plots`` False as ``--no-plots``) and set ``folder``;
    without, nothing is written."""
    import pandas as pd

    from hmpc_cli import jobs, results
    from hmpc_cli.metrics import METRIC_COLUMNS, compute_metrics
    from hmpc_cli.scenario import joint_count, select_controllers, simulated_duration

    config, path, texts = _source(config_or_path, overrides)
    if isinstance(controllers, str):
        controllers = [controllers]
    names = select_controllers(config, list(controllers) if controllers else None, path)
    if results_dir is None:
        rollouts = jobs.simulate_all(config, names, path, progress)
        rows = [compute_metrics(r) for r in rollouts]
        folder = None
    else:
        steps = int(round(simulated_duration(config) / config.simulation.dt_s))
        needed = results.estimated_bytes(steps, len(names), joint_count(config))
        root = results.results_root(results_dir)
        with results.RunDirectory(root / config.name, needed_bytes=needed) as run_dir:
            rows, rollouts = jobs.write_run(config, names, run_dir.tmp, path, texts, progress, plots=plots)
        folder = run_dir.final
    metrics = pd.DataFrame(rows, columns=METRIC_COLUMNS)
    return RunResult(config, metrics, {r.controller: r for r in rollouts}, folder)


def open_run(folder: str | Path, controllers: Sequence[str] | None = None) -> RunResult:
    """A run directory read back: its config.yaml, metrics.csv and time series (at the file's float32
    precision). ``controllers``: only these."""
    import pandas as pd

    from hmpc_cli import results
    from hmpc_cli.errors import OutputError
    from hmpc_cli.scenario import load_scenario, select_controllers

    folder = Path(folder)
    if not (folder / "metrics.csv").is_file():
        raise OutputError(f"{folder}: not a run directory (no metrics.csv)")
    config = load_scenario(folder / "config.yaml")
    try:
        metrics = pd.read_csv(folder / "metrics.csv")
    except Exception as exc:  # noqa: BLE001 - pandas raises its own kinds on a damaged file
        raise OutputError(f"{folder / 'metrics.csv'}: damaged ({type(exc).__name__})") from None
    names = select_controllers(config, list(controllers) if controllers else None, folder / "config.yaml")
    names = [n for n in names if n in set(metrics["controller"])]
    metrics = metrics[metrics["controller"].isin(names)].reset_index(drop=True)
    return RunResult(config, metrics, {n: results.read_rollout(folder, n) for n in names}, folder)


@dataclass
class ComparisonResult:
    """``hmpc compare``'s result: the table (one row per run and controller, every metric and each
    config key that differs), the differing keys, and the folder when one was written."""

    table: pd.DataFrame
    differing: list[str]
    folder: Path | None = None


def compare(
    runs: Sequence[str | Path | RunResult],
    controllers: Sequence[str] | None = None,
    out: str | Path | None = None,
    results_dir: str | Path | None = None,
) -> ComparisonResult:
    """Runs (run folders, sweep folders, or RunResults that have a folder) side by side. With ``out``
    (a new folder) or ``results_dir`` (then ``<results_dir>/comparisons/<time>``), writes
    comparison.csv and its plots as ``hmpc compare`` does; else only the table."""
    from hmpc_cli import compare as cmp
    from hmpc_cli import results

    paths = []
    for item in runs:
        if isinstance(item, RunResult):
            if item.folder is None:
                raise ConfigError("compare: a run made without results_dir has no folder to compare; run it with one")
            item = item.folder
        paths.append(Path(item))
    collected = cmp.collect(paths, list(controllers) if controllers else None)
    table, differ = cmp.comparison(collected)
    if out is None and results_dir is None:
        return ComparisonResult(table, differ)
    if out is not None:
        target = Path(out)
        if target.exists():
            raise ConfigError(f"--out {target}: exists; give a new folder (an earlier comparison is never replaced)")
        parent, name = target.parent, target.name
    else:
        parent, name = results.results_root(results_dir) / "comparisons", None
    with results.RunDirectory(parent, name=name) as folder:
        cmp.write(collected, folder.tmp)
    return ComparisonResult(table, differ, folder.final)


@dataclass
class SweepResult:
    """``hmpc sweep``'s result: summary.csv as a DataFrame (one row per point and controller, the axis
    values first) and the sweep folder."""

    summary: pd.DataFrame
    folder: Path


@dataclass
class SweepHooks:
    """What a caller sees of a sweep as it goes (the command's console): all optional."""

    planned: Callable[[list[str], list[str]], None] | None = None  # (controllers, point names)
    confirm: Callable[[int], bool] | None = None  # a large grid: go on? (None: refused without yes)
    started: Callable[[int, int], None] | None = None  # (total, already done)
    finished_point: Callable[[str], None] | None = None
    damaged: Callable[[Path], None] | None = None  # a damaged point moved aside, to run again


def sweep(
    config_path: str | Path | None,
    axes: Mapping[str, Sequence[Any]] | Iterable[str] | None = None,
    overrides: Overrides = None,
    controllers: Sequence[str] | None = None,
    zip: bool = False,  # noqa: A002 - the command's --zip
    jobs: int = 0,
    results_dir: str | Path = "results",
    plots: bool = True,
    resume: str | Path | None = None,
    backend: str = "local",
    scheduler: str | None = None,
    yes: bool = False,
    hooks: SweepHooks | None = None,
    state: dict | None = None,
) -> SweepResult:
    """Run the scenario over a grid (``hmpc sweep``), in ``jobs`` worker processes (0: one per core),
    into ``<results_dir>/<scenario>/sweeps/<time>/``. ``axes``: ``{"horizon": [5, 10], "payload.mass_kg":
    [4, 8]}`` or the command line's ``["horizon=5,10", "payload.mass_kg=4..12:4"]``; ``resume``: a sweep
    folder, whose missing points run. ``state`` (optional, filled as it goes: sweep_dir, total, done,
    lock) tells an interrupted caller where the sweep stands."""
    from hmpc_cli import results
    from hmpc_cli import sweep as sw
    from hmpc_cli.scenario import joint_count, simulated_duration

    hooks = hooks or SweepHooks()
    state = {} if state is None else state
    if backend not in ("local", "dask"):
        raise ConfigError(f"hmpc sweep: --backend: '{backend}' is not one of local, dask")
    if scheduler is not None and backend != "dask":
        raise ConfigError("hmpc sweep: --scheduler needs --backend dask")
    cores = os.cpu_count() or 1
    if jobs < 0:
        raise ConfigError(f"hmpc sweep: --jobs {jobs}: expected 0 (one per core) or more")
    if backend == "local" and jobs > 4 * cores:
        raise ConfigError(f"hmpc sweep: --jobs {jobs}: at most {4 * cores} on this machine ({cores} cores, 4 each)")
    root = results.results_root(results_dir)
    given = dict(axes) if isinstance(axes, Mapping) else {}
    args = ([] if isinstance(axes, Mapping) or axes is None else [str(a) for a in axes]) + override_texts(overrides)
    if resume is not None:
        resume = Path(resume)
        given = [
            label
            for label, value in (
                ("a scenario file", config_path),
                ("axes or overrides", args or given),
                ("--controller", controllers),
                ("--zip", zip),
                ("--no-plots", not plots),
            )
            if value
        ]
        if given:
            raise ConfigError(
                f"hmpc sweep --resume {resume}: {', '.join(given)} given too; a resumed sweep runs its own "
                f"definition ({resume / 'sweep.yaml'}); start a new sweep to change it"
            )
        definition = sw.SweepDefinition.load(resume / "sweep.yaml")
        sweep_dir = resume
    else:
        if config_path is None:
            raise ConfigError("hmpc sweep: give a scenario file (or --resume <sweep dir>)")
        horizon = [a for a in args if a.split("=", 1)[0].strip() == "horizon"]
        rest = [a for a in args if a not in horizon]
        spec = horizon[0].split("=", 1)[1] if horizon else None
        definition = sw.definition_from_args(Path(config_path), rest, spec, zip, list(controllers or []), given)
        definition.plots = plots
        sweep_dir = None
    count = definition.count()
    if count > sw.MAX_POINTS:
        raise ConfigError(f"hmpc sweep: {count} runs; at most {sw.MAX_POINTS} in one sweep")
    if count > sw.MAX_POINTS_WITHOUT_CONFIRMATION and not yes:  # before validating every point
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
    steps = int(round(simulated_duration(base) / base.simulation.dt_s))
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
        _discard_if_empty(state, created, made)
        if state["done"]:
            import shlex

            resume_command = f"hmpc sweep --resume {shlex.quote(str(sweep_dir))}"
            raise type(exc)(
                f"{exc} ({state['done']} of {state['total']} runs complete; resume with: {resume_command})"
            ) from None
        raise
    except BaseException:
        _discard_if_empty(state, created, made)
        raise
    summary = sw.summarise(sweep_dir, definition, all_jobs)
    sw.write_sweep_plots(sweep_dir, summary, list(definition.axes), base.simulation.dt_s)
    return SweepResult(summary, sweep_dir)


def _discard_if_empty(state: dict, created: bool, made: list[Path]) -> None:
    """A sweep this call created that completed no run: removed (nothing to resume)."""
    import shutil

    from hmpc_cli.results import remove_empty

    if created and state["done"] == 0:
        shutil.rmtree(state["sweep_dir"], ignore_errors=True)
        remove_empty(made)


def release(state: dict) -> None:
    """The sweep folder's lock (``sweep.lock_sweep``) released, once the sweep ended either way."""
    if state.get("lock") is not None:
        os.close(state.pop("lock"))
