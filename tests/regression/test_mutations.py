"""The regression still catches every real change (issue 12): each mutation below — a task gain by
10 %, an MPC weight by 2 ×, a horizon by one step, the payload mass by 5 %, a formulation switch —
re-simulates the controller it touches on the CI-sized payload case, and the comparison with the
frozen references must then report at least one figure outside its measured tolerance. (The
unmutated run matching the references is test_tracking_regression.py's job.)"""

from __future__ import annotations

import pytest

from hmpc_cli.metrics import compute_metrics
from hmpc_cli.runner import simulate
from hmpc_cli.scenario import load_scenario
from tests.regression.cases import CASES
from tests.regression.test_tracking_regression import FIGURES, violations

CASE = "payload_short"
# mutation -> (overrides on the case's scenario, the controller it is simulated with)
MUTATIONS = {
    "position gain +10 %": (["tasks.0.kp=[110, 110, 110]"], "osc"),
    "orientation gain +10 %": (["tasks.1.kp=[22, 22, 22]"], "hierarchical_ik"),
    "payload mass +5 %": (["payload.mass_kg=12.6"], "osc"),
    "orientation MPC weight x2": (["tasks.1.mpc_weight=20"], "kinematic_mpc"),
    "dynamic MPC damping weight x2": (["controllers.dynamic_mpc.damping_weight=2e-4"], "dynamic_mpc"),
    "kinematic MPC acceleration weight x2": (["controllers.kinematic_mpc.acceleration_weight=2e-10"], "kinematic_mpc"),
    "kinematic MPC horizon +1": (["controllers.kinematic_mpc.horizon=11"], "kinematic_mpc"),
    "dynamic MPC correction rate weight x2": (["controllers.dynamic_mpc.correction_rate_weight=5e-10"], "dynamic_mpc"),
    "dynamic MPC keep_residual off": (["controllers.dynamic_mpc.keep_residual=false"], "dynamic_mpc"),
    "kinematic MPC keep_residual on": (["controllers.kinematic_mpc.keep_residual=true"], "kinematic_mpc"),
    "kinematic MPC nominal fresh": (["controllers.kinematic_mpc.nominal=fresh"], "kinematic_mpc"),
    "kinematic MPC anchor measured": (["controllers.kinematic_mpc.anchor=measured"], "kinematic_mpc"),
}


@pytest.mark.slow
@pytest.mark.parametrize("mutation", list(MUTATIONS))
def test_the_regression_catches(mutation):
    overrides, controller = MUTATIONS[mutation]
    path, case_overrides, _ = CASES[CASE]
    config = load_scenario(path, [*case_overrides, *overrides])
    figures = compute_metrics(simulate(config, controller))
    found = violations(CASE, {controller: {k: figures[k] for k in FIGURES}})
    assert found, f"{mutation}: every figure of {CASE}/{controller} stays within its tolerance"
