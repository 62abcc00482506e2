"""Issue 15: what happens after the scenario file is read. Every bad case exits non-zero with one line
naming the culprit, no traceback, nothing written outside the results root, no partial or orphaned
state, no earlier result changed."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from hmpc_cli import sweep as sw
from hmpc_cli.cli import app
from tests.conftest import small_scenario

runner = CliRunner()
SHORT = "simulation.duration_s=0.02"


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _refused(result, *fragments: str) -> None:
    assert result.exit_code != 0, result.output
    assert "Traceback" not in result.output and result.exception is None or isinstance(result.exception, SystemExit)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines and lines[-1].startswith("error: "), result.stderr
    for fragment in fragments:
        assert fragment in result.stderr, result.stderr


def _files_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*")) if folder.exists() else []


@pytest.fixture
def scenario(write_scenario):
    data = small_scenario()
    data["controllers"] = {"osc": {}}
    return write_scenario(data)


# -- names: nothing outside the results root ------------------------------------------------------------
@pytest.mark.parametrize("name", ["..", ".", "a/b", "../x", ".hidden", "-x", "a\nb", "", "x" * 65])
def test_a_scenario_name_that_is_no_folder_name_is_refused(scenario, tmp_path, name):
    out = tmp_path / "out" / "results"
    result = _invoke("run", scenario, f"name={json.dumps(name)}", SHORT, "--results-dir", out, "-q")
    _refused(result, "name")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["x/../../..", "", "a\nb", ".."])
def test_a_controller_name_that_is_no_file_name_is_refused(write_scenario, tmp_path, name):
    data = small_scenario()
    data["controllers"] = {name: {"kind": "osc"}}
    result = _invoke("run", write_scenario(data), SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, "controller name")
    assert not (tmp_path / "res").exists()


def test_a_sweep_of_a_scenario_named_dotdot_writes_nothing(write_scenario, tmp_path):
    data = small_scenario(name="..")
    result = _invoke("sweep", write_scenario(data), "payload.mass_kg=0,1", SHORT, "--results-dir", tmp_path / "r", "-q")
    _refused(result, "name")
    assert _files_under(tmp_path) == [tmp_path / "scenario.yaml"]


def test_a_long_axis_value_gives_a_short_folder_name():
    name = sw.run_name({"description": "x" * 500})
    assert len(name) <= sw.MAX_RUN_NAME and name != sw.run_name({"description": "x" * 499})


# -- the output location, checked before anything is simulated ----------------------------------------------
@pytest.mark.parametrize("command", ["run", "sweep"])
def test_results_dir_that_is_a_file(scenario, tmp_path, command):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    extra = ["payload.mass_kg=0,1"] if command == "sweep" else []
    result = _invoke(command, scenario, *extra, SHORT, "--results-dir", blocker / "sub", "-q")
    _refused(result, "--results-dir", str(blocker), "not a folder")
    assert blocker.read_text() == "keep me"
    assert _files_under(tmp_path) == sorted([blocker, scenario])


def test_a_results_dir_name_too_long_for_the_file_system(scenario, tmp_path):
    result = _invoke("run", scenario, SHORT, "--results-dir", tmp_path / ("x" * 300), "-q")
    _refused(result, "--results-dir", "too long")


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_an_empty_results_dir_is_refused(scenario, tmp_path, command, monkeypatch):
    monkeypatch.chdir(tmp_path)
    extra = ["payload.mass_kg=0,1"] if command == "sweep" else []
    result = _invoke(command, scenario, *extra, SHORT, "--results-dir", "", "-q")
    _refused(result, "--results-dir", "empty")
    assert _files_under(tmp_path) == [scenario]


def test_results_dir_under_proc(scenario):
    result = _invoke("run", scenario, SHORT, "--results-dir", "/proc/hmpc-results", "-q")
    _refused(result, "--results-dir", "/proc/hmpc-results")


def test_a_disk_without_room_for_the_run_is_refused_before_simulating(scenario, tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    from hmpc_cli import runner as hmpc_runner

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _p: usage(10**9, 10**9 - 1000, 1000))
    monkeypatch.setattr(hmpc_runner, "simulate", lambda *a, **k: pytest.fail("simulated although it cannot keep it"))
    result = _invoke("run", scenario, SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, "MB free", "needs about")
    assert not (tmp_path / "res").exists()


def test_a_disk_without_room_for_the_sweep_is_refused_before_any_point(scenario, tmp_path, monkeypatch):
    """Issue 30 D: the sweep gets the up-front free-space estimate the run has (every point's)."""
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _p: usage(10**12, 10**12 - 5 * 10**6, 5 * 10**6))
    result = _invoke("sweep", scenario, "payload.mass_kg=0,1,2", SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, "MB free", "needs about")
    assert not (tmp_path / "res").exists()


def test_the_folder_removed_mid_run_is_one_line(scenario, tmp_path, monkeypatch):
    import shutil

    from hmpc_cli import plots

    original = plots.write_plots

    def remove_then_plot(directory, rollouts, *args):
        shutil.rmtree(directory)
        return original(directory, rollouts, *args)

    monkeypatch.setattr(plots, "write_plots", remove_then_plot)
    result = _invoke("run", scenario, SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, ".partial-")
    assert not list((tmp_path / "res").rglob("*"))


def test_a_dask_scheduler_that_is_not_there_is_refused_before_the_sweep_dir(scenario, tmp_path):
    pytest.importorskip("distributed")
    started = time.monotonic()
    result = _invoke(
        "sweep", scenario, "payload.mass_kg=0,1", SHORT, "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9",
        "--results-dir", tmp_path / "res", "-q",
    )  # fmt: skip
    _refused(result, "--scheduler", "127.0.0.1:9")
    assert not (tmp_path / "res").exists()
    assert time.monotonic() - started < 60


# -- inputs that would eat memory or time -----------------------------------------------------------------
def test_a_duration_beyond_the_tick_limit_is_refused(scenario, tmp_path):
    result = _invoke("run", scenario, "simulation.duration_s=1e9", "--results-dir", tmp_path / "res", "-q")
    _refused(result, "simulation.duration_s")
    result = _invoke("run", scenario, "simulation.duration_s=5000", "--results-dir", tmp_path / "res", "-q")
    _refused(result, "simulation.duration_s", "ticks")
    assert not (tmp_path / "res").exists()


def test_a_trajectory_longer_than_the_tick_limit_is_refused(write_scenario, tmp_path):
    data = small_scenario()
    data["trajectory"]["waypoints"][0]["dwell_s"] = 20_000.0
    _refused(_invoke("run", write_scenario(data), "--results-dir", tmp_path / "res", "-q"), "trajectory", "ticks")


def test_a_tick_longer_than_the_run_is_refused(scenario, tmp_path):
    result = _invoke("run", scenario, "simulation.dt_s=0.01", "simulation.duration_s=0.005", "--results-dir", tmp_path)
    _refused(result, "simulation.duration_s", "shorter than one tick")


def test_an_alias_bomb_is_refused_quickly(write_scenario, tmp_path):
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    text = "\n".join(lines) + "\n" + yaml.safe_dump(small_scenario())
    started = time.monotonic()
    result = _invoke("run", write_scenario(text), "--results-dir", tmp_path / "res", "-q")
    _refused(result, "aliases are expanded")
    assert time.monotonic() - started < 10 and len(result.stderr) < 500


def test_many_aliases_are_refused(write_scenario, tmp_path):
    text = "x: &x 1\nmany: [" + ", ".join(["*x"] * 2000) + "]\n"
    _refused(_invoke("run", write_scenario(text), "--results-dir", tmp_path / "res", "-q"), "aliases")


def test_a_huge_file_is_refused_without_reading_it(write_scenario, tmp_path):
    path = write_scenario(yaml.safe_dump(small_scenario()) + "#" + "x" * 3_000_000 + "\n")
    result = _invoke("run", path, "--results-dir", tmp_path / "res", "-q")
    _refused(result, str(path), "MB")
    assert len(result.stderr) < 300


def test_a_huge_value_is_not_echoed(scenario, tmp_path):
    result = _invoke("run", scenario, f"description={'y' * 100_000}", f"payload.mass_kg={'z' * 100_000}", "-q")
    _refused(result, "payload.mass_kg")
    assert len(result.stderr) < 600


def test_a_huge_grid_without_yes_is_refused_before_validating_points(scenario, tmp_path, monkeypatch):
    monkeypatch.setattr(sw, "plan_jobs", lambda *_: pytest.fail("validated the points first"))
    result = _invoke("sweep", scenario, "payload.mass_kg=0..9999", "simulation.dt_s=0.001,0.002", "-q")
    _refused(result, "20000 runs", "--yes")


# -- types are not converted -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("controllers.kinematic_mpc.horizon=true", "controllers.kinematic_mpc.horizon"),
        ("controllers.kinematic_mpc.horizon=10.0", "controllers.kinematic_mpc.horizon"),
        ("payload.known_fraction=false", "payload.known_fraction"),
        ("tasks.0.kp=[true,true,true]", "tasks.0.kp"),
        ('payload.mass_kg="12"', "payload.mass_kg"),
        ("simulation.dt_s=yes", "simulation.dt_s"),
        ("trajectory.waypoints.0.duration_s='1.5'", "trajectory.waypoints.0.duration_s"),
    ],
)
def test_wrong_types_are_refused_not_converted(write_scenario, tmp_path, override, key):
    data = small_scenario(payload={"mass_kg": 1.0})
    data["controllers"] = {"osc": {}, "kinematic_mpc": {"horizon": 3}}
    result = _invoke("run", write_scenario(data), override, "--results-dir", tmp_path / "res", "-q")
    _refused(result, key)
    assert not (tmp_path / "res").exists()


def test_an_integer_where_a_float_is_expected_is_fine(write_scenario, tmp_path):
    from hmpc_cli.scenario import load_scenario

    data = small_scenario(payload={"mass_kg": 12})
    config = load_scenario(write_scenario(data), ["simulation.duration_s=1"])
    assert config.payload.mass_kg == 12.0 and config.simulation.duration_s == 1.0


# -- sweeps run what they say ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["payload.mass_kg=1,2", "payload.mass_kg=3,4"], "given twice"),
        (["--horizon", "1..3", "controllers.kinematic_mpc.horizon=4..5"], "--horizon both set"),
        (["--horizon", "1..3", "controllers.kinematic_mpc.horizon=4"], "--horizon both set"),
        (["payload.mass_kg=1,2", "payload.mass_kg=3"], "both an axis and a fixed override"),
        (["--zip", "payload.mass_kg=1,2", "simulation.dt_s=0.001,0.002,0.004"], "--zip"),
    ],
)
def test_sweeps_that_would_run_something_else_are_refused(write_scenario, tmp_path, args, message):
    data = small_scenario(payload={"mass_kg": 1.0})
    data["controllers"] = {"osc": {}, "kinematic_mpc": {"horizon": 3}}
    result = _invoke("sweep", write_scenario(data), *args, SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, message)
    assert not (tmp_path / "res").exists()


def _small_sweep(scenario: Path, tmp_path: Path) -> Path:
    result = _invoke(
        "sweep", scenario, "payload.mass_kg=0,1", SHORT, "--jobs", "1", "--no-plots", "--results-dir", tmp_path, "-q"
    )
    assert result.exit_code == 0, result.output
    return next((tmp_path / "small" / "sweeps").iterdir())


@pytest.mark.slow
def test_resume_refuses_extra_arguments_and_an_edited_scenario(scenario, tmp_path):
    sweep_dir = _small_sweep(scenario, tmp_path)
    before = (sweep_dir / "summary.csv").read_text()
    for extra in (["payload.mass_kg=5,6"], [str(scenario)], ["--horizon", "1,2"], ["-c", "osc"]):
        args = [*extra, "--resume", sweep_dir, "-q"] if extra[0] == str(scenario) else ["--resume", sweep_dir, *extra]
        _refused(_invoke("sweep", *args), "--resume", "start a new sweep")
    data = yaml.safe_load(scenario.read_text())
    data["tasks"][0]["kp"] = [90, 90, 90]
    scenario.write_text(yaml.safe_dump(data))
    _refused(_invoke("sweep", "--resume", sweep_dir, "-q"), "changed since this sweep started")
    assert (sweep_dir / "summary.csv").read_text() == before


@pytest.mark.slow
def test_resume_reruns_damaged_points_and_keeps_the_damaged_copies(scenario, tmp_path):
    result = _invoke(
        "sweep", scenario, "payload.mass_kg=0,1,2", SHORT, "--jobs", "1", "--no-plots", "--results-dir", tmp_path, "-q"
    )
    assert result.exit_code == 0, result.output
    sweep_dir = next((tmp_path / "small" / "sweeps").iterdir())
    summary = pd.read_csv(sweep_dir / "summary.csv")
    (sweep_dir / "payload.mass_kg-1" / "metrics.csv").write_text("")
    (sweep_dir / "payload.mass_kg-2" / "metrics.csv").write_bytes(b"\x00\x01 not csv \xff")
    intact = (sweep_dir / "payload.mass_kg-0" / "meta.json").read_text()
    result = _invoke("sweep", "--resume", sweep_dir, "-q")
    assert result.exit_code == 0, result.output
    assert result.stderr.count("moved aside") == 2
    for m in (1, 2):
        assert len(list(sweep_dir.glob(f".damaged-payload.mass_kg-{m}-*"))) == 1
    assert (sweep_dir / "payload.mass_kg-0" / "meta.json").read_text() == intact  # the intact point untouched
    again = pd.read_csv(sweep_dir / "summary.csv")
    assert again["accumulated_position_error_m"].tolist() == pytest.approx(
        summary["accumulated_position_error_m"].tolist(), rel=1e-9
    )


def test_triage_tells_intact_points_from_damaged_ones(tmp_path):
    jobs = [sw.Job(f"p{k}", {"k": k}, []) for k in range(6)]
    good = "controller,accumulated_position_error_m\nosc,1.0\nkinematic_mpc,2.0\n"
    contents = {
        "p0": good,
        "p1": "",
        "p2": "controller,accumulated_position_error_m\nosc,1.0\n",  # a controller short
        "p3": None,  # no metrics.csv
        "p4": "\x00garbage",
    }
    for name, text in contents.items():
        (tmp_path / name).mkdir()
        if text is not None:
            (tmp_path / name / "metrics.csv").write_text(text)
    (tmp_path / "p5").write_text("a file where a point's folder belongs")
    done, moved = sw.triage(tmp_path, jobs, ["osc", "kinematic_mpc"])
    assert done == {"p0"}
    assert sorted(p.name.rsplit("-", 2)[0] for p in moved) == [f".damaged-p{k}" for k in range(1, 6)]
    assert all(p.exists() for p in moved) and not any((tmp_path / f"p{k}").exists() for k in range(1, 6))


# -- signals ---------------------------------------------------------------------------------------------------
def _hmpc(*args, cwd: Path) -> subprocess.Popen:
    # Ctrl-C's handler as a terminal gives it: a suite started in the background (a shell's `&`) passes
    # its processes SIGINT ignored, and the signal tests would then test nothing
    code = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from hmpc_cli.cli import main; sys.argv = ['hmpc', *sys.argv[1:]]; main()"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_for(condition, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.1)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_clean_up_like_ctrl_c(scenario, tmp_path, signum):
    process = _hmpc(
        "run", scenario, "simulation.duration_s=20", "--no-plots", "--results-dir", tmp_path / "res", "-q", cwd=tmp_path
    )
    _wait_for(lambda: list((tmp_path / "res").glob("small/.partial-*/config.yaml")))
    process.send_signal(signum)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signum, err
    assert "interrupted" in err and "Traceback" not in err
    assert not list((tmp_path / "res").rglob(".partial-*"))


@pytest.mark.slow
def test_a_run_in_worker_processes_stops_them_and_cleans_up_on_sigterm(write_scenario, tmp_path):
    """Two controllers, 40 s of simulation in all: each in a worker process (``hmpc run -j``'s default);
    SIGTERM ends the workers with the run, and nothing is left."""
    path = write_scenario(small_scenario())
    process = _hmpc(
        "run", path, "simulation.duration_s=20", "--no-plots", "--results-dir", tmp_path / "res", "-q", cwd=tmp_path
    )
    _wait_for(lambda: list((tmp_path / "res").glob("small/.partial-*/config.yaml")))
    _wait_for(lambda: len(_children(process.pid)) >= 2)  # the workers (and multiprocessing's tracker)
    workers = _children(process.pid)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, err
    assert "interrupted" in err and "Traceback" not in err
    assert not list((tmp_path / "res").rglob(".partial-*"))
    _wait_for(lambda: not any(Path(f"/proc/{pid}").exists() for pid in workers), timeout_s=10)


def test_a_killed_runs_partial_folder_is_removed_by_the_next_run(scenario, tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / "res" / "small" / f".partial-20260101-000000-{dead.pid}"
    stale.mkdir(parents=True)
    (stale / "config.yaml").write_text("left by a SIGKILL")
    alive = tmp_path / "res" / "small" / f".partial-20260101-000000-{os.getpid()}"
    alive.mkdir()
    result = _invoke("run", scenario, SHORT, "--no-plots", "--results-dir", tmp_path / "res", "-q")
    assert result.exit_code == 0, result.output
    assert not stale.exists() and alive.exists()  # a running process's folder is left alone


def _children(pid: int) -> set[int]:
    found = set()
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            fields = dict(line.split(":\t", 1) for line in status.read_text().splitlines() if ":\t" in line)
        except OSError:
            continue
        if fields.get("PPid", "").strip() == str(pid):
            found.add(int(status.parent.name))
    return found


def _cpu_s(pid: int) -> float:
    """The CPU seconds process ``pid`` has used (0 once it is gone): a worker that has used some is
    simulating, whatever the machine's speed."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _workers(pid: int) -> set[int]:
    """The sweep's worker processes (multiprocessing's resource tracker is not one)."""
    out = set()
    for child in _children(pid):
        try:
            if "resource_tracker" not in Path(f"/proc/{child}/cmdline").read_text():
                out.add(child)
        except OSError:
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in state


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_workers_exit_when_the_sweep_is_killed(scenario, tmp_path):
    process = _hmpc(
        "sweep", scenario, "payload.mass_kg=0,1,2,3", "simulation.duration_s=20", "--jobs", "2",
        "--results-dir", tmp_path / "res", "-q", cwd=tmp_path,
    )  # fmt: skip
    _wait_for(lambda: len(_workers(process.pid)) >= 2)
    workers = _workers(process.pid)
    _wait_for(lambda: all(_cpu_s(p) > 1.0 for p in workers), 60)  # both are simulating
    assert len(workers) >= 2 and all(_alive(p) for p in workers)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    _wait_for(lambda: not any(_alive(p) for p in workers), 30)  # they see it and exit (else: timed out)


def test_a_stopped_sweep_keeps_a_point_a_worker_finished_before_the_main_process_heard_of_it(tmp_path):
    """A Ctrl-C between a worker putting a point in place and the main process hearing of it: the point
    is counted on disk, the folder kept for a resume (it was removed with the finished point, seen once
    in CI); a folder with no finished point is still removed."""
    from types import SimpleNamespace

    from hmpc_cli.sweep import session

    jobs = [SimpleNamespace(name="mass-0"), SimpleNamespace(name="mass-1")]
    kept = tmp_path / "kept"
    (kept / "mass-0").mkdir(parents=True)
    (kept / "mass-0" / "metrics.csv").write_text("controller\nosc\n")
    state = {"sweep_dir": kept, "total": 2, "done": 0}
    session._discard_if_empty(state, True, [], jobs)
    assert kept.is_dir() and state["done"] == 1
    empty = tmp_path / "empty"
    (empty / ".partial-mass-1-123").mkdir(parents=True)
    state = {"sweep_dir": empty, "total": 2, "done": 0}
    session._discard_if_empty(state, True, [], jobs)
    assert not empty.exists() and state["done"] == 0


@pytest.mark.slow
def test_an_interrupted_sweep_prints_its_folder_and_the_resume_command(scenario, tmp_path):
    # four points one after the other: the signal lands while some are left (with two, the second
    # 0.3 s point could finish before the poll saw the first)
    process = _hmpc(
        "sweep", scenario, "payload.mass_kg=0,1,2,3", "simulation.duration_s=0.3", "--jobs", "1", "--no-plots",
        "--results-dir", tmp_path / "res", cwd=tmp_path,
    )  # fmt: skip
    _wait_for(lambda: list((tmp_path / "res").glob("small/sweeps/*/payload.mass_kg-*/metrics.csv")))
    os.killpg(process.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to the whole group, workers too
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    sweep_dir = next((tmp_path / "res" / "small" / "sweeps").iterdir())
    assert f"resume with: hmpc sweep --resume {sweep_dir}" in err
    assert "Traceback" not in err
    assert not list(sweep_dir.glob(".partial-*"))
    result = _invoke("sweep", "--resume", sweep_dir, "-q")
    assert result.exit_code == 0 and len(pd.read_csv(sweep_dir / "summary.csv")) == 4


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_a_worker_killed_mid_sweep_is_one_line_and_leaves_nothing(scenario, tmp_path):
    process = _hmpc(
        "sweep", scenario, "payload.mass_kg=0,1", "simulation.duration_s=20", "--jobs", "1",
        "--results-dir", tmp_path / "res", "-q", cwd=tmp_path,
    )  # fmt: skip
    _wait_for(lambda: _workers(process.pid))
    workers = _workers(process.pid)
    _wait_for(lambda: all(_cpu_s(p) > 1.0 for p in workers), 60)  # the worker is simulating
    for pid in workers:
        os.kill(pid, signal.SIGKILL)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 1, err
    assert "error: " in err and "worker process died" in err and "Traceback" not in err
    assert not (tmp_path / "res").exists() or not list((tmp_path / "res").rglob("*.parquet"))


# -- smaller ------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_bench_budget_must_be_positive_seconds(tmp_path, value):
    _refused(_invoke("bench", "--budget", value, "--out", tmp_path / "b.csv", "-q"), "--budget")
    assert not (tmp_path / "b.csv").exists()


def test_a_floating_base_is_taken_as_fixed_with_a_warning(tmp_path, caplog):
    """A mobile base's floating joint (issue 29): the arm runs on a base that stands still, and a
    warning names the joint (it was refused before)."""
    example_robot_data = pytest.importorskip("example_robot_data")
    source = Path(example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf"))
    urdf = (source / "ur_description/urdf/ur5_robot.urdf").read_text()
    (tmp_path / "floating.urdf").write_text(
        urdf.replace('<joint name="world_joint" type="fixed">', '<joint name="world_joint" type="floating">')
    )
    data = small_scenario()
    data["robot"] = {"urdf": "floating.urdf", "ee_frame": "tool0", "package_dirs": [str(source)]}
    data["controllers"] = {"osc": {}}
    path = tmp_path / "floating.yaml"
    path.write_text(yaml.safe_dump(data))
    with caplog.at_level(logging.WARNING, logger="hmpc"):
        result = _invoke("run", path, SHORT, "--results-dir", tmp_path / "res", "-q")
    assert result.exit_code == 0, result.output
    assert "floating joint(s) taken as fixed" in caplog.text and "world_joint" in caplog.text
    assert (tmp_path / "res").exists()


@pytest.mark.parametrize("where", ["a file", "/proc"])
def test_bench_refuses_an_output_it_cannot_write_before_timing_anything(tmp_path, where, monkeypatch):
    from hmpc_cli import bench

    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: pytest.fail("timed although it cannot keep the table"))
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    out = blocker / "b.csv" if where == "a file" else Path("/proc/hmpc-bench/b.csv")
    _refused(_invoke("bench", "--out", out, "--duration", "0.01", "-q"), "--out")
    assert blocker.read_text() == "keep me"


def test_a_horizon_whose_dense_qp_would_not_fit_is_refused(write_scenario, tmp_path):
    data = small_scenario(joint_impedance={"kp": [100.0] * 6, "kd": [20.0] * 6})
    data["controllers"] = {"dynamic_mpc": {"horizon": 1000, "formulation": "condensed"}}
    result = _invoke("run", write_scenario(data), SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, "controllers.dynamic_mpc.horizon", "GB", "formulation: stagewise")


def test_a_long_horizon_on_auto_takes_the_stagewise_form_and_runs(write_scenario, tmp_path):
    """What the dense forms refuse, formulation: auto (the default) plans stage-wise, in memory linear in N."""
    data = small_scenario(joint_impedance={"kp": [100.0] * 6, "kd": [20.0] * 6})
    data["controllers"] = {"dynamic_mpc": {"horizon": 1000}, "kinematic_mpc": {"horizon": 1000}}
    result = _invoke("run", write_scenario(data), SHORT, "--results-dir", tmp_path / "res", "-q", "--no-plots")
    assert result.exit_code == 0, result.output
    (run,) = (tmp_path / "res" / "small").iterdir()
    resolved = yaml.safe_load((run / "config.yaml").read_text())["controllers"]
    for name in ("dynamic_mpc", "kinematic_mpc"):
        assert resolved[name]["formulation"] == "stagewise" and resolved[name]["solver"] == "riccati"


def test_more_workers_than_the_machine_can_take_are_refused(scenario, tmp_path):
    result = _invoke("sweep", scenario, "payload.mass_kg=0,1", SHORT, "--jobs", "1000", "--results-dir", tmp_path / "r")
    _refused(result, "--jobs 1000")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("text", ["", "[1, 2]", "config: x\n", ": : :", "\x00\x01"])
def test_resume_of_a_folder_with_a_damaged_sweep_yaml(tmp_path, text):
    (tmp_path / "sweep.yaml").write_text(text)
    _refused(_invoke("sweep", "--resume", tmp_path, "-q"), str(tmp_path / "sweep.yaml"))


def test_two_runs_finishing_in_the_same_second_keep_both(tmp_path):
    import datetime as dt

    from hmpc_cli.results import RunDirectory

    now = dt.datetime(2026, 12, 16, 12, 0, 0)
    first, second = RunDirectory(tmp_path / "s", now=now), RunDirectory(tmp_path / "s", now=now)
    second.tmp = second.parent / ".partial-other"  # another process's
    with first:
        (first.tmp / "metrics.csv").write_text("first")
        with second:
            (second.tmp / "metrics.csv").write_text("second")
    assert {p.name for p in (tmp_path / "s").iterdir()} == {"20261216-120000", "20261216-120000_2"}
    assert {(p / "metrics.csv").read_text() for p in (tmp_path / "s").iterdir()} == {"first", "second"}


def test_two_sweeps_started_in_the_same_second_get_two_folders(tmp_path):
    taken = tmp_path / "20261216-120000"
    taken.mkdir()
    (taken / "sweep.yaml").write_text("another sweep's")
    from hmpc_cli.results import make_unique_dir

    made = make_unique_dir(tmp_path, "20261216-120000")
    assert made.name == "20261216-120000_2" and (taken / "sweep.yaml").read_text() == "another sweep's"


def test_bench_writes_under_its_results_dir_and_refuses_an_empty_one(tmp_path):
    from tests.conftest import CONFIGS

    _refused(_invoke("bench", "--results-dir", "", "-q"), "--results-dir", "empty")
    args = ["-c", "kinematic_mpc", "--horizon", "2", "--solver", "daqp", "--duration", "0.02", "-q"]
    result = _invoke("bench", CONFIGS / "ci" / "payload_short.yaml", *args, "--results-dir", tmp_path / "res")
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "res" / "bench").glob("*.csv"))) == 2  # the table and its scaling


def test_a_full_disk_names_the_folder(tmp_path, write_scenario, monkeypatch):
    """Issue 30 D: on ENOSPC ``write()`` raises an OSError without a file name; the one line names the
    results folder, and nothing is left behind."""
    import errno

    from hmpc_cli import results

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(results, "write_config", full)
    path = write_scenario(small_scenario())
    result = _invoke("run", path, SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, str(tmp_path / "res"), "No space left on device")
    assert not any((tmp_path / "res").rglob("*")) if (tmp_path / "res").exists() else True


def test_a_sweep_folder_being_resumed_is_refused_to_a_second_resume(scenario, tmp_path):
    """Issue 30 E: two resumes of one folder deleted each other's live partial runs and both failed; the
    folder is locked now, and the second is refused naming the owner's pid."""
    import os

    from hmpc_cli.sweep import lock_sweep

    sweep_dir = _small_sweep(scenario, tmp_path)
    before = sorted(p.name for p in sweep_dir.iterdir())
    fd = lock_sweep(sweep_dir)  # as a resume running in another process holds it
    try:
        _refused(
            _invoke("sweep", "--resume", sweep_dir, "-q"), str(sweep_dir), f"is being resumed by pid {os.getpid()}"
        )
        assert sorted(p.name for p in sweep_dir.iterdir()) == before
    finally:
        os.close(fd)
    result = _invoke("sweep", "--resume", sweep_dir, "-q")  # the lock released: the resume runs
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("kind", ["fifo", "folder", "symlink loop", "missing"])
def test_a_urdf_that_is_no_file_says_what_it_is(tmp_path, write_scenario, kind):
    """Issue 30: a symlink loop, a FIFO and a folder all read "no such file"."""
    import os

    urdf = tmp_path / "robot.urdf"
    expected = {
        "fifo": "not a regular file",
        "folder": "a folder, not a URDF file",
        "symlink loop": "a loop of symbolic links",
        "missing": "no such URDF file",
    }[kind]
    if kind == "fifo":
        os.mkfifo(urdf)
    elif kind == "folder":
        urdf.mkdir()
    elif kind == "symlink loop":
        other = tmp_path / "other.urdf"
        urdf.symlink_to(other)
        other.symlink_to(urdf)
    data = small_scenario()
    data["robot"] = {"urdf": str(urdf), "ee_frame": "tool0"}
    result = _invoke("run", write_scenario(data), SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, "robot.urdf", str(urdf), expected)
    assert not (tmp_path / "res").exists()


def test_a_type_error_in_a_union_field_is_one_message_without_pydantic_names(tmp_path, write_scenario):
    data = small_scenario()
    data["controllers"]["kinematic_mpc"] = {"solver_settings": {"tol_gap_abs": [1]}}
    result = _invoke("run", write_scenario(data), SHORT, "--results-dir", tmp_path / "res", "-q")
    _refused(result, "controllers.kinematic_mpc.solver_settings.tol_gap_abs: must be true/false or a whole number")
    assert ".bool" not in result.stderr and "constrained" not in result.stderr


def test_a_tampered_sweep_yaml_is_told_from_a_changed_scenario(scenario, tmp_path):
    """Issue 30: an edited sweep.yaml read "the scenario changed"; its checksum says what happened."""
    sweep_dir = _small_sweep(scenario, tmp_path)
    path = sweep_dir / "sweep.yaml"
    data = yaml.safe_load(path.read_text())
    data["axes"] = {key: [*values, 9] for key, values in data["axes"].items()}
    path.write_text(yaml.safe_dump(data))
    _refused(_invoke("sweep", "--resume", sweep_dir, "-q"), str(path), "edited since the sweep started")


def test_a_resume_leaves_a_live_processs_partial_run_alone(scenario, tmp_path):
    """Issue 30 E: ``clean_partials`` deleted every ``.partial-…-<pid>``, a live process's too; now only
    those whose process is gone (as ``hmpc run`` does)."""
    import os

    sweep_dir = _small_sweep(scenario, tmp_path)
    live = sweep_dir / f".partial-20261217-000000-{os.getppid()}"  # a live process's (this test's parent)
    dead = sweep_dir / ".partial-20261217-000000-999999999"
    for folder in (live, dead):
        folder.mkdir()
    result = _invoke("sweep", "--resume", sweep_dir, "-q")
    assert result.exit_code == 0, result.output
    assert live.exists() and not dead.exists()


def test_a_waypoint_within_reach_the_ik_cannot_reach_is_warned_of(tmp_path, write_scenario, caplog):
    """Issue 30 C: within the links' length (so not refused) but above the RS007N's shoulder, where no pose
    gets: one warning naming the waypoint, and the run goes on."""
    data = small_scenario()
    data["trajectory"]["waypoints"][0]["position_m"] = [0.0, 0.0, 1.15]
    with caplog.at_level(logging.WARNING, logger="hmpc"):
        result = _invoke("run", write_scenario(data), SHORT, "--results-dir", tmp_path / "res", "-q")
    assert result.exit_code == 0, result.output
    warnings = [r.getMessage() for r in caplog.records if "the IK gets no closer" in r.getMessage()]
    assert len(warnings) == 1 and warnings[0].startswith("trajectory.waypoints.0:"), warnings
