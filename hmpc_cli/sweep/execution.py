"""A sweep's jobs executed: the shared simulations into the sweep's cache, then each point written
into its run directory, in local worker processes or on Dask; interrupted sweeps triaged for resume."""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import pickle
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hmpc_cli.errors import ConfigError, SimulationError
from hmpc_cli.sweep.grid import Job
from hmpc_cli.workers import watch_parent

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


def _tcp_refused(address: str, timeout_s: float) -> str | None:
    """Why a TCP connection to ``address`` (``[tcp://]host:port``) is refused outright, or None where it
    connects, times out or is not a TCP address (left to Dask's client to judge)."""
    import socket

    scheme, _, rest = address.rpartition("://")
    host, _, port = rest.rpartition(":")
    if scheme not in ("", "tcp") or not host or not port.isdigit():
        return None
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except ConnectionRefusedError:
        return "connection refused"
    except OSError:
        return None
    return None


def check_scheduler(address: str, timeout_s: float = 10.0) -> None:
    """A Dask scheduler answers at ``address`` (before the sweep creates anything)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ConfigError(
            "--backend dask needs Dask distributed: pip install -c constraints.txt -e '.[distributed]'"
        ) from None
    refused = _tcp_refused(address, timeout_s)
    if refused:  # nothing listens there: said at once (Dask's client retries until its timeout)
        raise ConfigError(f"--scheduler {address}: no Dask scheduler there ({refused})")
    try:
        Client(address, timeout=f"{timeout_s}s").close()
    except (OSError, TimeoutError, ValueError) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise ConfigError(
            f"--scheduler {address}: no Dask scheduler answered within {timeout_s:g} s ({reason})"
        ) from None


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
        rows, _, _ = write_run(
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


def lock_sweep(sweep_dir: Path) -> int | None:
    """Take the sweep folder's advisory lock (``.lock``, holding the owner's pid) for as long as this
    process lives: a second ``hmpc sweep --resume`` of the same folder is refused, instead of the two
    deleting each other's live partial runs and both failing. Returns the lock's descriptor (None where
    the platform has no ``fcntl``)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    fd = os.open(sweep_dir / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        owner = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise ConfigError(f"{sweep_dir} is being resumed by pid {owner} (wait for it to end, or stop it)") from None
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    return fd


def clean_partials(sweep_dir: Path, only_dead: bool = False) -> None:
    """Remove the folder's partial runs (``.partial-<...>-<pid>``) and cache temporaries: all of them
    (this sweep's own, when it is interrupted), or with ``only_dead`` those whose process is gone (at
    the start of a sweep or resume: a live process's partial is never deleted, as ``hmpc run`` does)."""
    from hmpc_cli.results import _pid_alive, clean_stale_partials

    if only_dead:
        clean_stale_partials(sweep_dir)
    else:
        for leftover in sweep_dir.glob(".partial-*"):
            shutil.rmtree(leftover, ignore_errors=True)
    for leftover in (sweep_dir / CACHE).glob("*.tmp-*"):  # <name>.tmp-<pid>
        pid = leftover.name.rsplit("-", 1)[-1]
        if not only_dead or not (pid.isdigit() and _pid_alive(int(pid))):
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
        """The simulations not cached yet, in the order to run them: those several points share first
        (every point waits for them), then the costliest first (the sweep's last minutes then run the
        short ones side by side instead of one long one beside an idle core)."""
        pending = [key for key in self.units if not cache_file(self.sweep_dir, key).is_file()]

        def order(key: str) -> tuple[bool, float]:
            job, name = self.units[key]
            return len(self.consumers[key]) == 1, -job.costs.get(name, 0.0)

        return sorted(pending, key=order)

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
        max_workers=workers, mp_context=context, initializer=watch_parent, initargs=(os.getpid(),)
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
    import tempfile

    import dask

    cluster = None
    # the local workers' scratch space in a folder of this sweep's own, removed at the end (Dask's default,
    # /tmp/dask-scratch-space, was left behind: issue 30)
    scratch = tempfile.mkdtemp(prefix="hmpc-dask-")
    if scheduler is None:
        with dask.config.set({"temporary-directory": scratch}):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=40,
                local_directory=scratch,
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
        shutil.rmtree(scratch, ignore_errors=True)


def _execute_after(config_path, names, job, sweep_dir, *_simulated):
    return execute_job(config_path, names, job, sweep_dir)
