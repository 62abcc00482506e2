"""hmpc bench end to end: a real (tiny) bench writes its table, scaling fit and plot; nothing is
overwritten; bad input leaves nothing behind."""

import pandas as pd
import pytest
from typer.testing import CliRunner

from hmpc_cli.bench import COLUMNS, SCALING_COLUMNS
from hmpc_cli.cli import app
from tests.conftest import CONFIGS

runner = CliRunner()
SHORT = str(CONFIGS / "ci" / "payload_short.yaml")


@pytest.mark.slow
def test_a_small_bench_writes_table_scaling_and_plot(tmp_path):
    out = tmp_path / "b" / "bench.csv"
    args = ["bench", SHORT, "-c", "dynamic_mpc", "--horizon", "2,4", "--solver", "daqp"]
    args += ["--formulation", "condensed,paper", "--duration", "0.6", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out)
    assert list(table.columns) == COLUMNS
    assert sorted(set(table["controller"])) == [
        "calibration",
        "calibration_mix",
        "dynamic_mpc",
        "hierarchical_ik",
        "osc",
        "qp_osc",
    ]
    mpc = table[table["controller"] == "dynamic_mpc"]
    assert sorted(zip(mpc["formulation"], mpc["horizon"])) == [
        ("condensed", 2),
        ("condensed", 4),
        ("paper", 2),
        ("paper", 4),
    ]
    assert (mpc["steps"] == 600).all() and (mpc["solver_failures"] == 0).all()
    for column in (
        "median_ms",
        "p99_ms",
        "nominal_median_ms",
        "linearization_median_ms",
        "build_median_ms",
        "solve_median_ms",
    ):
        assert (mpc[column] > 0).all(), column
    # the paper pipeline rolls its nominal out afresh every step; the shifted one never needs to here
    paper = mpc[mpc["formulation"] == "paper"]
    assert (paper["nominal_rollouts"] == 600).all()
    assert (mpc["median_vs_osc"] > 0).all()
    scaling = pd.read_csv(out.with_name("bench_scaling.csv"))
    assert list(scaling.columns) == SCALING_COLUMNS and len(scaling) == 0  # N ≥ 5 only: nothing to fit
    assert out.with_name("bench.png").stat().st_size > 10_000
    before = out.read_bytes()
    again = runner.invoke(app, args)
    assert again.exit_code == 1 and "already exists" in again.output
    assert out.read_bytes() == before


def test_bad_bench_input_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "b" / "bench.csv"
    for extra, message in (
        (["--formulation", "dense"], "--formulation: 'dense'"),
        (["--horizon", "0"], "--horizon"),
        (["--budget", "0"], "--budget"),
        (["simulation.dt_s=-1"], "simulation.dt_s"),  # an override as in hmpc run
        (["--set", "simulation.dt_s=-1"], "simulation.dt_s"),  # and its older spelling
    ):
        result = runner.invoke(app, ["bench", SHORT, "--out", str(out), *extra])
        assert result.exit_code == 1, result.output
        assert message in result.output
    assert not (tmp_path / "b").exists()
