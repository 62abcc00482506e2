"""Both MPCs in closed loop: a horizon longer than what is left of the path, QP failures mid-run, a payload
no torque can hold (the unit tests of the MPCs: tests/unit/test_{kinematic,dynamic}_mpc.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.qp import QpResult, QpSolver
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS, build_from_scenario

SCENARIO = CONFIGS / "ci" / "payload_short.yaml"


def test_horizon_longer_than_the_remaining_trajectory_works_and_boxes_the_end():
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    end_q = [1.5707963267948966, 0.0, -1.5707963267948966, 0.0, 0.7853981633974483, 1.5707963267948966]
    # a move the wrist can make within its acceleration limits in 50 ms (6 × 3 mrad / (50 ms)² = 7.2 rad/s²)
    start_q = (np.array(end_q) + [0.0, 0.0, 0.0, 0.002, 0.003, 0.0]).tolist()
    overrides = [
        f"robot.initial_q_rad={start_q}",
        "trajectory.start_dwell_s=0",
        f"trajectory.waypoints=[{{q_rad: {end_q}, duration_s: 0.05}}]",
        "simulation.duration_s=0.2",
        "controllers.kinematic_mpc.horizon=80",  # every tick's horizon runs past the 50 ms trajectory
    ]
    built = build_from_scenario(CONFIGS / "singularity.yaml", "kinematic_mpc", overrides)
    mpc, end_index = built.controller, built.end_index
    assert end_index == 50 and mpc.terminal_box_active(0)
    config = load_scenario(CONFIGS / "singularity.yaml", overrides)
    m = compute_metrics(simulate(config, "kinematic_mpc"))
    assert m["steps"] == 200 and m["solver_failures"] == 0
    assert m["max_position_error_m"] < 0.05


def test_failures_in_a_run_are_counted_and_the_run_completes(monkeypatch):
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    real_solve = QpSolver.solve
    calls = {"n": 0}

    def flaky(self):
        calls["n"] += 1
        if calls["n"] % 7 == 0:
            return QpResult(None, "NumericalError", False, 0, 0.0)
        return real_solve(self)

    monkeypatch.setattr(QpSolver, "solve", flaky)
    config = load_scenario(CONFIGS / "singularity.yaml", ["simulation.duration_s=0.7"])
    m = compute_metrics(simulate(config, "kinematic_mpc"))
    assert m["steps"] == 700
    # every 7th tick alone: a solved plan is always left, the nominal never needed
    assert m["solver_failures"] == 100 and m["nominal_fallback_steps"] == 0
    assert np.isfinite(m["accumulated_position_error_m"]) and m["max_position_error_m"] < 0.01


@pytest.mark.slow
def test_a_payload_no_torque_can_hold_falls_back_counts_and_completes():
    from hmpc_cli.metrics import compute_metrics
    from hmpc_cli.runner import simulate

    config = load_scenario(SCENARIO, ["payload.mass_kg=150", "simulation.duration_s=0.6"])
    m = compute_metrics(simulate(config, "dynamic_mpc"))
    assert m["steps"] == 600 and np.isnan(m["diverged_at_s"])
    # failures for longer than a plan lasts: the plan runs out and the nominal's torque goes out
    assert m["solver_failures"] > 0 and m["nominal_fallback_steps"] > 0
    assert m["max_torque_ratio"] <= 1.0 + 1e-12
    assert np.isfinite(m["accumulated_position_error_m"])
