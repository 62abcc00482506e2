"""hmpc sweep end to end: real runs in worker processes, summary, interruption and resume."""

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from hmpc_cli import sweep as sw
from hmpc_cli.cli import app
from tests.conftest import small_scenario

runner = CliRunner()


@pytest.fixture
def scenario(write_scenario):
    data = small_scenario()
    data["controllers"] = {"osc": {}, "kinematic_mpc": {"horizon": 3}}
    return write_scenario(data)


@pytest.mark.slow
def test_a_small_sweep_writes_runs_summary_and_plots(scenario, tmp_path):
    result = runner.invoke(
        app,
        [
            "sweep",
            str(scenario),
            "--horizon",
            "2..3",
            "payload.mass_kg=0,3",
            "simulation.duration_s=0.05",
            "--jobs",
            "2",
            "--results-dir",
            str(tmp_path),
            "-q",
        ],
    )
    assert result.exit_code == 0, result.output
    sweep_dir = next((tmp_path / "small" / "sweeps").iterdir())
    runs = sorted(p.name for p in sweep_dir.iterdir() if p.is_dir())
    assert runs == [
        "horizon-2_payload.mass_kg-0",
        "horizon-2_payload.mass_kg-3",
        "horizon-3_payload.mass_kg-0",
        "horizon-3_payload.mass_kg-3",
    ]
    summary = pd.read_csv(sweep_dir / "summary.csv")
    assert len(summary) == 8 and set(summary.controller) == {"osc", "kinematic_mpc"}
    for _, row in summary.iterrows():  # rows are the runs' own metrics
        metrics = pd.read_csv(sweep_dir / row["run"] / "metrics.csv").set_index("controller")
        assert row["accumulated_position_error_m"] == pytest.approx(
            metrics.loc[row["controller"], "accumulated_position_error_m"], rel=1e-8
        )
    config = (sweep_dir / "horizon-3_payload.mass_kg-3" / "config.yaml").read_text()
    assert "horizon: 3" in config and "mass_kg: 3" in config
    assert (sweep_dir / "sweep_horizon.png").is_file() and (sweep_dir / "sweep_payload.mass_kg.png").is_file()


@pytest.mark.slow
def test_interrupted_sweep_resumes_each_run_exactly_once(scenario, tmp_path, monkeypatch):
    definition = sw.SweepDefinition(
        str(scenario),
        ["simulation.duration_s=0.04"],
        {"simulation.dt_s": [0.001, 0.002, 0.004]},
        False,
        ["osc"],
        plots=False,
    )
    _, names, jobs = sw.plan_jobs(definition)
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    (sweep_dir / "sweep.yaml").write_text(definition.dump())

    def stop_after_first(_name):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sw.run_jobs(definition.config, names, jobs, sweep_dir, 1, stop_after_first)
    done_before = sw.completed(sweep_dir, jobs)
    assert 1 <= len(done_before) < 3
    assert not list(sweep_dir.glob(".partial-*"))
    started = {n: json.loads((sweep_dir / n / "meta.json").read_text())["started"] for n in done_before}
    result = runner.invoke(app, ["sweep", "--resume", str(sweep_dir), "-q"])
    assert result.exit_code == 0, result.output
    assert sw.completed(sweep_dir, jobs) == {j.name for j in jobs}
    assert not list(sweep_dir.rglob("*/tracking.png"))  # the definition's --no-plots holds on resume
    for n, stamp in started.items():  # the runs done before were not run again
        assert json.loads((sweep_dir / n / "meta.json").read_text())["started"] == stamp
    assert len(pd.read_csv(sweep_dir / "summary.csv")) == 3
    assert not list(sweep_dir.glob(".partial-*"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--horizon", "20..1"], "is empty"),
        (["payload.mass_kg=a..b"], "not a range of numbers"),
        (["simulation.duration_s=1"], "no axis given"),
        (["-c", "osc", "--horizon", "1..3"], "none of osc has a horizon"),
        (["payload.mass_kg=-1,2"], "payload.mass_kg"),
        (["--horizon", "1..101"], "confirm with --yes"),
    ],
)
def test_bad_sweeps_are_refused_before_anything_runs(scenario, tmp_path, args, message):
    result = runner.invoke(app, ["sweep", str(scenario), *args, "--results-dir", str(tmp_path / "res"), "-q"])
    assert result.exit_code == 1
    assert message in result.stderr and "Traceback" not in result.output
    assert not (tmp_path / "res").exists()


@pytest.mark.slow
def test_the_dask_backend_gives_the_same_summary_as_the_local_pool(scenario, tmp_path):
    pytest.importorskip("distributed")
    common = [
        "sweep",
        str(scenario),
        "-c",
        "osc",
        "simulation.duration_s=0.05",
        "payload.mass_kg=0,2",
        "--no-plots",
        "-q",
    ]
    import glob
    import tempfile

    scratch_before = set(glob.glob(f"{tempfile.gettempdir()}/hmpc-dask-*"))
    local = runner.invoke(app, [*common, "--results-dir", str(tmp_path / "local")])
    dask = runner.invoke(app, [*common, "--backend", "dask", "--jobs", "2", "--results-dir", str(tmp_path / "dask")])
    assert local.exit_code == 0 and dask.exit_code == 0, dask.output
    # its workers' scratch space is removed (issue 30: /tmp/dask-scratch-space was left behind)
    assert set(glob.glob(f"{tempfile.gettempdir()}/hmpc-dask-*")) <= scratch_before
    read = lambda root: pd.read_csv(next((root / "small" / "sweeps").iterdir()) / "summary.csv")  # noqa: E731
    a, b = read(tmp_path / "local"), read(tmp_path / "dask")
    timing = [c for c in a.columns if "time" in c or c == "deadline_misses"]
    pd.testing.assert_frame_equal(a.drop(columns=timing), b.drop(columns=timing))


@pytest.mark.slow
def test_a_run_the_axis_does_not_change_is_simulated_once_and_is_what_a_fresh_run_gives(scenario, tmp_path):
    """OSC has no horizon: a horizon sweep simulates it once and writes that rollout into every point
    (meta.json says where from); it equals a fresh simulation of a later point's own config."""
    from hmpc_cli.runner import simulate
    from hmpc_cli.scenario import load_scenario

    definition = sw.SweepDefinition(
        str(scenario), ["simulation.duration_s=0.05"], {"horizon": [2, 4]}, False, [], plots=False
    )
    _, names, jobs = sw.plan_jobs(definition)
    assert jobs[0].units["osc"] == jobs[1].units["osc"]
    assert jobs[0].units["kinematic_mpc"] != jobs[1].units["kinematic_mpc"]
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    simulated = []
    original = sw.simulate_unit

    def counting(config_path, overrides, name, directory, key, source):
        simulated.append(name)
        return original(config_path, overrides, name, directory, key, source)

    sw.simulate_unit = counting  # the local pool spawns: count in this process instead
    try:
        schedule = sw.Schedule(jobs, sweep_dir, names)
        for key in schedule.pending_units():
            job, name = schedule.units[key]
            counting(definition.config, job.overrides, name, str(sweep_dir), key, job.name)
        for job in jobs:
            sw.execute_job(definition.config, names, job, str(sweep_dir))
            schedule.consumed(job)
    finally:
        sw.simulate_unit = original
    assert sorted(simulated) == ["kinematic_mpc", "kinematic_mpc", "osc"]
    assert not (sweep_dir / sw.CACHE).exists()  # every cached simulation dropped once written
    meta = json.loads((sweep_dir / "horizon-4" / "meta.json").read_text())
    assert meta["reused_runs"] == {"osc": "horizon-2"}
    fresh = simulate(load_scenario(definition.config, jobs[1].overrides), "osc")
    written = pd.read_parquet(sweep_dir / "horizon-4" / "timeseries_osc.parquet")
    q_columns = [f"q_{j + 1}_rad" for j in range(fresh.q.shape[1])]
    assert (written[q_columns].to_numpy() == fresh.q.astype(written[q_columns[0]].dtype)).all()


@pytest.mark.slow
def test_the_pool_shares_simulations_and_writes_every_point(scenario, tmp_path):
    definition = sw.SweepDefinition(
        str(scenario), ["simulation.duration_s=0.04"], {"horizon": [2, 3, 4]}, False, [], plots=False
    )
    _, names, jobs = sw.plan_jobs(definition)
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    done = []
    sw.run_jobs(definition.config, names, jobs, sweep_dir, 2, done.append)
    assert sorted(done) == ["horizon-2", "horizon-3", "horizon-4"]
    assert sw.completed(sweep_dir, jobs) == set(done)
    assert not (sweep_dir / sw.CACHE).exists() and not list(sweep_dir.glob(".partial-*"))
    reused = [json.loads((sweep_dir / n / "meta.json").read_text())["reused_runs"] for n in done]
    assert sum(r == {} for r in reused) == 1  # OSC simulated for one point, reused by the two others
    sources = {r["osc"] for r in reused if r}
    assert len(sources) == 1 and sources <= set(done)


@pytest.mark.slow
def test_a_resumed_sweep_reuses_the_cached_simulation_and_names_where_it_came_from(scenario, tmp_path):
    definition = sw.SweepDefinition(
        str(scenario), ["simulation.duration_s=0.04"], {"horizon": [2, 3]}, False, [], plots=False
    )
    _, names, jobs = sw.plan_jobs(definition)
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    (sweep_dir / "sweep.yaml").write_text(definition.dump())
    schedule = sw.Schedule(jobs, sweep_dir, names)
    for key in schedule.pending_units():  # as if interrupted once every simulation was cached
        job, name = schedule.units[key]
        sw.simulate_unit(definition.config, job.overrides, name, str(sweep_dir), key, job.name)
    first_written = sw.execute_job(definition.config, names, jobs[0], str(sweep_dir))
    schedule.consumed(jobs[0])
    assert first_written[0] == "horizon-2"
    result = runner.invoke(app, ["sweep", "--resume", str(sweep_dir), "-q"])
    assert result.exit_code == 0, result.output
    meta = json.loads((sweep_dir / "horizon-3" / "meta.json").read_text())
    assert meta["reused_runs"] == {"osc": "horizon-2"}  # simulated for horizon-2 before the interruption
    assert not (sweep_dir / sw.CACHE).exists()


def test_a_sweep_simulates_the_shared_runs_first_then_the_costliest(write_scenario, tmp_path):
    """The order of a horizon sweep's simulations: OSC (every point waits for it) first, then by
    their rough cost (``workers.cost``), the longest first: the dynamic MPC's longest horizon first,
    the kinematic MPC's shortest last."""
    data = small_scenario()
    data["controllers"] = {"kinematic_mpc": {"horizon": 3}, "osc": {}, "dynamic_mpc": {"horizon": 3}}
    data["joint_impedance"] = {"kp": [1.0] * 6, "kd": [0.1] * 6}
    definition = sw.SweepDefinition(str(write_scenario(data)), [], {"horizon": [2, 8, 4]}, False, [], plots=False)
    _, names, jobs = sw.plan_jobs(definition)
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    schedule = sw.Schedule(jobs, sweep_dir, names)
    pending = schedule.pending_units()
    order = [(schedule.units[key][1], schedule.units[key][0].point["horizon"]) for key in pending]
    assert order[0][0] == "osc" and len(order) == 1 + 2 * 3, order
    costs = [schedule.units[key][0].costs[schedule.units[key][1]] for key in pending[1:]]
    assert costs == sorted(costs, reverse=True), order
    assert order[1] == ("dynamic_mpc", 8) and order[-1] == ("kinematic_mpc", 2), order
