"""Worker processes: a run's controllers simulated side by side, and what every pool of hmpc's shares.

``hmpc run`` on a machine with several cores simulates its controllers in spawned worker processes
(one PyBullet client each, created there), the longest first, and reports each one's progress back
to the caller's callbacks. The rollouts are the ones a serial run makes, bit for bit: a rollout
depends on its own controller's section of the scenario alone (``runner.build_reference``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

from hmpc_cli.config import ScenarioConfig
from hmpc_cli.errors import SimulationError
from hmpc_cli.rollout import Rollout

# a run simulates in workers only past this many ticks in all (a worker's start-up, ~1 s, would eat the gain)
PARALLEL_FROM_TICKS = 12_000
# relative cost of one tick by controller kind (measured on the shipped payload scenario, riccati at N = 40
# for the dynamic MPC), to start the longest simulation first; horizons scale the MPCs' part
KIND_COST = {
    "dynamic_mpc": 1.0,
    "kinematic_mpc": 0.6,
    "hierarchical_ik": 0.3,
    "osc": 0.3,
    "qp_osc": 0.5,
    "crocoddyl_mpc": 1.5,
}


def watch_parent(parent: int) -> None:
    """In a worker: exit as soon as the main process is gone (a SIGKILL gives it no chance to stop its
    pool); on Linux the kernel is asked to signal us too. Ctrl-C is left to the main process."""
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


def workers_for(config: ScenarioConfig, names: Sequence[str], jobs: int) -> int:
    """How many processes simulate ``names``: ``jobs`` (0: one per core), at most one per controller,
    and one (here, no worker) for a run shorter than ``PARALLEL_FROM_TICKS`` ticks in all."""
    from hmpc_cli.scenario import simulated_steps

    if jobs < 0:
        raise ValueError(f"jobs {jobs}: expected 0 (one per core) or more")
    wanted = jobs or (os.cpu_count() or 1)
    if jobs == 0 and simulated_steps(config) * len(names) < PARALLEL_FROM_TICKS:
        return 1
    return max(1, min(wanted, len(names)))


def cost(config: ScenarioConfig, name: str) -> float:
    """A rough relative cost of simulating controller ``name`` (longest first)."""
    section = config.controllers[name]
    base = KIND_COST.get(section.kind, 0.5)
    horizon = getattr(section, "horizon", None)
    return base * (0.5 + horizon / 80) if horizon else base


_QUEUE = None  # in a worker: where its progress goes


def _init(parent: int, queue) -> None:
    global _QUEUE
    watch_parent(parent)
    _QUEUE = queue


def _simulate(config: ScenarioConfig, name: str) -> tuple[Rollout, float]:
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.runner import build_models, simulate

    setup = build_robot_setup(config)  # checked and warned of by the main process already
    models = build_models(setup)

    def report(done: int, total: int) -> None:
        _QUEUE.put((name, done, total))

    t0 = time.perf_counter()
    rollout = simulate(config, name, report, setup=setup, models=models)
    return rollout, round(time.perf_counter() - t0, 3)


def simulate_in_workers(
    config: ScenarioConfig,
    names: Sequence[str],
    workers: int,
    progress: Callable[[str], Callable[[int, int], None] | None] | None = None,
) -> dict[str, tuple[Rollout, float]]:
    """Each controller of ``names`` simulated in one of ``workers`` spawned processes, the costliest
    first; name -> (rollout, its wall seconds). ``progress`` as ``jobs.write_run``'s: each callback is
    made here and called here, from the workers' reports. An error in a worker is raised here and
    stops the rest; so does an interruption (the workers are ended)."""
    import multiprocessing
    import queue as queues
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")
    reports = context.Queue()
    callbacks = {name: progress(name) if progress else None for name in names}
    order = sorted(names, key=lambda n: -cost(config, n))
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init, initargs=(os.getpid(), reports)
    )

    def drain() -> None:
        while True:
            try:
                name, done, total = reports.get_nowait()
            except queues.Empty:
                return
            if callbacks[name] is not None:
                callbacks[name](done, total)

    results: dict[str, tuple[Rollout, float]] = {}
    try:
        futures = {pool.submit(_simulate, config, name): name for name in order}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            drain()
            for future in finished:
                try:
                    results[futures[future]] = future.result()
                except BrokenProcessPool as exc:
                    raise SimulationError(f"a worker process died ({exc or 'killed'})") from None
    except BaseException:
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    drain()
    return {name: results[name] for name in names}
