"""Shared fixtures: small scenario files written on the fly."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
# the dynamic MPC's settings before issue 27 (commit 83d1675): the paper's 10 steps, no correction-rate
# weight, no torque reserve, damping towards rest; the tests that show what it did on a real loop use them
DYNAMIC_MPC_BEFORE_ISSUE_27 = [
    f"controllers.dynamic_mpc.{key}"
    for key in ("horizon=10", "correction_rate_weight=0", "torque_limit_margin=1", "damping_reference=rest")
]


def pytest_sessionstart(session) -> None:
    """In a pytest-xdist worker, one of the compiled kernel modules warmed at the start, a different one on
    each of the first two workers: in a fresh clone (numba's cache cold) the workers then compile riccati's
    (~27 s on a 2-core machine) and the tasks' and stages' (~18 s) side by side, not one after the other
    behind the compile lock (``hmpc_cli.kernels``) while the other worker waits on it. With the cache warm
    this loads them (~1 s), as the first test that needs them would."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if not worker.startswith("gw"):
        return
    if int(worker[2:]) % 2 == 0:
        from hmpc_cli.qp import riccati

        riccati.warm_up()
    else:
        from hmpc_cli import tasks
        from hmpc_cli.controllers import mpc

        tasks.warm_up()
        mpc.warm_up()


@dataclass
class Built:
    """A controller built the way the runner builds it, reset at the scenario's initial state."""

    controller: object
    state: object
    model: object
    setup: object
    end_index: int


def build_from_scenario(path: Path, name: str, overrides=(), reference_change=None) -> Built:
    """Build controller ``name`` of the scenario file ``path`` (with ``overrides``; the reference
    passed through ``reference_change`` if given) and reset it at rest at the initial q."""
    import numpy as np

    from hmpc_cli.controllers import RobotState, build_controller
    from hmpc_cli.robots.model import RobotModel
    from hmpc_cli.robots.robot import build_robot_setup
    from hmpc_cli.runner import build_reference
    from hmpc_cli.scenario import load_scenario

    config = load_scenario(path, list(overrides))
    setup = build_robot_setup(config)
    reference, _, end_index = build_reference(config, setup)
    if reference_change is not None:
        reference = reference_change(reference)
    model = RobotModel.controller_model(setup)
    controller = build_controller(name, config, model, reference, setup.limits, end_index)
    state = RobotState(setup.initial_q.copy(), np.zeros(setup.n))
    controller.reset(state)
    return Built(controller, state, model, setup, end_index)


def quiet_ticks(K: int) -> dict:
    """A hand-made Rollout's per-tick solver record for K ticks where nothing happened: no
    iterations, no failure, no fallback, no nominal rolled out, every status "ok"."""
    import numpy as np

    return {
        "iterations": np.zeros(K, int),
        "solver_failed": np.zeros(K, bool),
        "nominal_fallback": np.zeros(K, bool),
        "nominal_rollout": np.zeros(K, bool),
        "status": ["ok"] * K,
    }


def small_scenario(**changes) -> dict:
    """An RS007N scenario without payload on a slow, short path (both baselines)."""
    data = {
        "name": "small",
        "robot": {"model": "rs007n", "initial_q_rad": [0.0, 0.6, -1.2, 0.0, -1.3, 0.0]},
        "tasks": [
            {"kind": "position", "kp": [100, 100, 100], "kd": [20, 20, 20], "mpc_weight": 10},
            {"kind": "orientation", "kp": [50, 50, 50], "kd": [14, 14, 14], "mpc_weight": 10},
        ],
        "simulation": {"dt_s": 0.001},
        "trajectory": {
            "start_dwell_s": 0.1,
            "waypoints": [
                {"position_m": [0.1, 0.5, 0.45], "rpy_rad": [3.14159, 0.0, 0.3], "duration_s": 1.5, "dwell_s": 0.2}
            ],
        },
        "controllers": {"osc": {}, "hierarchical_ik": {}},
    }
    for key, value in changes.items():
        data[key] = value
    return data


@pytest.fixture
def write_scenario(tmp_path: Path):
    def write(data: dict | str, name: str = "scenario.yaml") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
        return path

    return write


@pytest.fixture
def hide_modules(monkeypatch):
    """``hide_modules("crocoddyl")``: importlib.util.find_spec answers None for these modules, as where
    an optional extra is not installed."""
    import importlib.util

    real = importlib.util.find_spec

    def hide(*names: str) -> None:
        monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in names else real(name, *a))

    return hide


def pytest_addoption(parser):
    parser.addoption(
        "--regen-references",
        action="store_true",
        default=False,
        help="rewrite tests/regression/references.json from fresh simulations (do this on purpose only)",
    )


def assert_plant_step_is_euler(
    setup, label: str, dq_scale, states: int = 3, seed: int = 7, engine: str = "pybullet"
) -> None:
    """One whole plant step (PyBullet's stepSimulation, or MuJoCo's mj_step with ``engine``) from random
    states and torques (±30 % of the limits; velocities up to ``dq_scale``) equals semi-implicit Euler on
    the plant model's forward dynamics: the velocity to 1e-8 of its change, the position to 1e-10 rad."""
    import numpy as np

    from hmpc_cli.robots.model import RobotModel
    from hmpc_cli.simulator import open_simulator

    model = RobotModel.plant_model(setup)
    rng = np.random.default_rng(seed)
    lo = np.maximum(setup.limits.lower_rad, -np.pi)
    hi = np.minimum(setup.limits.upper_rad, np.pi)
    dt = 1e-3
    with open_simulator(setup, dt, engine) as sim:
        for _ in range(states):
            q, dq = rng.uniform(lo, hi), rng.uniform(-1, 1, setup.n) * dq_scale
            tau = rng.uniform(-0.3, 0.3, setup.n) * setup.limits.torque_nm
            sim.reset(q, dq)
            sim.step(tau)
            q_sim, dq_sim = sim.state()
            dq_model = dq + dt * model.forward_dynamics(q, dq, tau)
            scale = max(np.abs(dq_model - dq).max(), 1e-12)
            assert np.abs(dq_sim - dq_model).max() <= 1e-8 * scale, f"{label}: the velocity step differs"
            np.testing.assert_allclose(q_sim, q + dt * dq_model, rtol=0, atol=1e-10)
