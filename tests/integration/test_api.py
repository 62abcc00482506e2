"""The Python API (issue 31, item 5): the commands' work as functions, round-tripping with them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from hmpc_cli import api
from hmpc_cli.cli import app
from hmpc_cli.errors import ConfigError
from tests.conftest import small_scenario

SHORT = {"simulation.duration_s": 0.3}
# what the machine's speed sets: every other column is a function of the simulation alone
TIMING = ("compute_time", "deadline_misses", "_time_")


def _deterministic(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[[c for c in frame.columns if not any(t in c for t in TIMING)]]


def test_run_in_memory_matches_the_commands_metrics_csv(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    result = CliRunner().invoke(
        app, ["run", str(path), "simulation.duration_s=0.3", "--no-plots", "-q", "--results-dir", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    csv = pd.read_csv(Path(result.stdout.strip()) / "metrics.csv")

    memory = api.run(path, overrides=SHORT)
    assert memory.folder is None and sorted(p.name for p in (tmp_path / "small").iterdir()) == [
        Path(result.stdout.strip()).name
    ]  # nothing written but the command's run
    assert memory.controllers == ["osc", "hierarchical_ik"] == list(memory.metrics["controller"])
    pd.testing.assert_frame_equal(
        _deterministic(memory.metrics), _deterministic(csv), check_dtype=False, rtol=1e-8, atol=0
    )
    # a loaded config runs the same; the time series are the parquet file's columns
    loaded = api.run(api.load(path, simulation__duration_s=0.3), controllers="osc")
    pd.testing.assert_frame_equal(
        _deterministic(loaded.metrics), _deterministic(csv.iloc[:1]), check_dtype=False, rtol=1e-8, atol=0
    )
    parquet = pd.read_parquet(Path(result.stdout.strip()) / "timeseries_osc.parquet")
    assert list(loaded.timeseries["osc"].columns) == list(parquet.columns)
    assert np.allclose(loaded.timeseries["osc"]["q_1_rad"], parquet["q_1_rad"], atol=1e-6)


def test_run_with_a_results_dir_writes_the_run_and_reads_back(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    saved = api.run(path, overrides=["simulation.duration_s=0.3"], results_dir=tmp_path, plots=False)
    assert saved.folder is not None and saved.folder.parent == tmp_path / "small"
    csv = pd.read_csv(saved.folder / "metrics.csv")
    pd.testing.assert_frame_equal(saved.metrics, csv, check_dtype=False, rtol=1e-8, atol=0)
    again = api.open_run(saved.folder)
    pd.testing.assert_frame_equal(again.metrics, csv)
    for name, rollout in saved.rollouts.items():
        back = again.rollouts[name]
        assert back.kind == rollout.kind and back.mode == rollout.mode and back.dt == rollout.dt
        for field in ("t", "q", "dq", "tau_applied", "position", "quaternion", "orientation_error"):
            assert np.allclose(getattr(back, field), getattr(rollout, field), rtol=1e-6, atol=1e-6), field
        assert np.array_equal(back.limits["torque_nm"], rollout.limits["torque_nm"])


def test_sweep_and_compare_mirror_the_commands(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    done = []
    hooks = api.SweepHooks(finished_point=done.append)
    result = api.sweep(
        path, {"payload.mass_kg": [0, 2]}, SHORT, controllers=["osc"], jobs=2, results_dir=tmp_path, plots=False,
        hooks=hooks,
    )  # fmt: skip
    assert sorted(done) == ["payload.mass_kg-0", "payload.mass_kg-2"]
    assert list(result.summary["payload.mass_kg"]) == [0, 2] and (result.folder / "summary.csv").is_file()
    one = api.sweep(path, {"payload.mass_kg": [3]}, SHORT, controllers=["osc"], results_dir=tmp_path, plots=False)
    assert list(one.summary["payload.mass_kg"]) == [3]  # a single value is still an axis, run once
    table = api.compare([result.folder, one.folder]).table  # no folder asked for: the table alone
    assert sorted(table["payload.mass_kg"]) == [0, 2, 3]
    written = api.compare([result.folder], out=tmp_path / "cmp")
    assert written.folder == tmp_path / "cmp" and (written.folder / "comparison.csv").is_file()


def test_bad_api_input_is_one_clear_error(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    config = api.load(path)
    with pytest.raises(ConfigError, match="give them to load"):
        api.run(config, overrides=SHORT)
    with pytest.raises(ConfigError, match="given twice"):
        api.load(path, {"payload.mass_kg": 1}, payload__mass_kg=2)
    with pytest.raises(ConfigError, match="payload.mass_kg"):
        api.load(path, payload__mass_kg=-1)
    with pytest.raises(ConfigError, match="has no folder"):
        api.compare([api.RunResult(config, pd.DataFrame(), {})])  # made in memory
    with pytest.raises(ConfigError, match="not a controller"):
        api.run(path, controllers=["nope"])


def test_run_many_gives_each_runs_metrics_in_the_order_given(write_scenario):
    path = write_scenario(small_scenario())
    specs = [api.RunSpec(path, ["osc"], {**SHORT, "payload.mass_kg": m}) for m in (0, 3)]
    frames = list(api.run_many(specs, jobs=2))
    alone = [api.run(s.config, s.controllers, s.overrides).metrics for s in specs]
    for got, want in zip(frames, alone):
        pd.testing.assert_frame_equal(_deterministic(got), _deterministic(want))
    # started costliest first, still given back in the order given
    assert api.start_order([1.0, 3.0, 2.0, 3.0]) == [1, 3, 2, 0]
    for got, want in zip(api.run_many(specs, jobs=1, costs=[1.0, 2.0]), alone):
        pd.testing.assert_frame_equal(_deterministic(got), _deterministic(want))
    with pytest.raises(ConfigError, match="1 costs for 2 runs"):
        list(api.run_many(specs, jobs=1, costs=[1.0]))
    with pytest.raises(ConfigError, match="payload.mass_kg"):
        list(api.run_many([api.RunSpec(path, ["osc"], {"payload.mass_kg": -1})], jobs=1))


def test_controllers_simulated_side_by_side_are_the_serial_runs_bit_for_bit(tmp_path, write_scenario):
    """``hmpc run -j 2`` (issue 33): each controller in its own spawned process gives the rollout the
    serial run gives, every array equal; the progress of each reaches the caller; meta.json says how."""
    import json

    path = write_scenario(small_scenario())
    serial = api.run(path, overrides=SHORT)
    calls: dict[str, list[tuple[int, int]]] = {}

    def progress(name):
        calls[name] = []
        return lambda done, total: calls[name].append((done, total))

    parallel = api.run(path, overrides=SHORT, results_dir=tmp_path, plots=False, progress=progress, jobs=2)
    for name, rollout in serial.rollouts.items():
        other = parallel.rollouts[name]
        for field_name in ("q", "dq", "tau_demanded", "tau_applied", "position_error", "orientation_error"):
            assert np.array_equal(getattr(rollout, field_name), getattr(other, field_name)), (name, field_name)
        assert calls[name][-1] == (300, 300) and len(calls[name]) > 10  # reported as it went
    pd.testing.assert_frame_equal(_deterministic(serial.metrics), _deterministic(parallel.metrics))
    meta = json.loads((parallel.folder / "meta.json").read_text())
    assert meta["simulation_workers"] == 2 and set(meta["simulation_wall_s"]) == {"osc", "hierarchical_ik"}


def test_how_many_workers_a_run_takes():
    from hmpc_cli.workers import PARALLEL_FROM_TICKS, cost, workers_for

    config = api.load("configs/payload.yaml")  # 32.2 s: worth a process per controller, up to the cores
    names = list(config.controllers)
    assert workers_for(config, names, 0) == min(len(names), __import__("os").cpu_count())
    assert workers_for(config, names, 1) == 1 and workers_for(config, names[:1], 4) == 1
    assert workers_for(config, names, 8) == len(names)
    short = api.load("configs/payload.yaml", simulation__duration_s=PARALLEL_FROM_TICKS / 1000 / len(names) / 2)
    assert workers_for(short, names, 0) == 1 and workers_for(short, names, 2) == 2  # asked for: given
    with pytest.raises(ValueError, match="jobs -1"):
        workers_for(config, names, -1)
    # the costliest first: the dynamic MPC at its horizon of 40, the one-step QP, the kinematic MPC, OSC
    assert sorted(names, key=lambda n: -cost(config, n)) == ["dynamic_mpc", "qp_osc", "kinematic_mpc", "osc"]
