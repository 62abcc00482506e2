"""hmpc bench: the plan of combinations, its validation, and the scaling fit."""

import math

import pytest

from hmpc_cli import bench
from hmpc_cli.errors import ConfigError, HmpcError
from tests.conftest import CONFIGS

SHORT = CONFIGS / "ci" / "payload_short.yaml"


def test_the_scaling_exponent_of_an_exact_power_law():
    rows = []
    for N in (1, 5, 10, 20, 40):
        for name, b in (("linear", 1.0), ("cubic", 3.0)):
            rows.append(
                {
                    "scenario": "s",
                    "controller": "c",
                    "formulation": name,
                    "solver": "x",
                    "horizon": N,
                    "median_ms": 0.01 * N**b,
                    "stopped_early": N == 40,
                    "steps": 100,
                    "solver_failures": 0,
                }
            )
    fits = {f["formulation"]: f for f in bench.scaling(rows)}
    assert fits["linear"]["exponent"] == pytest.approx(1.0)
    assert fits["cubic"]["exponent"] == pytest.approx(3.0)
    assert fits["linear"]["horizons"] == "5 10 20 40"  # N = 1 is left out of the fit
    assert fits["linear"]["partial"]  # N = 40 ran out of budget


def test_the_plan_covers_every_combination_and_the_baselines():
    jobs = bench.plan_bench([SHORT], ["dynamic_mpc,kinematic_mpc"], [5, 10], ["daqp", "clarabel"], None, 0.1, [])
    kinds = {(j.controller, j.formulation, j.solver) for j in jobs}
    assert ("osc", "-", "-") in kinds and ("hierarchical_ik", "-", "-") in kinds and ("qp_osc", "-", "-") in kinds
    for form in ("sparse", "condensed"):
        for solver in ("daqp", "clarabel"):
            assert ("dynamic_mpc", form, solver) in kinds
    assert ("dynamic_mpc", "paper", "quadprog") in kinds and ("kinematic_mpc", "paper", "quadprog") in kinds
    assert ("kinematic_mpc", "condensed", "daqp") not in kinds  # the kinematic MPC has one form
    paper = next(j for j in jobs if j.formulation == "paper" and j.controller == "dynamic_mpc")
    cfg = paper.config.controllers["dynamic_mpc"]
    assert (cfg.formulation, cfg.solver, cfg.nominal, cfg.horizon) == ("condensed", "quadprog", "fresh", 5)
    assert paper.config.simulation.duration_s == pytest.approx(0.1)
    n_mpc = 2 * (2 * 2 + 1) + (2 + 1) * 2  # dynamic: (2 forms × 2 solvers + paper) × 2 N; kinematic: (2 + paper) × 2
    assert len(jobs) == n_mpc + 3  # and the scenario's baselines: OSC, the IK, the one-step QP


def test_an_osc_baseline_is_added_where_a_scenario_has_none():
    jobs = bench.plan_bench([CONFIGS / "singularity.yaml"], None, [5], ["daqp"], ["sparse"], 0.1, [])
    baselines = {j.controller for j in jobs if j.horizon is None}
    assert baselines == {"osc", "hierarchical_ik"}


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"controllers": ["nonexistent_mpc"]}, "nonexistent_mpc is in none of"),
        ({"solvers": ["gurobi"]}, "--solver: 'gurobi' is not one of"),
        ({"formulations": ["dense"]}, "--formulation: 'dense' is not one of"),
    ],
)
def test_bad_combinations_are_refused_before_anything_runs(kwargs, message):
    args = {"controllers": None, "solvers": None, "formulations": None, **kwargs}
    with pytest.raises(HmpcError, match=message):
        bench.plan_bench([SHORT], args["controllers"], [5], args["solvers"], args["formulations"], 0.1, [])


@pytest.mark.parametrize("spec, values", [("1,5,10", [1, 5, 10]), ("2..4", [2, 3, 4]), ("7", [7])])
def test_horizon_lists(spec, values):
    assert bench.parse_horizons(spec) == values


@pytest.mark.parametrize("spec", ["0,5", "2.5", "5..1"])
def test_bad_horizons(spec):
    with pytest.raises(ConfigError):
        bench.parse_horizons(spec)


def test_the_calibration_row_times_fixed_work():
    row = bench.calibration(200)
    assert row["steps"] == 200 and row["median_ms"] > 0
    assert math.isnan(row["solve_median_ms"])
    mix = bench.calibration(200, mix=True)  # the step's own mix (issue 33): its own row
    assert mix["controller"] == "calibration_mix" and mix["median_ms"] > 0 and mix["steps"] == 200


def test_a_step_time_is_scaled_to_the_reference_machine_by_its_calibration():
    from hmpc_cli.calibration import REFERENCE_MS, scale_factor

    assert scale_factor(2 * REFERENCE_MS) == 0.5 and scale_factor(None) is None and scale_factor(0.0) is None


def test_crocoddyl_is_benched_at_every_horizon_where_it_is_asked_for():
    pytest.importorskip("crocoddyl")
    jobs = bench.plan_bench([SHORT], ["dynamic_mpc,crocoddyl_mpc"], [5, 10], ["riccati"], ["stagewise"], 0.1, [])
    peers = [(j.formulation, j.solver, j.horizon) for j in jobs if j.controller == "crocoddyl_mpc"]
    assert peers == [("nonlinear", "box_fddp", 5), ("nonlinear", "box_fddp", 10)]
    assert all(j.config.controllers["crocoddyl_mpc"].horizon == j.horizon for j in jobs if j.kind == "crocoddyl_mpc")
