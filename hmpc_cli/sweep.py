"""Sweeps: axes expanded into runs, runs executed in worker processes, results summarised.

An axis is ``key=SPEC`` with SPEC one of ``a..b`` (integers, both ends included), ``a..b:step``
(both ends included when the step lands on b), or ``a,b,c`` (a list, any YAML values). Several
axes form a grid (their product) or, with ``zip``, are paired element by element. ``horizon`` is
the shorthand axis for the ``horizon`` of every selected MPC controller.

A sweep lives in ``results/<scenario>/sweeps/<sweep_id>/``: ``sweep.yaml`` (its definition, enough
to resume it), one run directory per point (the layout of ``hmpc run``, each written to a temporary
directory and renamed into place when complete), ``summary.csv`` (one row per run and controller:
the axis values and the metrics.csv columns) and plots of the metrics against each axis.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import hashlib
import itertools
import math
import os
import pickle
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hmpc_cli import yamlio
from hmpc_cli.errors import ConfigError, SimulationError

MAX_POINTS_WITHOUT_CONFIRMATION = 100
MAX_POINTS = 100_000
MAX_RUN_NAME = 100  # characters of a point's folder name (then shortened, with a hash of the rest)
MAX_AXIS_VALUES = 10_000
_RANGE = re.compile(r"^\s*(?P<a>[-+0-9.eE]+)\s*\.\.\s*(?P<b>[-+0-9.eE]+)\s*(?::\s*(?P<step>[-+0-9.eE]+)\s*)?$")


def parse_values(key: str, spec: str) -> list[Any]:
    """The values of one axis (see the module docstring); ConfigError on an empty or absurd range."""
    match = _RANGE.match(spec)
    if match:
        a, b, step = match.group("a"), match.group("b"), match.group("step")
        try:
            numbers = [yamlio.loads(x) for x in (a, b) + ((step,) if step else ())]
        except ConfigError:
            numbers = [None]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in numbers):
            raise ConfigError(f"axis {key}: '{spec}' is not a range of numbers (expected a..b or a..b:step)")
        start, stop = numbers[0], numbers[1]
        if step is None:
            if not (isinstance(start, int) and isinstance(stop, int)):
                raise ConfigError(f"axis {key}: '{spec}' needs a step for non-integer ends (a..b:step)")
            increment: float = 1
        else:
            increment = numbers[2]
        if increment <= 0 or not math.isfinite(increment):
            raise ConfigError(f"axis {key}: the step of '{spec}' must be positive")
        if stop < start:
            raise ConfigError(f"axis {key}: '{spec}' is empty (the end {stop} is below the start {start})")
        count = int(math.floor((stop - start) / increment + 1e-9)) + 1
        if count > MAX_AXIS_VALUES:
            raise ConfigError(f"axis {key}: '{spec}' has {count} values (at most {MAX_AXIS_VALUES})")
        if all(isinstance(x, int) for x in numbers):
            return [start + k * int(increment) for k in range(count)]
        return [round(start + k * increment, 12) for k in range(count)]
    if "," in spec:
        values = [yamlio.loads(part) for part in spec.split(",") if part.strip()]
        if not values:
            raise ConfigError(f"axis {key}: '{spec}' has no values")
        return values
    if ".." in spec:
        raise ConfigError(f"axis {key}: '{spec}' is not a range of numbers (expected a..b or a..b:step)")
    raise ConfigError(f"axis {key}: '{spec}' is neither a range (a..b, a..b:step) nor a list (a,b,c)")


def is_axis(text: str) -> bool:
    """``key=a..b`` or ``key=a,b`` (an axis) rather than a plain ``key=value`` override."""
    if "=" not in text:
        return False
    spec = text.split("=", 1)[1]
    return ".." in spec or ("," in spec and not spec.strip().startswith(("[", "{")))


@dataclass
class SweepDefinition:
    config: str  # absolute path of the scenario file
    overrides: list[str]  # applied to every run
    axes: dict[str, list[Any]]  # in order
    zip: bool = False
    controllers: list[str] = field(default_factory=list)
    fingerprint: str | None = None  # of every point's resolved runs (``fingerprint``): a resume checks it
    plots: bool = True  # each point's PNGs and snapshots (the sweep's own plots are always written)

    def count(self) -> int:
        """The number of points, without listing them."""
        lengths = [len(v) for v in self.axes.values()]
        if not lengths:
            return 1
        if self.zip:
            return lengths[0] if len(set(lengths)) == 1 else 0
        return math.prod(lengths)

    def points(self) -> list[dict[str, Any]]:
        keys = list(self.axes)
        if not keys:
            return [{}]
        if self.zip:
            lengths = {len(v) for v in self.axes.values()}
            if len(lengths) != 1:
                raise ConfigError(f"--zip: the axes have different lengths {sorted(lengths)}")
            return [dict(zip(keys, values)) for values in zip(*self.axes.values())]
        return [dict(zip(keys, values)) for values in itertools.product(*self.axes.values())]

    def dump(self) -> str:
        return yamlio.dumps(
            {
                "config": self.config,
                "overrides": self.overrides,
                "axes": self.axes,
                "zip": self.zip,
                "controllers": self.controllers,
                "fingerprint": self.fingerprint,
                "plots": self.plots,
            }
        )

    @classmethod
    def load(cls, path: Path) -> SweepDefinition:
        if not path.is_file():
            raise ConfigError(f"{path}: no sweep definition here (expected a sweep directory from hmpc sweep)")
        try:
            data = yamlio.loads(path.read_text())
        except (ConfigError, OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: not a valid sweep definition ({exc})") from None
        try:
            return cls(
                str(data["config"]),
                list(data["overrides"]),
                dict(data["axes"]),
                bool(data["zip"]),
                list(data["controllers"]),
                data.get("fingerprint"),
                bool(data.get("plots", True)),
            )
        except (KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(f"{path}: not a valid sweep definition ({exc})") from None


def definition_from_args(
    config_path: Path, args: list[str], horizon: str | None, zip_axes: bool, chosen
) -> SweepDefinition:
    """The sweep the command line asks for. Refused: no axis, an axis given twice, a key that is
    both an axis and a fixed override, and an MPC's horizon set both by ``--horizon`` and by key."""
    axes: dict[str, list[Any]] = {}
    overrides: list[str] = []
    fixed: set[str] = set()
    if horizon is not None:
        axes["horizon"] = parse_values("--horizon", horizon)
    for text in args:
        if is_axis(text):
            key, spec = (part.strip() for part in text.split("=", 1))
            if key in axes:
                raise ConfigError(
                    f"hmpc sweep: the axis '{key}' is given twice (one axis per key: a,b,c lists them all)"
                )
            axes[key] = parse_values(key, spec)
        elif "=" in text:
            key = text.split("=", 1)[0].strip()
            if key in fixed:
                raise ConfigError(f"hmpc sweep: the override '{key}' is given twice")
            fixed.add(key)
            overrides.append(text)
        else:
            raise ConfigError(f"hmpc sweep: '{text}' is neither an axis (key=a..b, key=a,b) nor an override")
    if not axes:
        raise ConfigError("hmpc sweep: no axis given (e.g. --horizon 1..20 or payload.mass_kg=4,8,12)")
    for key in fixed & set(axes):
        raise ConfigError(f"hmpc sweep: '{key}' is both an axis and a fixed override; give one or the other")
    if "horizon" in axes:
        for key in [*axes, *fixed]:
            if re.fullmatch(r"controllers\.[^.]+\.horizon", key):
                raise ConfigError(f"hmpc sweep: '{key}' and --horizon both set that horizon; give one or the other")
    if zip_axes and len({len(v) for v in axes.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise ConfigError(f"hmpc sweep: --zip needs axes of one length (got {lengths})")
    return SweepDefinition(str(Path(config_path).resolve()), overrides, axes, zip_axes, list(chosen or []))


def run_name(point: dict[str, Any]) -> str:
    """A point's folder name: its axis values, file-safe; a long one shortened with a hash."""
    if not point:
        return "base"
    parts = [f"{key}-{value}" for key, value in point.items()]
    name = re.sub(r"[^A-Za-z0-9_.,-]+", "", "_".join(parts)).lstrip(".-") or "point"
    if len(name) > MAX_RUN_NAME:
        digest = hashlib.sha256(yamlio.dumps(point).encode()).hexdigest()[:12]
        name = f"{name[: MAX_RUN_NAME - 13]}_{digest}"
    return name


def point_overrides(definition: SweepDefinition, point: dict[str, Any], horizon_controllers: list[str]) -> list[str]:
    out = list(definition.overrides)
    for key, value in point.items():
        if key == "horizon":
            out += [f"controllers.{name}.horizon={value}" for name in horizon_controllers]
        else:
            out.append(f"{key}={yamlio.dumps(value).strip().removesuffix('...').strip()}")
    return out


def horizon_controllers(config, names: list[str]) -> list[str]:
    return [n for n in names if "horizon" in type(config.controllers[n]).model_fields]


@dataclass
class Job:
    name: str
    point: dict[str, Any]
    overrides: list[str]
    units: dict[str, str] = field(default_factory=dict)  # controller -> the key of its simulation
    plots: bool = True


def unit_key(config, name: str, robot_text: str = "") -> str:
    """What controller ``name``'s run depends on: its own section of the resolved scenario and
    everything outside ``controllers`` (a run reads no other controller's settings), with the
    package version and the robot's description (``robot_text``). Points that agree on it share one
    simulation (e.g. OSC in a horizon sweep)."""
    from hmpc_cli import __version__
    from hmpc_cli.config import to_plain

    plain = to_plain(config)
    plain["controllers"] = {name: plain["controllers"][name]}
    plain.pop("name", None)
    robot = hashlib.sha256(robot_text.encode()).hexdigest()
    text = yamlio.dumps({"hmpc_cli": __version__, "robot": robot, "config": plain})
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def plan_jobs(definition: SweepDefinition) -> tuple[Any, list[str], list[Job]]:
    """Validate the sweep (every point's config loads) and list its jobs."""
    from hmpc_cli.scenario import load_scenario, select_controllers

    base = load_scenario(definition.config, definition.overrides)
    names = select_controllers(base, definition.controllers, definition.config)
    with_horizon = horizon_controllers(base, names)
    if "horizon" in definition.axes and not with_horizon:
        raise ConfigError(f"{definition.config}: --horizon: none of {', '.join(names)} has a horizon")
    jobs = []
    robot_texts: dict = {}
    for point in definition.points():
        overrides = point_overrides(definition, point, with_horizon)
        config = load_scenario(definition.config, overrides)  # refuse a bad point before anything runs
        robot_key = config.robot.model_dump_json()
        if robot_key not in robot_texts:
            robot_texts[robot_key] = _robot_text(config)
        robot_text = robot_texts[robot_key]
        units = {name: unit_key(config, name, robot_text) for name in names}
        jobs.append(Job(run_name(point), point, overrides, units, definition.plots))
    if len({j.name for j in jobs}) != len(jobs):
        raise ConfigError("the sweep has repeated points")
    return base, names, jobs


CACHE = ".cache"  # in a sweep directory: the simulations shared by several points, until all are written


def cache_file(sweep_dir: str | Path, key: str) -> Path:
    return Path(sweep_dir) / CACHE / f"{key}.pkl"


def simulate_unit(config_path: str, overrides: list[str], name: str, sweep_dir: str, key: str, source: str) -> str:
    """Simulate one controller of point ``source`` into the sweep's cache (written atomically, with
    the point's name: the runs that reuse it say where it came from, after a resume too)."""
    from hmpc_cli.runner import simulate
    from hmpc_cli.scenario import load_scenario

    config = load_scenario(config_path, overrides)
    t0 = time.perf_counter()
    rollout = simulate(config, name)
    wall = round(time.perf_counter() - t0, 3)
    target = cache_file(sweep_dir, key)
    target.parent.mkdir(exist_ok=True)
    tmp = target.with_name(f"{target.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            pickle.dump((rollout, wall, source), f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return key


def _robot_text(config) -> str:
    from hmpc_cli.robots.robot import urdf_text

    try:
        return urdf_text(config.robot)
    except Exception:  # noqa: BLE001 - load_scenario has read it already; a key without it is still a key
        return ""


def fingerprint(jobs: list[Job]) -> str:
    """One hash of every point and the resolved runs it holds: a changed scenario or URDF changes it."""
    text = yamlio.dumps([[job.name, job.units] for job in jobs])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def check_scheduler(address: str, timeout_s: float = 10.0) -> None:
    """A Dask scheduler answers at ``address`` (before the sweep creates anything)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ConfigError(
            "--backend dask needs Dask distributed: pip install -c constraints.txt -e '.[distributed]'"
        ) from None
    try:
        Client(address, timeout=f"{timeout_s}s").close()
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise ConfigError(
            f"--scheduler {address}: no Dask scheduler answered within {timeout_s:g} s ({reason})"
        ) from None


def _watch_parent(parent: int) -> None:
    """In a worker: exit as soon as the sweep's main process is gone (a SIGKILL gives it no chance to
    stop its pool); on Linux the kernel is asked to signal us too."""
    import signal
    import threading

    # Ctrl-C in a terminal reaches the whole process group: the main process handles it (it stops
    # the pool and cleans up); a worker's own KeyboardInterrupt would only print a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True, name="hmpc-parent-watch").start()


def execute_job(config_path: str, names: list[str], job: Job, sweep_dir: str) -> tuple[str, list[dict]]:
    """Write one point into ``sweep_dir/<job.name>`` (temporary directory renamed into place): the
    controllers whose simulation is in the sweep's cache are read from there (meta.json's
    ``reused_runs`` names the point each was simulated for, when another), the others simulated here."""
    from hmpc_cli.jobs import write_run
    from hmpc_cli.results import RunDirectory
    from hmpc_cli.scenario import load_scenario

    with RunDirectory(Path(sweep_dir), name=job.name) as run:
        config = load_scenario(config_path, job.overrides)
        done, reused = {}, {}
        for name in names:
            cached = cache_file(sweep_dir, job.units[name]) if name in job.units else None
            if cached is not None and cached.is_file():
                with open(cached, "rb") as f:
                    rollout, wall, source = pickle.load(f)
                done[name] = (rollout, wall)
                if source != job.name:
                    reused[name] = source
        rows = write_run(
            config,
            names,
            run.tmp,
            Path(config_path),
            job.overrides,
            done=done,
            plots=job.plots,
            sweep_point=job.point,
            reused_runs=reused,
        )
    return job.name, rows


def completed(sweep_dir: Path, jobs: list[Job]) -> set[str]:
    return {j.name for j in jobs if (sweep_dir / j.name / "metrics.csv").is_file()}


def _intact(run_dir: Path, names: list[str]) -> bool:
    """A point's folder holds a readable metrics.csv with one row per controller of the sweep."""
    import pandas as pd

    try:
        metrics = pd.read_csv(run_dir / "metrics.csv")
        return sorted(metrics["controller"].astype(str)) == sorted(names)
    except Exception:  # noqa: BLE001 - empty, truncated, not CSV, no such column: damaged
        return False


def triage(sweep_dir: Path, jobs: list[Job], names: list[str]) -> tuple[set[str], list[Path]]:
    """The points already done, and the damaged ones (a folder without an intact metrics.csv) moved
    aside to ``.damaged-<point>-<time>`` (kept, never deleted) so that they run again."""
    done, moved = set(), []
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    for job in jobs:
        folder = sweep_dir / job.name
        if not folder.exists():
            continue
        if folder.is_dir() and _intact(folder, names):
            done.add(job.name)
            continue
        target = sweep_dir / f".damaged-{job.name}-{stamp}"
        folder.rename(target)
        moved.append(target)
    return done, moved


def clean_partials(sweep_dir: Path) -> None:
    for leftover in sweep_dir.glob(".partial-*"):
        shutil.rmtree(leftover, ignore_errors=True)
    for leftover in (sweep_dir / CACHE).glob("*.tmp-*"):
        leftover.unlink(missing_ok=True)


@dataclass
class Schedule:
    """The order of a sweep's work: each distinct simulation once (``units``: key -> the first job
    needing it and the controller), then each point written as soon as all its simulations are in
    the cache. Simulations already cached (an interrupted sweep) are not run again."""

    jobs: list[Job]
    sweep_dir: Path
    names: list[str]
    units: dict[str, tuple[Job, str]] = field(default_factory=dict)
    consumers: dict[str, set[str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for job in self.jobs:
            for name in self.names:
                key = job.units[name]
                self.units.setdefault(key, (job, name))
                self.consumers.setdefault(key, set()).add(job.name)
        stale = set(p.stem for p in (self.sweep_dir / CACHE).glob("*.pkl")) - set(self.units)
        for key in stale:  # from an interrupted sweep, for points now done or changed
            cache_file(self.sweep_dir, key).unlink(missing_ok=True)

    def pending_units(self) -> list[str]:
        return [key for key in self.units if not cache_file(self.sweep_dir, key).is_file()]

    def consumed(self, job: Job) -> None:
        """``job`` is written: drop the cached simulations no other point still needs."""
        for name in self.names:
            key = job.units[name]
            self.consumers[key].discard(job.name)
            if not self.consumers[key]:
                cache_file(self.sweep_dir, key).unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # empty once the last shared simulation is written
            (self.sweep_dir / CACHE).rmdir()


def run_jobs(
    config_path: str,
    names: list[str],
    jobs: list[Job],
    sweep_dir: Path,
    workers: int,
    on_done: Callable[[str], None] | None = None,
) -> None:
    """Execute ``jobs`` in ``workers`` processes (spawned: one PyBullet client each, created there):
    the distinct simulations (``Schedule``) and the points' run directories, at most ``workers``
    tasks at a time, a point that can be written before the next simulation."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    schedule = Schedule(jobs, sweep_dir, names)
    units = schedule.pending_units()
    ready = set(schedule.units) - set(units)
    waiting = list(jobs)
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_watch_parent, initargs=(os.getpid(),)
    )
    running: dict = {}

    def submit_next() -> bool:
        for job in waiting:
            if all(job.units[n] in ready for n in names):
                waiting.remove(job)
                future = pool.submit(execute_job, config_path, names, job, str(sweep_dir))
                running[future] = ("job", job)
                return True
        if units:
            key = units.pop(0)
            job, name = schedule.units[key]
            future = pool.submit(simulate_unit, config_path, job.overrides, name, str(sweep_dir), key, job.name)
            running[future] = ("unit", key)
            return True
        return False

    try:
        while len(running) < workers and submit_next():
            pass
        while running:
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for future in done:
                kind, item = running.pop(future)
                try:
                    future.result()
                except BrokenProcessPool as exc:
                    raise SimulationError(f"a sweep worker process died ({exc or 'killed'})") from None
                if kind == "unit":
                    ready.add(item)
                else:
                    schedule.consumed(item)
                    if on_done is not None:
                        on_done(item.name)
            while len(running) < workers and submit_next():
                pass
    except BaseException:
        for future in running:
            future.cancel()
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        clean_partials(sweep_dir)
        raise
    pool.shutdown(wait=True)


def run_jobs_dask(
    config_path: str,
    names: list[str],
    jobs: list[Job],
    sweep_dir: Path,
    scheduler: str | None,
    workers: int,
    on_done: Callable[[str], None] | None = None,
) -> None:
    """Execute ``jobs`` on a Dask distributed cluster: the scheduler at ``scheduler`` (host:port), or a
    local cluster of ``workers`` single-threaded worker processes on the loopback interface. Each run
    still writes its own directory (the workers must see ``sweep_dir``: a shared file system)."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ConfigError(
            "--backend dask needs Dask distributed: pip install -c constraints.txt -e '.[distributed]'"
        ) from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=40,
        )
    client = Client(cluster if cluster is not None else scheduler)
    schedule = Schedule(jobs, sweep_dir, names)
    unit_futures = {}
    for key in schedule.pending_units():
        job, name = schedule.units[key]
        unit_futures[key] = client.submit(
            simulate_unit,
            config_path,
            job.overrides,
            name,
            str(sweep_dir),
            key,
            job.name,
            key=f"hmpc-sim-{key}",
            pure=False,
        )
    futures = {}
    for job in jobs:  # each point after its simulations (passed as arguments, so Dask orders them)
        after = [unit_futures[job.units[n]] for n in names if job.units[n] in unit_futures]
        future = client.submit(
            _execute_after,
            config_path,
            names,
            job,
            str(sweep_dir),
            *after,
            key=f"hmpc-{job.name}",
            pure=False,
        )
        futures[future] = job
    try:
        for future in as_completed(list(futures)):
            name, _ = future.result()
            schedule.consumed(futures[future])
            if on_done is not None:
                on_done(name)
    except BaseException:
        client.cancel([*futures, *unit_futures.values()])
        clean_partials(sweep_dir)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _execute_after(config_path, names, job, sweep_dir, *_simulated):
    return execute_job(config_path, names, job, sweep_dir)


def summarise(sweep_dir: Path, definition: SweepDefinition, jobs: list[Job]):
    """summary.csv: one row per run and controller, the axis values first, then the metrics."""
    import pandas as pd

    from hmpc_cli.metrics import METRIC_COLUMNS

    frames = []
    for job in jobs:
        metrics = pd.read_csv(sweep_dir / job.name / "metrics.csv")
        for key in reversed(list(definition.axes)):
            metrics.insert(0, key, [job.point[key]] * len(metrics))
        metrics.insert(0, "run", job.name)
        frames.append(metrics)
    summary = pd.concat(frames, ignore_index=True)
    summary = summary[["run", *definition.axes, *METRIC_COLUMNS]]
    summary.to_csv(sweep_dir / "summary.csv", index=False, float_format="%.9g")
    return summary


def write_sweep_plots(sweep_dir: Path, summary, axes: list[str], dt_s: float) -> list[Path]:
    """Per axis: compute time (median, p99, with the real-time line), accumulated errors and the
    applied torque's smoothness (mean step over the limit; chatter share) against it."""
    from hmpc_cli.results import pyplot

    plt = pyplot()

    paths = []
    for axis in axes:
        numeric = summary[axis].map(lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)).all()
        fig, (a_time, a_pos, a_ori, a_smooth) = plt.subplots(1, 4, figsize=(21, 4.5))
        a_chatter = a_smooth.twinx()
        others = [a for a in axes if a != axis]  # one line per controller and value of the other axes
        for group, rows in summary.groupby(["controller", *others], sort=False):
            group = group if isinstance(group, tuple) else (group,)
            label = ", ".join([str(group[0])] + [f"{k}={v}" for k, v in zip(others, group[1:])])
            rows = rows.sort_values(axis) if numeric else rows
            x = rows[axis] if numeric else rows[axis].astype(str)
            a_time.plot(x, rows["compute_time_median_ms"], "o-", label=f"{label} median")
            a_time.plot(x, rows["compute_time_p99_ms"], "s--", alpha=0.6, label=f"{label} p99")
            a_pos.plot(x, rows["accumulated_position_error_m"], "o-", label=label)
            a_ori.plot(x, rows["accumulated_orientation_error_rad"], "o-", label=label)
            (line,) = a_smooth.plot(x, rows["torque_step_mean_ratio"], "o-", label=f"{label} mean |Δτ|/limit")
            a_chatter.plot(x, 100 * rows["chatter_share"], "x:", color=line.get_color(), label=f"{label} chatter")
        a_time.axhline(dt_s * 1e3, color="r", ls="--", lw=1, label="real time (dt)")
        a_chatter.axhline(0.5, color="r", ls="--", lw=1, label="0.5 % chatter")
        a_chatter.set_ylim(bottom=0)
        a_chatter.set_ylabel("chatter share [%] (x, dotted)")
        for a, column in ((a_pos, "accumulated_position_error_m"), (a_ori, "accumulated_orientation_error_rad")):
            if (summary[column] > 0).all():
                a.set_yscale("log")
        a_time.set_ylabel("compute time per step [ms]")
        a_pos.set_ylabel("Σ‖e_pos‖ [m]")
        a_ori.set_ylabel("Σ‖e_ori‖ [rad]")
        a_smooth.set_ylabel("applied torque: mean |Δτ| / limit (o, solid)")
        for a in (a_time, a_pos, a_ori, a_smooth):
            a.set_xlabel(axis)
            a.grid(alpha=0.3)
        for a in (a_time, a_pos, a_ori):
            a.legend(fontsize=7)
        handles, labels = (
            sum(pair, []) for pair in zip(*(ax.get_legend_handles_labels() for ax in (a_smooth, a_chatter)))
        )
        a_smooth.legend(handles, labels, fontsize=7)
        fig.suptitle(f"sweep over {axis}")
        fig.tight_layout()
        path = sweep_dir / f"sweep_{re.sub(r'[^A-Za-z0-9_.-]+', '_', axis)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
