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
import weakref
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hmpc_cli.config import ScenarioConfig
from hmpc_cli.errors import ConfigError
from hmpc_cli.rollout import Rollout
from hmpc_cli.sweep.session import SweepHooks, SweepResult

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ComparisonResult",
    "RunResult",
    "RunSpec",
    "ScenarioConfig",
    "SweepHooks",
    "SweepResult",
    "compare",
    "load",
    "open_run",
    "run",
    "run_many",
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
    key = id(config)
    _SOURCES[key] = (weakref.ref(config, lambda _ref: _SOURCES.pop(key, None)), Path(path), texts)
    return config


# where a config that ``load`` returned came from (a run of it records its file and overrides): by
# id, with a weak reference that both checks the id is still that object's and drops the entry with it
_SOURCES: dict[int, tuple[weakref.ref, Path, list[str]]] = {}


def _source_of(config: ScenarioConfig) -> tuple[Path, list[str]]:
    entry = _SOURCES.get(id(config))
    if entry is None or entry[0]() is not config:
        return Path(f"<{config.name}>"), []
    return entry[1], entry[2]


@dataclass
class RunResult:
    """One run: the metrics (a DataFrame, one row per controller, the columns of metrics.csv), the
    rollouts (plain arrays, float64) and the time series (``timeseries[name]``: the DataFrame of
    ``timeseries_<name>.parquet``), the run folder when one was written (else None), and the machine's
    calibration rows (``calibration``: median_ms, p99_ms, mix_median_ms, mix_p99_ms; the step times
    compare across machines only through them)."""

    config: ScenarioConfig
    metrics: pd.DataFrame
    rollouts: dict[str, Rollout]
    folder: Path | None = None
    calibration: dict[str, float] | None = None  # the machine's, measured before the run (ms; jobs.measure_machine)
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
        path, texts = _source_of(config_or_path)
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
    jobs: int = 1,
) -> RunResult:
    """Simulate the controllers (default: every one of the scenario) and compute their metrics.
    With ``results_dir``, write the run directory as ``hmpc run --results-dir`` does
    (``<results_dir>/<scenario>/<run id>/``, ``plots`` False as ``--no-plots``) and set ``folder``;
    without, nothing is written. ``jobs``: the controllers simulated side by side in this many
    processes (``hmpc run -j``, whose default is 0: one per core, none for a short run); the default,
    1, simulates them one after the other in this process. Spawned processes, as ``sweep``'s: a
    script that asks for them runs its work under ``if __name__ == "__main__":``."""
    import pandas as pd

    from hmpc_cli import jobs as run_jobs
    from hmpc_cli import results
    from hmpc_cli.metrics import METRIC_COLUMNS, compute_metrics
    from hmpc_cli.scenario import joint_count, select_controllers, simulated_steps
    from hmpc_cli.workers import workers_for

    config, path, texts = _source(config_or_path, overrides)
    if isinstance(controllers, str):
        controllers = [controllers]
    names = select_controllers(config, list(controllers) if controllers else None, path)
    try:
        workers = workers_for(config, names, jobs)
    except ValueError as exc:
        raise ConfigError(f"run: {exc}") from None
    if results_dir is None:
        machine = run_jobs.measure_machine()
        rollouts = run_jobs.simulate_all(config, names, path, progress, workers)
        rows = [compute_metrics(r) for r in rollouts]
        folder = None
    else:
        steps = simulated_steps(config)
        needed = results.estimated_bytes(steps, len(names), joint_count(config))
        root = results.results_root(results_dir)
        with results.RunDirectory(root / config.name, needed_bytes=needed) as run_dir:
            rows, rollouts, machine = run_jobs.write_run(
                config, names, run_dir.tmp, path, texts, progress, plots=plots, workers=workers
            )
        folder = run_dir.final
    metrics = pd.DataFrame(rows, columns=METRIC_COLUMNS)
    return RunResult(config, metrics, {r.controller: r for r in rollouts}, folder, machine)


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


@dataclass(frozen=True)
class RunSpec:
    """One run of ``run_many``: a scenario file, its controllers (None: all) and overrides."""

    config: str | Path
    controllers: Sequence[str] | None = None
    overrides: Overrides = None


def _metrics_of(spec: RunSpec) -> pd.DataFrame:
    return run(spec.config, spec.controllers, spec.overrides).metrics


def start_order(costs: Sequence[float]) -> list[int]:
    """The indices of ``costs`` costliest first (ties in the order given): ``run_many``'s start order."""
    return sorted(range(len(costs)), key=lambda i: -costs[i])


def run_many(specs: Sequence[RunSpec], jobs: int = 0, costs: Sequence[float] | None = None) -> Iterator[pd.DataFrame]:
    """Each spec run in memory in ``jobs`` worker processes (0: one per core), its metrics yielded in
    the order given as they arrive (a study's many one-off runs; a grid of one scenario is
    ``sweep``'s). ``costs`` (one per spec, any scale: ``workers.cost`` of its controllers, say): the
    runs start costliest first, so that the last to finish is a short one (no core idles at the end
    while another finishes a long run). An error or an interruption starts nothing more: the pending
    runs are cancelled."""
    from concurrent.futures import ProcessPoolExecutor

    if jobs < 0:
        raise ConfigError(f"run_many: jobs {jobs}: expected 0 (one per core) or more")
    specs = list(specs)
    if costs is not None and len(costs) != len(specs):
        raise ConfigError(f"run_many: {len(costs)} costs for {len(specs)} runs: expected one per run")
    order = start_order(costs) if costs is not None else range(len(specs))
    workers = max(1, min(jobs or (os.cpu_count() or 1), len(specs) or 1))
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        submitted = {i: pool.submit(_metrics_of, specs[i]) for i in order}  # (the pool starts them in this order)
        futures = [submitted[i] for i in range(len(specs))]
        for future in futures:
            yield future.result()
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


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
    from hmpc_cli.sweep.session import run_sweep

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
        extra = [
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
        if extra:
            raise ConfigError(
                f"hmpc sweep --resume {resume}: {', '.join(extra)} given too; a resumed sweep runs its own "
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
    return run_sweep(definition, root, sweep_dir, jobs, backend, scheduler, yes, hooks, state)


def release(state: dict) -> None:
    """The sweep folder's lock released, once a sweep given ``state`` ended either way."""
    from hmpc_cli.sweep.session import release as release_lock

    release_lock(state)
