"""Writing a run: ``results/<scenario>/<run_id>/`` with the resolved config, meta.json, one
timeseries Parquet file per controller and metrics.csv (the plots: ``hmpc_cli.plots``).

A run is written into a hidden temporary directory beside its final place and renamed into place
only when everything is written, so an error or Ctrl-C leaves nothing behind and an earlier run is
never overwritten (run ids are unique; a clash gets a suffix).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import json
import os
import platform
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from hmpc_cli import yamlio
from hmpc_cli.errors import OutputError
from hmpc_cli.metrics import METRIC_COLUMNS
from hmpc_cli.rollout import Rollout

PACKAGES = (
    "hmpc_cli",
    "pin",
    "pybullet",
    "clarabel",
    "daqp",
    "numpy",
    "scipy",
    "pydantic",
    "pandas",
    "matplotlib",
    "pyarrow",
)


def results_root(text: str | Path, option: str = "--results-dir") -> Path:
    """The results root a user gave: never empty (that would be the current folder, unasked)."""
    if not str(text).strip():
        raise OutputError(f"{option}: empty; expected a folder (default: results)")
    return Path(text)


def _os_reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_partials(folder: Path) -> list[Path]:
    """Remove ``.partial-<...>-<pid>`` folders whose process is gone (killed before it could clean
    up); a live process's folder is left alone."""
    removed = []
    for leftover in folder.glob(".partial-*"):
        pid = leftover.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not _pid_alive(int(pid)) and leftover.is_dir():
            shutil.rmtree(leftover, ignore_errors=True)
            removed.append(leftover)
    return removed


def check_writable(folder: Path, needed_bytes: int = 0, option: str = "--results-dir") -> None:
    """``folder`` exists and takes a file (created and removed) and ``needed_bytes`` more."""
    probe = folder / f".probe-{os.getpid()}"
    try:
        probe.write_bytes(b"hmpc")
        probe.unlink()
        free = shutil.disk_usage(folder).free
    except OSError as exc:
        raise OutputError(f"{option}: cannot write in {folder} ({_os_reason(exc)})") from None
    if needed_bytes and free < needed_bytes:
        raise OutputError(
            f"{option}: {folder} has {free / 1e6:.1f} MB free; this run needs about {needed_bytes / 1e6:.0f} MB"
        )


def remove_empty(folders: list[Path]) -> None:
    """Remove the folders a command made (``make_folders``' list, innermost first) while empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            break


def make_folders(folder: Path, option: str = "--results-dir") -> list[Path]:
    """mkdir -p with one clear error; returns the folders it created, innermost first."""
    try:
        missing = [p for p in (folder, *folder.parents) if not p.exists()]
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = None
        with contextlib.suppress(OSError):
            blocker = next((p for p in (folder, *folder.parents) if p.is_file()), None)
        reason = f"{blocker} is not a folder" if blocker is not None else _os_reason(exc)
        raise OutputError(f"{option}: cannot create {folder} ({reason})") from None
    return missing


def stamp(now: dt.datetime | None = None) -> str:
    """A run's or a sweep's folder name: its start time."""
    return (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")


def make_unique_dir(parent: Path, name: str) -> Path:
    """Create ``parent/name``, or the next free ``name_<k>`` if it exists: never an existing folder,
    even when another process creates one of the same name at the same instant (mkdir is atomic)."""
    candidate, k = parent / name, 1
    while True:
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            k += 1
            candidate = parent / f"{name}_{k}"


class RunDirectory:
    """Context manager: a temporary run directory, renamed into place on success, removed on failure.

    ``parent``: where the run goes (``<results>/<scenario>`` for ``hmpc run``, the sweep's folder for
    a sweep's point). The final name is ``name`` when given (a sweep's point: an existing one is an
    error), else the start time, with ``_<k>`` when taken (a run never replaces an earlier one).
    Entering checks the location first (it can be created and written, with ``needed_bytes`` free),
    so a run that cannot be kept is refused before it simulates; it also removes the temporary
    folders of runs whose process was killed (SIGKILL leaves no chance to clean up)."""

    def __init__(
        self,
        parent: Path,
        name: str | None = None,
        now: dt.datetime | None = None,
        needed_bytes: int = 0,
    ) -> None:
        self.parent = Path(parent)
        self.fixed = name is not None
        self.stamp = name if name is not None else stamp(now)
        self.run_id = self.stamp
        self.final: Path = self.parent / self.stamp
        self.tmp: Path = self.parent / f".partial-{self.stamp}-{os.getpid()}"
        self.needed_bytes = needed_bytes
        self._created: list[Path] = []  # folders this run made, innermost first

    def __enter__(self) -> RunDirectory:
        self._created = make_folders(self.parent)
        try:
            check_writable(self.parent, self.needed_bytes)
            clean_stale_partials(self.parent)
            shutil.rmtree(self.tmp, ignore_errors=True)  # this process's own leftover, if any
            try:
                self.tmp.mkdir()
            except OSError as exc:
                raise OutputError(f"--results-dir: cannot create {self.tmp} ({_os_reason(exc)})") from None
        except BaseException:
            self._remove_created()
            raise
        return self

    def _remove_created(self) -> None:
        remove_empty(self._created)  # leave no empty results tree behind either

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self._remove_created()
            if isinstance(exc, OSError) and not exc.filename:  # a full disk (ENOSPC) names no file: name the folder
                raise OutputError(f"{self.parent}: {_os_reason(exc)} (while writing the run)") from None
            return
        suffix = 1
        while True:  # never replace an earlier run, nor one finishing at the same instant
            while self.final.exists() and not self.fixed:
                suffix += 1
                self.run_id = f"{self.stamp}_{suffix}"
                self.final = self.parent / self.run_id
            try:
                self.tmp.rename(self.final)
                return
            except OSError as exc:
                taken = exc.errno in (errno.EEXIST, errno.ENOTEMPTY) and self.final.exists()
                if taken and not self.fixed:
                    continue  # taken between the check and the rename: the next suffix
                shutil.rmtree(self.tmp, ignore_errors=True)
                self._remove_created()
                reason = "it exists" if taken else _os_reason(exc)
                raise OutputError(f"cannot move the run into {self.final} ({reason})") from None


def estimated_bytes(steps: int, controllers: int, joints: int) -> int:
    """A generous estimate of a run's files: compressed float32 time series (~6 bytes per value) of
    ~(30 + 10 n) columns, and ~3 MB of plots and metadata."""
    return int(steps * controllers * (30 + 10 * joints) * 6 + 3e6)


def git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
        if out.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def write_meta(path: Path, **fields) -> None:
    meta = {
        "command": sys.argv,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": package_versions(),
        **fields,
    }
    path.write_text(json.dumps(meta, indent=2, default=str) + "\n")


def write_config(path: Path, plain: dict) -> None:
    path.write_text(yamlio.dumps(plain))


def timeseries_frame(r: Rollout):
    import pandas as pd

    n = r.q.shape[1]
    cols: dict[str, np.ndarray | list] = {"t_s": r.t}
    for i, ax in enumerate("xyz"):
        cols[f"position_desired_{ax}_m"] = r.position_desired[:, i]
        cols[f"position_{ax}_m"] = r.position[:, i]
    for i, ax in enumerate("xyzw"):
        cols[f"quaternion_desired_{ax}"] = r.quaternion_desired[:, i]
        cols[f"quaternion_{ax}"] = r.quaternion[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"position_error_{ax}_m"] = r.position_error[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"orientation_error_{ax}_rad"] = r.orientation_error[:, i]
    cols["position_error_norm_m"] = np.linalg.norm(r.position_error, axis=1)
    cols["orientation_error_norm_rad"] = np.linalg.norm(r.orientation_error, axis=1)
    for name, arr, unit in (
        ("q", r.q, "rad"),
        ("dq", r.dq, "rad_s"),
        ("q_command", r.q_command, "rad"),
        ("dq_command", r.dq_command, "rad_s"),
        ("tau_demanded", r.tau_demanded, "nm"),
        ("tau_applied", r.tau_applied, "nm"),
    ):
        for j in range(n):
            cols[f"{name}_{j + 1}_{unit}"] = arr[:, j]
    for j in range(n):
        cols[f"q_nominal_{j + 1}_rad"] = r.q_nominal[:, j]
    cols["compute_time_ms"] = r.compute_time_s * 1e3
    for phase, seconds in r.timings_s.items():
        cols[f"{phase}_time_ms"] = seconds * 1e3
    cols["solver_iterations"] = r.iterations
    cols["solver_status"] = r.status
    cols["solver_failed"] = r.solver_failed
    cols["nominal_fallback"] = r.nominal_fallback
    cols["nominal_rollout"] = r.nominal_rollout
    return pd.DataFrame(cols)


def write_timeseries(path: Path, r: Rollout) -> None:
    """The time series as Parquet, for plots and analysis (``pandas.read_parquet`` reads it): the
    signals as float32 (7 significant digits: 30 nm on a metre, 1e-6 N m on 10 N m) with the byte-
    stream-split encoding and zstd, ``t_s`` as float64; the metrics are computed from the float64
    rollout, not from this file. The main job's three 30 s series: 43 MB of float64 zstd, 28 MB
    with the byte-stream split, ~12 MB as float32 (2026-12-16)."""
    frame = timeseries_frame(r)
    signals = [c for c in frame.columns if frame[c].dtype == np.float64 and c != "t_s"]
    frame[signals] = frame[signals].astype(np.float32)
    floats = [c for c in frame.columns if frame[c].dtype.kind == "f"]
    others = [c for c in frame.columns if c not in floats]
    frame.to_parquet(
        path, index=False, compression="zstd", use_byte_stream_split=floats, use_dictionary=others or False
    )


def write_metrics(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    pd.DataFrame(rows, columns=METRIC_COLUMNS).to_csv(path, index=False, float_format="%.9g")


POSITION_KINDS = ("hierarchical_ik", "kinematic_mpc")  # the rest command torques


def read_rollout(run_dir: Path, controller: str) -> Rollout:
    """One controller's rollout read back from a run directory (the inverse of ``timeseries_frame``,
    at the file's float32 precision): its ``timeseries_<controller>.parquet``, with the kind, tick and
    limits from the run's config.yaml. For pictures and analysis; the metrics of the run are those of
    metrics.csv, computed from the float64 rollout."""
    import pandas as pd

    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    path = run_dir / f"timeseries_{controller}.parquet"
    try:
        config = yamlio.loads(config_path.read_text())
        frame = pd.read_parquet(path)
    except FileNotFoundError as exc:
        raise OutputError(f"{exc.filename}: not found (is {run_dir} a run directory of '{controller}'?)") from None
    except Exception as exc:  # noqa: BLE001 - yaml and pyarrow raise their own kinds on a damaged file
        raise OutputError(f"{run_dir}: a damaged run ({type(exc).__name__}: {str(exc)[:120]})") from None
    cfg = (config.get("controllers") or {}).get(controller) or {}
    robot = config.get("robot") or {}

    def block(name: str, count: int, unit: str = "") -> np.ndarray:
        cols = [f"{name}_{i}{unit}" for i in range(1, count + 1)]
        return frame[cols].to_numpy(np.float64)

    n = sum(1 for c in frame.columns if c.startswith("tau_applied_"))
    K = len(frame)
    xyz = [f"_{a}_m" for a in "xyz"]
    positions = {k: frame[[f"{k}{s}" for s in xyz]].to_numpy(np.float64) for k in ("position_desired", "position")}
    quaternions = {
        key: frame[[f"{key}_{a}" for a in "xyzw"]].to_numpy(np.float64) for key in ("quaternion_desired", "quaternion")
    }
    limits = robot.get("position_limits_rad") or {}

    def limit(value, default: float) -> np.ndarray:
        return np.array(value, float) if isinstance(value, list) and len(value) == n else np.full(n, default)

    phases = [c[: -len("_time_ms")] for c in frame.columns if c.endswith("_time_ms") and c != "compute_time_ms"]
    acceleration = robot.get("acceleration_limits_rad_s2")
    return Rollout(
        controller=controller,
        kind=str(cfg.get("kind", "")),
        mode="position" if cfg.get("kind") in POSITION_KINDS else "torque",
        dt=float((config.get("simulation") or {}).get("dt_s", 0.001)),
        t=frame["t_s"].to_numpy(np.float64),
        position_desired=positions["position_desired"],
        position=positions["position"],
        quaternion_desired=quaternions["quaternion_desired"],
        quaternion=quaternions["quaternion"],
        position_error=frame[[f"position_error{s}" for s in xyz]].to_numpy(np.float64),
        orientation_error=frame[[f"orientation_error_{a}_rad" for a in "xyz"]].to_numpy(np.float64),
        q=block("q", n, "_rad"),
        dq=block("dq", n, "_rad_s"),
        q_command=block("q_command", n, "_rad"),
        dq_command=block("dq_command", n, "_rad_s"),
        tau_demanded=block("tau_demanded", n, "_nm"),
        tau_applied=block("tau_applied", n, "_nm"),
        compute_time_s=frame["compute_time_ms"].to_numpy(np.float64) / 1e3,
        timings_s={phase: frame[f"{phase}_time_ms"].to_numpy(np.float64) / 1e3 for phase in phases},
        q_nominal=block("q_nominal", n, "_rad"),
        iterations=frame["solver_iterations"].to_numpy(),
        solver_failed=frame["solver_failed"].to_numpy(bool) if "solver_failed" in frame else np.zeros(K, bool),
        nominal_fallback=frame["nominal_fallback"].to_numpy(bool),
        nominal_rollout=frame["nominal_rollout"].to_numpy(bool),
        status=[str(s) for s in frame["solver_status"]],
        limits={
            "lower_rad": limit(limits.get("lower"), -np.inf),
            "upper_rad": limit(limits.get("upper"), np.inf),
            "velocity_rad_s": limit(robot.get("velocity_limits_rad_s"), np.inf),
            "torque_nm": limit(robot.get("torque_limits_nm"), np.inf),
            "acceleration_rad_s2": np.array(acceleration, float) if isinstance(acceleration, list) else None,
        },
    )
