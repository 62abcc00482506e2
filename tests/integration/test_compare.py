"""``hmpc compare`` (issue 31): runs and sweeps side by side, their differing keys, one line on bad input."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from hmpc_cli.cli import app
from tests.conftest import small_scenario

runner = CliRunner()
SHORT = "simulation.duration_s=0.05"


def _hmpc(*args):
    return runner.invoke(app, [str(a) for a in args])


def _run(path, root, *overrides) -> Path:
    result = _hmpc("run", path, SHORT, *overrides, "--no-plots", "-q", "--results-dir", root)
    assert result.exit_code == 0, result.output
    return Path(result.stdout.strip())


def test_two_runs_that_differ_in_one_key(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    a = _run(path, tmp_path / "r")
    b = _run(path, tmp_path / "r", "payload.mass_kg=3")
    result = _hmpc("compare", a, b, "--results-dir", tmp_path / "r")
    assert result.exit_code == 0, result.output
    out = Path(result.stdout.strip())  # stdout carries the folder only
    assert out.parent == tmp_path / "r" / "comparisons"
    table = pd.read_csv(out / "comparison.csv")
    controllers = pd.read_csv(a / "metrics.csv")["controller"].tolist()
    assert len(table) == 2 * len(controllers) and set(table["controller"]) == set(controllers)
    differing = [c for c in table.columns if "." in c]  # metric names have no dots: these are config keys
    assert "payload.mass_kg" in differing and all(k.startswith("payload.") for k in differing), differing
    assert table["payload.mass_kg"].nunique(dropna=False) == 2
    assert {"accumulated_position_error_m", "torque_hf_ratio"} <= set(table.columns)
    assert (out / "comparison_errors.png").stat().st_size > 10_000
    assert (out / "comparison_torques.png").stat().st_size > 10_000
    assert "comparison" in result.stderr and "*" in result.stderr  # the table, the best marked


def test_a_sweep_folder_is_its_points(tmp_path, write_scenario):
    path = write_scenario(small_scenario())
    result = _hmpc(
        "sweep", path, "payload.mass_kg=0,2", SHORT, "-c", "osc", "--no-plots", "-q", "--results-dir", tmp_path
    )
    assert result.exit_code == 0, result.output
    sweep_dir = next((tmp_path / "small" / "sweeps").iterdir())
    out = tmp_path / "cmp"
    result = _hmpc("compare", sweep_dir, "--out", out, "-q")
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out / "comparison.csv")
    assert len(table) == 2 and list(table["controller"]) == ["osc", "osc"]
    assert sorted(table["payload.mass_kg"]) == [0, 2]


@pytest.mark.parametrize("case", ["missing", "damaged", "one run", "existing out"])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, write_scenario, case):
    path = write_scenario(small_scenario())
    a = _run(path, tmp_path / "r")
    b = _run(path, tmp_path / "r", "payload.mass_kg=3")
    args, expected = [a, b], ""
    if case == "missing":
        args, expected = [a, tmp_path / "nope"], "no such run or sweep directory"
    elif case == "damaged":
        (b / "metrics.csv").write_bytes(b"\x00\x01 not csv \xff")
        expected = "a damaged run"
    elif case == "one run":
        args, expected = [a], "give two runs or more"
    elif case == "existing out":
        (tmp_path / "taken").mkdir()
        args, expected = [a, b, "--out", tmp_path / "taken"], "exists; give a new folder"
    result = _hmpc("compare", *args, "--results-dir", tmp_path / "r", "-q")
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], result.stderr
    assert not (tmp_path / "r" / "comparisons").exists()
    assert "Traceback" not in result.output
