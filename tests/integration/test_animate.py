"""``hmpc animate`` (issue 31, item 3): a run as a video, its frame count and size, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hmpc_cli import api
from hmpc_cli.animate import HEADER, PANEL, frame_ticks
from hmpc_cli.cli import app
from tests.conftest import small_scenario

runner = CliRunner()


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    import yaml

    root = tmp_path_factory.mktemp("animate")
    path = root / "small.yaml"
    path.write_text(yaml.safe_dump(small_scenario()))
    return api.run(path, overrides={"simulation.duration_s": 1.0}, results_dir=root / "results", plots=False).folder


def _frames(path: Path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    with imageio.get_reader(path) as reader:
        return [np.asarray(frame) for frame in reader]


def test_an_mp4_of_every_controller_side_by_side(short_run):
    result = runner.invoke(app, ["animate", str(short_run), "--fps", "10", "-j", "2", "-q"])
    assert result.exit_code == 0, result.output
    out = Path(result.stdout.strip())
    assert out == short_run / "animation.mp4"
    frames = _frames(out)
    assert len(frames) == 10  # 1 s at 10 frames per second
    controllers = 2  # osc and hierarchical_ik
    assert frames[0].shape == (PANEL[1] + HEADER, controllers * PANEL[0], 3)
    # the arm moves: the first and the last pictures differ where it is, and not everywhere
    changed = np.abs(frames[0].astype(int) - frames[-1].astype(int)).max(axis=2) > 40
    assert 0.001 < changed.mean() < 0.3
    assert not list(short_run.glob(".partial*"))


def test_a_gif_of_one_controller(short_run, tmp_path):
    out = tmp_path / "osc.gif"
    result = runner.invoke(app, ["animate", str(short_run), "-c", "osc", "--fps", "5", "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    frames = _frames(out)
    assert len(frames) == 5 and frames[0].shape[:2] == (PANEL[1] + HEADER, PANEL[0])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fps", "0"], "--fps 0: expected 1 to 120"),
        (["--out", "x.avi"], "expected a .mp4 or .gif"),
        (["-c", "nope", "--out", "{tmp}/a.mp4"], "not a controller"),
        (["--out", "/no/such/folder/a.mp4"], "does not exist"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(short_run, tmp_path, args, message):
    before = sorted(p.name for p in short_run.iterdir())
    result = runner.invoke(app, ["animate", str(short_run), *(a.format(tmp=tmp_path) for a in args), "-q"])
    assert result.exit_code == 1 and message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in short_run.iterdir()) == before and not list(tmp_path.iterdir())


def test_an_existing_video_or_a_missing_run_is_refused(tmp_path, short_run):
    taken = tmp_path / "taken.mp4"
    taken.write_bytes(b"earlier")
    result = runner.invoke(app, ["animate", str(short_run), "--out", str(taken), "-q"])
    assert result.exit_code == 1 and "exists" in result.stderr and taken.read_bytes() == b"earlier"
    result = runner.invoke(app, ["animate", str(tmp_path / "nothing"), "-q"])
    assert result.exit_code == 1 and "no such run directory" in result.stderr
    result = runner.invoke(app, ["animate", str(tmp_path), "-q"])  # a folder, not a run
    assert result.exit_code == 1 and "not a run directory" in result.stderr


def test_frames_follow_run_time_and_a_stopped_rollout_stands_still():
    ticks = frame_ticks(30.0, 0.001, [30_000, 12_000], 30)
    assert ticks.shape == (900, 2)  # 30 s at 30 fps
    assert ticks[1, 0] == 33 and ticks[-1, 0] == 29_967
    assert ticks[:, 1].max() == 11_999 and (ticks[-1, 1] == ticks[600:, 1]).all()  # diverged at 12 s: held
