"""The one-step QP controller (``controllers.qp_osc``): OSC's torque where nothing binds, through the
QPs as well as through the shortcut; strict priority where the torque limits bind; every failure
handled and counted; the settings checked."""

import numpy as np
import pytest

from hmpc_cli.errors import ConfigError
from hmpc_cli.qp import QpResult
from hmpc_cli.scenario import load_scenario
from tests.conftest import CONFIGS, build_from_scenario

PAYLOAD = CONFIGS / "payload.yaml"
PANDA = CONFIGS / "examples" / "panda.yaml"


def _build(path, settings="", extra=()):
    return build_from_scenario(path, "qp_osc", [f"controllers.qp_osc={{kind: qp_osc{settings}}}", *extra])


def _states(built, count, seed, spread=0.05, speed=0.1):
    rng = np.random.default_rng(seed)
    n = built.model.n
    for _ in range(count):
        yield (
            int(rng.integers(0, 3000)),
            built.state.q + spread * rng.standard_normal(n),
            speed * rng.standard_normal(n),
        )


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
@pytest.mark.parametrize("path", [PAYLOAD, PANDA], ids=["rs007n", "panda"])
def test_where_nothing_binds_the_qps_give_oscs_torque(path, solver):
    # the QPs themselves (solve_levels), not the shortcut that takes OSC's torque where it keeps every
    # limit: level by level in M's coordinates, the Panda's posture level in its null space included
    built = _build(path, f", solver: {solver}", ["payload.mass_kg=0"] if path == PAYLOAD else [])
    c = built.controller
    for k, q, dq in _states(built, 8, seed=3):
        inputs = c.tick_inputs(k, q, dq)
        tau_osc = inputs[0]
        assert np.all(np.abs(tau_osc) < c.tau_box)
        tau, stats = c.solve_levels(*inputs)
        assert not stats.solver_failed
        np.testing.assert_allclose(tau, tau_osc, rtol=0, atol=1e-6 * np.abs(tau_osc).max())
        assert np.array_equal(c.compute_torque(k, q, dq), tau_osc)  # the shortcut: OSC's torque itself
        assert c.last_stats.status == "Unconstrained"


def test_under_binding_torque_limits_the_higher_task_gets_all_the_limits_allow():
    # half the torque limits on fast states: the position task's acceleration error is the least any
    # torque in the box can give (a QP with the position task alone), and the orientation task takes
    # only what is left; OSC's clipped torque does worse on the position task
    built = _build(PAYLOAD, ", velocity_limit_margin: 1.0")
    c = built.controller
    c.tau_box = 0.5 * c.tau_max
    c.tau_max = c.tau_box.copy()
    alone = _build(PAYLOAD, ", null_space_damping: 0").controller
    alone.tau_box, alone.tau_max = c.tau_box, c.tau_max
    position = built.model  # the model the controllers share is updated by each tick_inputs
    binding = cut_short = 0
    for k, q, dq in _states(built, 25, seed=5, spread=0.3, speed=1.0):
        inputs = c.tick_inputs(k, q, dq)
        tau_osc, J, a = inputs[0], inputs[1], inputs[2]
        if np.all(np.abs(tau_osc) <= c.tau_box):
            continue
        binding += 1
        tau, stats = c.solve_levels(*inputs)
        assert not stats.solver_failed and np.all(np.abs(tau) <= c.tau_max + 1e-9)
        M, b = position.M.copy(), position.b.copy()
        ddq = np.linalg.solve(M, tau - b)
        ddq_clipped = np.linalg.solve(M, tau_osc.clip(-c.tau_max, c.tau_max) - b)
        # the position task alone: its first level, the same QP without the levels below
        alone.levels = alone.levels[:1]
        tau_alone, _ = alone.solve_levels(*alone.tick_inputs(k, q, dq))
        ddq_alone = np.linalg.solve(M, tau_alone - b)
        err = np.linalg.norm(J[:3] @ ddq - a[:3])
        tol = 1e-6 * np.linalg.norm(a[:3])  # the lower levels' room on the bounds (SLACK), solver tolerances
        assert err <= np.linalg.norm(J[:3] @ ddq_alone - a[:3]) + tol
        assert err <= np.linalg.norm(J[:3] @ ddq_clipped - a[:3]) + tol
        cut_short += np.linalg.norm(J[:3] @ ddq_alone - a[:3]) > 1e-3 * np.linalg.norm(a[:3])
    assert binding >= 10 and cut_short >= 3  # where the position task itself is cut short, too


def test_a_qp_that_fails_is_relaxed_then_falls_back_to_oscs_clipped_torque(monkeypatch):
    built = _build(PAYLOAD)
    c = built.controller
    k, q, dq = 100, built.state.q, np.full(6, 0.5)
    inputs = c.tick_inputs(k, q, dq)
    c.tau_box = 0.3 * np.abs(inputs[0])  # every torque binds: the QPs are solved
    calls = []

    def failing(self):
        calls.append(1)
        return QpResult(None, "PrimalInfeasible", False, 3, 0.0)

    level = c.levels[0].solver
    monkeypatch.setattr(type(level), "solve", failing)
    tau = c.compute_torque(k, q, dq)
    assert len(calls) == 2  # the first level, then again without the joint-limit rows
    assert c.last_stats.solver_failed and c.last_stats.nominal_fallback
    assert c.last_stats.status == "fallback_nominal:PrimalInfeasible"
    np.testing.assert_array_equal(tau, inputs[0].clip(-c.tau_max, c.tau_max))


def test_joint_rows_no_torque_can_keep_are_dropped_and_counted():
    # a joint moving at twice its velocity limit next to its position limit: no torque in the box
    # brings the next tick's velocity back within bounds; the first level goes without those rows
    built = _build(PAYLOAD)
    c = built.controller
    q = built.state.q.copy()
    dq = np.zeros(6)
    dq[1] = 2.0 * built.setup.limits.velocity_rad_s[1]
    tau = c.compute_torque(100, q, dq)
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= c.tau_max)
    assert c.last_stats.solver_failed and not c.last_stats.nominal_fallback
    assert c.last_stats.status.startswith("fallback_relaxed:")


def test_the_weighted_hierarchy_is_one_qp_each_solver_takes():
    for solver in ["daqp", "clarabel", "quadprog"]:
        c = _build(PAYLOAD, f", hierarchy: weighted, solver: {solver}").controller
        assert len(c.levels) == 1
        tau = c.compute_torque(100, np.array([0.0, 0.6, -1.2, 0.0, -1.3, 0.0]), np.zeros(6))
        assert np.all(np.isfinite(tau)) and not c.last_stats.solver_failed


def test_the_lexicographic_hierarchy_refuses_an_interior_point_solver(write_scenario, tmp_path):
    with pytest.raises(ConfigError, match=r"controllers\.qp_osc: hierarchy: lexicographic needs an active-set"):
        load_scenario(PAYLOAD, ["controllers.qp_osc={kind: qp_osc, solver: clarabel}"])
    config = load_scenario(PAYLOAD, ["controllers.qp_osc={kind: qp_osc}"])
    assert config.controllers["qp_osc"].solver == "daqp"  # auto, resolved where config.yaml shows it
    with pytest.raises(ConfigError, match="controllers.qp_osc.solver"):
        load_scenario(PAYLOAD, ["controllers.qp_osc={kind: qp_osc, solver: riccati}"])
