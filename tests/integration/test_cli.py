"""The CLI end to end: a short real run writes everything; bad input leaves nothing behind."""

import json

import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from hmpc_cli.cli import app
from hmpc_cli.metrics import METRIC_COLUMNS
from tests.conftest import CONFIGS, small_scenario

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, ["run", *map(str, args)])


def test_a_short_run_writes_the_whole_result_set(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    result = _run(path, "simulation.duration_s=0.3", "--results-dir", tmp_path / "res", "-q")
    assert result.exit_code == 0, result.output
    runs = list((tmp_path / "res" / "small").iterdir())
    assert len(runs) == 1
    run_dir = runs[0]
    names = {p.name for p in run_dir.iterdir()}
    assert {
        "config.yaml",
        "meta.json",
        "metrics.csv",
        "timeseries_osc.parquet",
        "timeseries_hierarchical_ik.parquet",
        "tracking.png",
        "accumulated_errors.png",
        "joints.png",
        "torques.png",
        "compute_time.png",
        "snapshots.png",
    } <= names
    metrics = pd.read_csv(run_dir / "metrics.csv")
    assert list(metrics.columns) == METRIC_COLUMNS
    assert list(metrics.controller) == ["osc", "hierarchical_ik"]
    assert (metrics.steps == 300).all()
    ts = pd.read_parquet(run_dir / "timeseries_osc.parquet")
    assert len(ts) == 300
    for column in (
        "t_s",
        "position_desired_x_m",
        "position_x_m",
        "quaternion_w",
        "orientation_error_z_rad",
        "q_6_rad",
        "dq_1_rad_s",
        "tau_demanded_3_nm",
        "tau_applied_3_nm",
        "compute_time_ms",
        "solver_status",
    ):
        assert column in ts.columns
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "completed" and meta["controllers"] == ["osc", "hierarchical_ik"]
    assert meta["packages"]["pin"] and meta["overrides"] == ["simulation.duration_s=0.3"]
    assert "duration_s: 0.3" in (run_dir / "config.yaml").read_text()
    assert meta["simulated_s"] == pytest.approx(0.6) and meta["wall_s"] > 0 and meta["real_time_factor"] > 0
    assert set(meta["simulation_wall_s"]) == {"osc", "hierarchical_ik"} and meta["calibration_ms"]["median"] > 0
    assert meta["calibration_mix_ms"]["median"] > 0  # the step mix's row beside the BLAS one (issue 33)
    assert meta["calibration_end_ms"]["median"] > 0 and meta["calibration_end_ms"]["mix_median"] > 0  # and after
    # config.yaml records the limits the run used (the file left them to the URDF), and reproduces it
    resolved = yaml.safe_load((run_dir / "config.yaml").read_text())
    for key in ("torque_limits_nm", "velocity_limits_rad_s", "position_limits_rad", "initial_q_rad"):
        assert resolved["robot"][key] is not None, key
    again = _run(run_dir / "config.yaml", "--results-dir", tmp_path / "again", "-q")
    assert again.exit_code == 0, again.output
    (rerun,) = (tmp_path / "again" / "small").iterdir()
    columns = ["accumulated_position_error_m", "accumulated_orientation_error_rad", "max_torque_ratio"]
    pd.testing.assert_frame_equal(pd.read_csv(rerun / "metrics.csv")[columns], metrics[columns], rtol=1e-9)


@pytest.mark.slow
def test_controller_selection_and_no_overwrite(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    args = [path, "simulation.duration_s=0.05", "-c", "hierarchical_ik", "--no-plots", "--results-dir", tmp_path, "-q"]
    first, second = _run(*args), _run(*args)
    assert first.exit_code == 0 and second.exit_code == 0
    runs = sorted((tmp_path / "small").iterdir())
    assert len(runs) == 2  # the second run of the same second did not replace the first
    for run_dir in runs:
        assert not (run_dir / "timeseries_osc.parquet").exists()
        assert (run_dir / "timeseries_hierarchical_ik.parquet").exists()


def test_controllers_are_picked_comma_separated_or_repeated_in_every_command(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    common = [path, "simulation.duration_s=0.03", "--no-plots", "--results-dir", tmp_path, "-q"]
    assert _run(*common, "-c", "osc,hierarchical_ik").exit_code == 0
    assert _run(*common, "-c", "osc", "-c", "hierarchical_ik").exit_code == 0
    for run_dir in (tmp_path / "small").iterdir():
        assert {p.name for p in run_dir.glob("timeseries_*")} == {
            "timeseries_osc.parquet",
            "timeseries_hierarchical_ik.parquet",
        }


def test_the_help_lists_the_solvers_it_takes():
    from hmpc_cli.cli import SOLVER_CHOICES
    from hmpc_cli.qp import SOLVERS

    assert SOLVER_CHOICES == SOLVERS
    result = CliRunner().invoke(app, ["bench", "--help"])
    assert all(name in result.output for name in SOLVERS)


BAD = [
    (["{missing}"], "no such file"),
    (["{empty}"], "the file is empty"),
    (["{garbage}"], "not valid YAML"),
    (["{duplicate}"], "duplicate key 'name'"),
    (["{deep}"], "line 1: nested more than 50 levels deep"),  # 500 levels (issue 30: a RecursionError)
    (["{good}", "description=" + "[" * 2000 + "]" * 2000], "nested more than 50 levels deep"),
    (["{good}", "simulation.duraton_s=3"], "simulation.duraton_s: unknown key; did you mean 'duration_s'?"),
    (["{good}", "simulation.dt_s=abc"], "simulation.dt_s: must be a valid number"),
    (["{good}", "payload.mass_kg=.nan"], "payload.mass_kg: must be a finite number"),
    (["{good}", "simulation.duration_s=-2"], "simulation.duration_s: must be greater than 0"),
    (["{good}", "robot.initial_q_rad=[0, 0, 0]"], "robot.initial_q_rad: has 3 values, the robot has 6 joints"),
    # physics that cannot be (issue 30 C)
    (["{good}", "payload.mass_kg=1", "payload.inertia_kg_m2=[0.001,0.001,100]"], "payload.inertia_kg_m2: the z moment"),
    (["{good}", "simulation.gravity_m_s2=1e300"], "simulation.gravity_m_s2: must be less than or equal to 100"),
    (
        ["{good}", "payload.mass_kg=1", "payload.size_m=[1000,1,1]"],
        "payload.size_m.0: must be less than or equal to 10",
    ),
    (["{good}", "trajectory.waypoints.0.position_m=[5,5,5]"], "trajectory.waypoints.0.position_m: [5.0, 5.0, 5.0] is"),
    (["{good}", "robot.posture_rad=[0, 0, 0, 0, 0, 0, 0]"], "robot.posture_rad: has 7 values, the robot has 6 joints"),
    (
        ["{good}", "-c", "mpc"],
        "--controller: 'mpc' is not a controller of this scenario (available: osc, hierarchical_ik)",
    ),
    (["{good}", "controllers.osc.kind=ocs"], "controllers.osc.kind: 'ocs' is not one of osc, hierarchical_ik"),
    # issue 30: an empty controller name meant "all"; a repeated key silently kept its last value
    (["{good}", "-c", ""], "--controller: an empty name in ''"),
    (["{good}", "simulation.duration_s=1", "simulation.duration_s=2"], "'simulation.duration_s' is given twice"),
    (["{good}", "-j", "-1"], "--jobs -1: expected 0 (one per core) or more"),
]


@pytest.mark.parametrize(("args", "expected"), BAD)
def test_bad_input_is_one_clear_line_and_leaves_nothing(tmp_path, write_scenario, args, expected):
    files = {
        "missing": tmp_path / "missing.yaml",
        "empty": write_scenario("", "empty.yaml"),
        "garbage": write_scenario("robot: {model: rs007n\n tasks: ]", "garbage.yaml"),
        "duplicate": write_scenario("name: a\nname: b\n", "duplicate.yaml"),
        "deep": write_scenario("extra: " + "[" * 500 + "]" * 500 + "\n", "deep.yaml"),
        "good": write_scenario(small_scenario(), "good.yaml"),
    }
    argv = [a.format(**files) for a in args]
    result = _run(*argv, "--results-dir", tmp_path / "res")
    assert result.exit_code == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ") and expected in lines[0]
    assert str(tmp_path) in lines[0]  # names the file
    assert "Traceback" not in result.output
    assert not (tmp_path / "res").exists()


def test_help_is_quick_to_import():
    import subprocess
    import sys

    code = "import sys, hmpc_cli.cli; print(sorted(m for m in ('pybullet', 'pinocchio', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_shipped_configs_expose_their_controllers():
    from hmpc_cli.scenario import load_scenario

    assert list(load_scenario(CONFIGS / "payload.yaml").controllers) == [
        "osc",
        "qp_osc",
        "dynamic_mpc",
        "kinematic_mpc",
    ]
    assert list(load_scenario(CONFIGS / "singularity.yaml").controllers) == ["hierarchical_ik", "kinematic_mpc"]


def test_a_failure_mid_run_leaves_nothing_behind(tmp_path, write_scenario, monkeypatch):
    import hmpc_cli.jobs

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(hmpc_cli.jobs, "simulate", boom)
    result = _run(write_scenario(small_scenario()), "--results-dir", tmp_path / "res" / "deeper", "-q")
    assert result.exit_code == 130
    assert not (tmp_path / "res").exists()


def test_no_plots_writes_the_data_files_only(tmp_path, write_scenario):
    path = write_scenario(small_scenario(controllers={"osc": {}}))
    result = _run(path, "simulation.duration_s=0.02", "--no-plots", "--results-dir", tmp_path / "res", "-q")
    assert result.exit_code == 0, result.output
    (run_dir,) = (tmp_path / "res" / "small").iterdir()
    assert {p.name for p in run_dir.iterdir()} == {"config.yaml", "meta.json", "metrics.csv", "timeseries_osc.parquet"}


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--jobs", "-1", "--horizon", "1,2"], "--jobs -1: expected 0 (one per core) or more"),
        (["--horizon", "1,,3"], "'1,,3' has an empty value"),
    ],
)
def test_sweep_usage_errors_are_one_line_and_exit_1(tmp_path, write_scenario, args, expected):
    """Issue 30 G: typer's own range checks printed a boxed message and exited 2; every usage error is
    one line and exit 1 now."""
    good = write_scenario(small_scenario(), "good.yaml")
    result = runner.invoke(app, ["sweep", str(good), *map(str, args), "--results-dir", str(tmp_path / "res")])
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], result.stderr
    assert not (tmp_path / "res").exists()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["run"], "error: hmpc run: Missing argument 'CONFIG'."),
        (["run", "configs/payload.yaml", "--bogus"], "error: hmpc run: No such option: --bogus"),
        (["frobnicate"], "error: hmpc: No such command 'frobnicate'."),
    ],
)
def test_clicks_own_usage_errors_are_one_line_and_exit_1_too(args, expected):
    """Issue 30 G: a missing argument or an unknown option was click's three-line message and exit 2."""
    import subprocess
    import sys
    from pathlib import Path

    hmpc = Path(sys.executable).parent / "hmpc"  # the installed entry point (its name is in the message)
    result = subprocess.run([str(hmpc), *args], capture_output=True, text=True, cwd=Path(__file__).parents[2])
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(expected), result.stderr
