"""The nonlinear MPC peer on Crocoddyl (``controllers.crocoddyl_mpc``): its window moves with the
reference stage by stage, its plan keeps the torque limits, a build of Crocoddyl that does not compute
Pinocchio's dynamics is refused, and without the extra installed a scenario that asks for it gets one
line naming the extra."""

import numpy as np
import pytest

from hmpc_cli.errors import ConfigError
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS, build_from_scenario

pytest.importorskip("crocoddyl")
SHORT = CONFIGS / "ci" / "payload_short.yaml"


def _build(settings="", extra=()):
    return build_from_scenario(SHORT, "croc", [f"controllers.croc={{kind: crocoddyl_mpc{settings}}}", *extra])


def _stage_positions(c):
    models = [*c.problem.runningModels, c.problem.terminalModel]
    return np.array([m.differential.costs.costs["task0"].cost.residual.reference for m in models])


def test_the_window_moves_on_with_the_reference_stage_by_stage():
    built = _build(", horizon: 7")
    c, ref = built.controller, built.controller.reference
    q, dq = built.state.q, np.zeros(6)
    moving = int(np.argmax(np.abs(np.diff(ref.position[:, 0])) > 1e-6)) + 100  # where the path moves
    assert np.abs(np.diff(ref.position[moving : moving + 50, 0])).min() > 0
    for k in moving + np.array([0, 1, 2, 5, 5, 12, 40, 41, 3]):  # by 1, 3, 0, more than the horizon, back
        c.compute_torque(k, q, dq)
        expected = ref.position[np.minimum(np.arange(k, k + 8), len(ref) - 1)]
        np.testing.assert_array_equal(_stage_positions(c), expected)
        velocity = c.problem.runningModels[2].differential.costs.costs["task0_velocity"].cost.residual.reference
        np.testing.assert_array_equal(velocity.linear, ref.velocity[k + 2])
        assert np.abs(velocity.linear).max() > 0


def test_at_rest_on_the_reference_the_plan_holds_gravity():
    built = _build()
    c = built.controller
    tau = c.compute_torque(0, built.state.q, np.zeros(6))
    np.testing.assert_allclose(tau, built.model.gravity(built.state.q), atol=1e-6)
    assert not c.last_stats.solver_failed and c.last_stats.iterations >= 0


def test_the_plan_keeps_the_torque_limits_where_they_bind():
    # a tenth of the limits, away from the reference: the torques ride the box, never past it
    built = _build(", horizon: 10, iterations: 3", ["robot.torque_limits_nm=[24, 24, 12, 3.2, 4.1, 2.6]"])
    c = built.controller
    q = built.state.q + 0.2
    taus = [c.compute_torque(k, q, np.full(6, 0.5)) for k in range(3)]
    assert all(np.all(np.abs(t) <= c.tau_max + 1e-9) for t in taus)
    assert any(np.any(np.abs(t) >= 0.999 * c.tau_max) for t in taus)


def test_a_crocoddyl_that_does_not_compute_pinocchios_dynamics_is_refused(monkeypatch):
    import pinocchio

    monkeypatch.setattr(pinocchio, "aba", lambda *args: np.full(6, 9e-310))
    with pytest.raises(ConfigError, match="does not compute pinocchio .* dynamics"):
        _build()


def test_without_the_extra_the_scenario_names_it(hide_modules):
    hide_modules("crocoddyl")
    with pytest.raises(ConfigError) as info:
        load_scenario(SHORT, ["controllers.croc={kind: crocoddyl_mpc}"])
    message = str(info.value)
    assert "controllers.croc" in message and "optional extra 'crocoddyl'" in message and ".[crocoddyl]" in message
    assert "\n" not in message
