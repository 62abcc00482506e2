"""A pytest plugin that splits the test suite's time (issue 33): inside each pytest process (both
xdist workers), the seconds (each call's wall time; one thread, so about its CPU time) and calls of the
closed loops (``runner._loop``), the run plots, the snapshots and the two calibration rows. Pool workers
that tests start are not in it.

    PYTHONPATH=experiments python -m pytest -n 2 -p suite_split_plugin -p no:randomly
    python experiments/suite_split_plugin.py          (sums the workers' files and prints the table)

Each process writes ``suite_split_<worker>.json`` into ``$SUITE_SPLIT_DIR`` (default: the system's
temporary folder).
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
import time
from pathlib import Path

TOTALS: dict[str, float] = {}


def _folder() -> Path:
    return Path(os.environ.get("SUITE_SPLIT_DIR", tempfile.gettempdir()))


def _timed(module, name: str, key: str) -> None:
    original = getattr(module, name)

    @functools.wraps(original)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            TOTALS[key] = TOTALS.get(key, 0.0) + time.perf_counter() - t0
            TOTALS[key + " calls"] = TOTALS.get(key + " calls", 0) + 1

    setattr(module, name, wrapper)


def pytest_configure(config) -> None:
    from hmpc_cli import calibration, jobs, plots, runner

    _timed(runner, "_loop", "closed loops")
    _timed(plots, "write_plots", "run plots")
    _timed(jobs, "write_snapshots", "snapshots")
    _timed(calibration, "measure", "calibration (BLAS row)")
    _timed(calibration, "measure_mix", "calibration (mix row)")


def pytest_unconfigure(config) -> None:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    (_folder() / f"suite_split_{worker}.json").write_text(json.dumps(TOTALS))


if __name__ == "__main__":
    sums: dict[str, float] = {}
    for path in sorted(_folder().glob("suite_split_*.json")):
        for key, value in json.loads(path.read_text()).items():
            sums[key] = sums.get(key, 0.0) + value
    for key in sorted(k for k in sums if not k.endswith(" calls")):
        print(f"{key:26s} {sums[key]:8.1f} s  {int(sums.get(key + ' calls', 0)):5d} calls")
