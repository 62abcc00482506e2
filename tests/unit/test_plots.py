"""A run's plots drawn into a figure a previous run's plots used are the plots a fresh figure draws."""

import numpy as np
import pytest
from PIL import Image

from hmpc_cli import plots
from hmpc_cli.rollout import Rollout
from tests.conftest import quiet_ticks


def _rollout(name: str, K: int, n: int, seed: int, mode: str = "torque", scale: float = 1.0) -> Rollout:
    rng = np.random.default_rng(seed)
    t = np.arange(K) * 0.001
    wave = lambda *shape: scale * np.cumsum(rng.normal(size=(K, *shape)), axis=0) / np.sqrt(K)  # noqa: E731
    torque = np.linspace(10.0, 40.0, n)
    tau = np.clip(wave(n) * torque, -torque, torque)
    timings = {"solve": np.abs(rng.normal(2e-4, 5e-5, K))}
    compute = np.abs(rng.normal(3e-4, 1e-4, K))
    compute[K // 3] = np.nan  # a tick with no time (a failed step) is drawn as a gap
    return Rollout(
        controller=name,
        kind=name,
        mode=mode,
        dt=0.001,
        t=t,
        position_desired=wave(3),
        position=wave(3),
        quaternion_desired=np.tile([0.0, 0.0, 0.0, 1.0], (K, 1)),
        quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (K, 1)),
        position_error=0.01 * wave(3),
        orientation_error=0.01 * wave(3),
        q=wave(n),
        dq=3 * wave(n),
        q_command=wave(n) if mode == "position" else np.full((K, n), np.nan),
        dq_command=3 * wave(n) if mode == "position" else np.full((K, n), np.nan),
        tau_demanded=1.3 * tau,
        tau_applied=tau,
        compute_time_s=compute,
        timings_s=timings,
        q_nominal=np.full((K, n), np.nan),
        **quiet_ticks(K),
        limits={
            "lower_rad": -np.linspace(1.0, 3.0, n),
            "upper_rad": np.r_[np.linspace(1.0, 3.0, n - 1), 50.0],  # the last one off scale
            "velocity_rad_s": np.linspace(2.0, 5.0, n),
            "torque_nm": torque,
            "acceleration_rad_s2": np.full(n, 100.0),
        },
    )


def _pixels(directory, names):
    return {name: np.asarray(Image.open(directory / name)) for name in names}


@pytest.fixture
def no_kept_figures():
    plots.kept_figures().clear()
    yield
    plots.kept_figures().clear()


def test_a_reused_figure_draws_the_png_a_fresh_one_draws(tmp_path, no_kept_figures):
    before = [
        _rollout("ik", 6500, 4, 1, mode="position", scale=4.0),
        _rollout("mpc", 6500, 4, 2),
        _rollout("osc", 6500, 4, 3),
    ]
    run = [_rollout("osc", 2500, 4, 4, scale=0.5), _rollout("dynamic_mpc", 2500, 4, 5)]
    (tmp_path / "before").mkdir()
    (tmp_path / "reused").mkdir()
    (tmp_path / "fresh").mkdir()
    plots.write_plots(tmp_path / "before", before, 0.3)
    kept = dict(plots.kept_figures())
    paths = plots.write_plots(tmp_path / "reused", run, None)
    assert all(plots.kept_figures()[name][1] is kept[name][1] for name in kept)  # the same figures, drawn again
    plots.kept_figures().clear()
    plots.write_plots(tmp_path / "fresh", run, None)
    names = [p.name for p in paths]
    reused, fresh, first = (_pixels(tmp_path / d, names) for d in ("reused", "fresh", "before"))
    for name in names:
        assert reused[name].shape == fresh[name].shape, name
        assert np.array_equal(reused[name], fresh[name]), f"{name}: the reused figure drew another picture"
        assert first[name].shape != fresh[name].shape or not np.array_equal(first[name], fresh[name])


def test_another_layout_gets_its_own_figure(tmp_path, no_kept_figures):
    plt = plots.pyplot()
    plots._plot_joints(plt, tmp_path / "joints.png", [_rollout("osc", 1000, 3, 1)])
    three = plots.kept_figures()["joints"][1]
    plots._plot_joints(plt, tmp_path / "joints.png", [_rollout("osc", 1000, 5, 1)])
    assert plots.kept_figures()["joints"][1] is not three
    assert np.asarray(Image.open(tmp_path / "joints.png")).shape[1] == round(3.2 * 5 * 110)


def test_each_thread_draws_into_its_own_figures(no_kept_figures):
    import threading

    plots.kept_figures()["joints"] = ((3,), object(), None)
    seen = []
    thread = threading.Thread(target=lambda: seen.append(plots.kept_figures()))
    thread.start()
    thread.join()
    assert seen == [{}]


def test_a_reused_snapshot_figure_draws_the_png_a_fresh_one_draws(tmp_path, no_kept_figures):
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.scenario import load_scenario
    from hmpc_cli.snapshots import write_snapshots
    from tests.conftest import CONFIGS

    setup = build_robot_setup(load_scenario(CONFIGS / "payload.yaml"))
    write_snapshots(tmp_path / "before.png", [_rollout("a", 900, 6, 1), _rollout("b", 900, 6, 2)], setup, count=3)
    kept = plots.kept_figures()["snapshots"][1]
    run = [_rollout("c", 700, 6, 3, scale=0.5), _rollout("d", 700, 6, 4)]
    write_snapshots(tmp_path / "reused.png", run, setup, count=3)
    assert plots.kept_figures()["snapshots"][1] is kept
    plots.kept_figures().clear()
    write_snapshots(tmp_path / "fresh.png", run, setup, count=3)
    reused, fresh, before = (np.asarray(Image.open(tmp_path / f"{n}.png")) for n in ("reused", "fresh", "before"))
    assert np.array_equal(reused, fresh)
    assert not np.array_equal(before, fresh)
