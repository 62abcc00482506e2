"""The dynamic MPC: linearisation, the two formulations, constraints, fallback."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hmpc_cli.controllers import RobotState
from hmpc_cli.controllers.dynamic_cost import TickTerms
from hmpc_cli.controllers.sliding_window import SlidingWindow
from tests.conftest import CONFIGS, build_from_scenario

SCENARIO = CONFIGS / "ci" / "payload_short.yaml"


# the tests below name the form and solver they test against these; at the paper's 10 steps (the
# shipped 40 would make the dense forms with Clarabel take seconds a tick, and test the same algebra)
SPARSE_CLARABEL = [
    "controllers.dynamic_mpc.formulation=sparse",
    "controllers.dynamic_mpc.solver=clarabel",
    "controllers.dynamic_mpc.horizon=10",
]


def make_mpc(overrides=()):
    built = build_from_scenario(SCENARIO, "dynamic_mpc", [*SPARSE_CLARABEL, *overrides])
    return built.controller, built.state, built.model


def euler_step(model, dt, x, u, semi_implicit=True):
    """One step of the model: semi-implicit Euler (the simulator's, the default) or explicit."""
    n = model.n
    ddq = pin.aba(model.model, model.data, x[:n], x[n:], u)
    dq_next = x[n:] + dt * ddq
    return np.concatenate([x[:n] + dt * (dq_next if semi_implicit else x[n:]), dq_next])


def moving_state(mpc, ticks=450):
    """Drive the MPC open loop on its own plan into the first move (nonzero velocities)."""
    state = RobotState(mpc.lin.x[0, :6].copy(), mpc.lin.x[0, 6:].copy())
    for k in range(ticks):
        mpc.compute(k * mpc.dt, state)
        state = RobotState(mpc.anchor[:6].copy(), mpc.anchor[6:].copy())
    return state


@pytest.mark.parametrize("discretization", ["semi_implicit", "explicit"])
def test_discrete_model_matches_finite_differences_of_the_nonlinear_step(discretization):
    mpc, state, model = make_mpc([f"controllers.dynamic_mpc.discretization={discretization}"])
    moving_state(mpc, 300)
    lin, dt, h = mpc.lin, mpc.dt, 1e-6
    semi = discretization == "semi_implicit"

    def step(x, u):
        return euler_step(model, dt, x, u, semi)

    for s in (0, 3, mpc.N):
        x, u = lin.x[s].copy(), lin.u[s].copy()
        A_fd = np.column_stack([(step(x + h * e, u) - step(x - h * e, u)) / (2 * h) for e in np.eye(12)])
        B_fd = np.column_stack([(step(x, u + h * e) - step(x, u - h * e)) / (2 * h) for e in np.eye(6)])
        np.testing.assert_allclose(lin.A[s], A_fd, atol=1e-8)
        np.testing.assert_allclose(lin.B[s], B_fd, atol=1e-10)
        # exact on the nominal: A x̂ + B û + r = the nonlinear Euler step
        np.testing.assert_allclose(lin.A[s] @ x + lin.B[s] @ u + lin.r[s], step(x, u), atol=1e-12)
        # and the nominal is that step rolled out
        if s < mpc.N:
            np.testing.assert_allclose(lin.x[s + 1], step(x, u), atol=1e-12)


def test_a_small_perturbation_propagates_to_first_order():
    mpc, _, model = make_mpc()
    moving_state(mpc, 300)
    lin = mpc.lin
    rng = np.random.default_rng(3)
    direction = rng.normal(size=12)
    errors = []
    for eps in (1e-3, 5e-4):
        x_lin = lin.x[0] + eps * direction
        x_non = x_lin.copy()
        for k in range(mpc.N):
            x_lin = lin.A[k] @ x_lin + lin.B[k] @ lin.u[k] + lin.r[k]
            x_non = euler_step(model, mpc.dt, x_non, lin.u[k])
        errors.append(np.abs(x_lin - x_non).max())
    assert errors[0] < 1e-4
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.2)  # the error is second order in eps


TORQUE_TERMS = [
    [],  # the defaults (the torque-rate weight only)
    [  # every torque term and the nominal-position term at once, large enough to shape the plan
        "controllers.dynamic_mpc.torque_rate_weight=1e-6",
        "controllers.dynamic_mpc.nominal_torque_weight=1e-7",
        "controllers.dynamic_mpc.torque_weight=1e-9",
        "controllers.dynamic_mpc.nominal_position_weight=10",
    ],
    [  # the paper's: damping towards rest, explicit Euler, no torque terms
        "controllers.dynamic_mpc.torque_rate_weight=0",
        "controllers.dynamic_mpc.correction_rate_weight=0",
        "controllers.dynamic_mpc.discretization=explicit",
        "controllers.dynamic_mpc.damping_reference=rest",
    ],
    [  # the correction's rate, with and without the torque's own rate beside it
        "controllers.dynamic_mpc.correction_rate_weight=1e-8",
        "controllers.dynamic_mpc.torque_rate_weight=0",
    ],
    ["controllers.dynamic_mpc.correction_rate_weight=1e-8", "controllers.dynamic_mpc.torque_rate_weight=1e-7"],
]


def same_rate_terms(mpc, like):
    """The rate terms' previous torques as ``like``'s, the nominal's one set apart from the applied one
    (so the correction's rate at the first stage is not zero)."""
    mpc.tau_prev = like.tau_prev.copy()
    mpc._u_hat_prev = like.tau_prev + np.linspace(-3.0, 3.0, like.n)


@pytest.mark.parametrize("terms", TORQUE_TERMS)
def test_sparse_and_condensed_give_the_same_first_torque(terms):
    sparse_mpc, state, _ = make_mpc(terms)
    condensed_mpc, _, _ = make_mpc([*terms, "controllers.dynamic_mpc.formulation=condensed"])
    tick = 300
    state = moving_state(sparse_mpc, tick)
    x0 = np.concatenate([state.q, state.dq])
    for mpc in (sparse_mpc, condensed_mpc):
        same_rate_terms(mpc, sparse_mpc)  # the rate terms' last applied torque and nominal torque
        mpc.rollout_fresh(tick, x0)
        mpc.build_qp(x0)
        result = mpc.solver.solve()
        assert result.solved
        mpc.plan_x[:], mpc.plan_u[:] = mpc.unpack(result.x, x0)
    np.testing.assert_allclose(condensed_mpc.plan_u[0], sparse_mpc.plan_u[0], atol=1e-3)
    np.testing.assert_allclose(condensed_mpc.plan_x, sparse_mpc.plan_x, atol=1e-6)


@pytest.mark.slow
def test_the_solution_satisfies_dynamics_and_bounds_with_zero_torque_weight():
    mpc, _, _ = make_mpc(["controllers.dynamic_mpc.torque_weight=0"])
    moving_state(mpc, 500)
    assert mpc.last_stats.status == "Solved"
    lin, N = mpc.lin, mpc.N
    # dynamics along the plan, from the present state the plan started at
    xs = np.vstack([mpc.last_x0, mpc.plan_x])
    for k in range(N):
        np.testing.assert_allclose(xs[k + 1], lin.A[k] @ xs[k] + lin.B[k] @ mpc.plan_u[k] + lin.r[k], atol=1e-7)
    assert np.all(np.abs(mpc.plan_u) <= mpc.u_max + 1e-7)
    assert np.all(mpc.plan_x >= mpc.x_lo - 1e-7) and np.all(mpc.plan_x <= mpc.x_hi + 1e-7)


def test_demanded_torque_never_exceeds_the_limits():
    mpc, state, _ = make_mpc(
        ["controllers.dynamic_mpc.anchor=command", "controllers.dynamic_mpc.anchor_tolerance_rad=0.1"]
    )
    for k in range(300):
        command = mpc.compute(k * mpc.dt, state)
        assert np.all(np.abs(command.tau) <= mpc.tau_max + 1e-12)
        state = RobotState(mpc.anchor[:6] + 0.01, mpc.anchor[6:])  # a tracking error for the feedback
    assert np.abs(command.tau - mpc.plan_u[0]).max() > 0.1  # the impedance term did act


@pytest.mark.parametrize(
    "formulation, solver",
    [("sparse", "piqp"), ("condensed", "daqp"), ("condensed", "quadprog"), ("condensed", "piqp")],
)
@pytest.mark.slow
def test_every_solver_gives_the_same_plan_on_the_same_qp(formulation, solver):
    from hmpc_cli.qp import QpSolver, available_solvers

    if solver not in available_solvers():
        pytest.skip(f"{solver} not installed")
    mpc, _, _ = make_mpc([f"controllers.dynamic_mpc.formulation={formulation}"])
    driven, _, _ = make_mpc()  # driven into the move on the sparse form (the condensed one: ~6 x slower per tick)
    tick = 300
    state = moving_state(driven, tick)
    same_rate_terms(mpc, driven)
    x0 = np.concatenate([state.q, state.dq])
    mpc.rollout_fresh(tick, x0)
    mpc.build_qp(x0)
    reference = QpSolver(mpc.qp, "clarabel", tolerance=1e-10).solve()
    other = QpSolver(mpc.qp, solver).solve()
    assert reference.solved and other.solved, other.status
    P, q, C, lo, hi = mpc.qp.dense()

    def cost(z):
        return 0.5 * z @ P @ z + q @ z

    Cz = C @ other.x
    assert np.all(Cz >= lo - 1e-6) and np.all(Cz <= hi + 1e-6)
    # quadprog needs P positive definite: its 1e-9 I regularisation costs ~1e-6 of the optimum here
    rel = 1e-5 if solver == "quadprog" else 1e-7
    assert cost(other.x) == pytest.approx(cost(reference.x), rel=rel, abs=1e-7)
    x_ref, u_ref = mpc.unpack(reference.x, x0)
    x_other, u_other = mpc.unpack(other.x, x0)
    # N·m, against limits of 25-239 N·m. quadprog (Goldfarb-Idnani on the explicit inverse factor of a
    # P conditioned ~1e10, Q_u = 0) lands ~1 N·m away at the same cost: the torques of a nearly flat valley
    atol_u = 2.0 if solver == "quadprog" else 1e-2
    np.testing.assert_allclose(u_other[0], u_ref[0], atol=atol_u)
    np.testing.assert_allclose(x_other, x_ref, atol=1e-2 if solver == "quadprog" else 1e-5)


def test_osqp_on_the_ill_conditioned_dynamic_qp_fails_honestly():
    """With the paper's Q_u = 0 the torques of the last stages barely change the cost; ADMM does not
    reach 1e-7 there in 20 000 iterations (at 1e-5 it stops 20 N·m away from the optimum's first
    torque). It must then say so (a counted fallback), never hand over an inaccurate "solution"."""
    from hmpc_cli.qp import QpSolver, available_solvers

    if "osqp" not in available_solvers():
        pytest.skip("osqp not installed")
    paper = ["controllers.dynamic_mpc.correction_rate_weight=0", "controllers.dynamic_mpc.damping_reference=rest"]
    paper.append("trajectory.time_scaling=cubic")  # at tick 300 a quintic move is still too slow to show it
    mpc, state, _ = make_mpc(paper)  # the paper's torque and damping terms (and path)
    state = moving_state(mpc, 300)
    x0 = np.concatenate([state.q, state.dq])
    mpc.rollout_fresh(300, x0)
    mpc.build_qp(x0)
    result = QpSolver(mpc.qp, "osqp", max_iter=2000).solve()
    assert not result.solved and result.x is None
    assert result.status in ("maximum_iterations_reached", "solved_inaccurate")


def transitions_and_G(mpc):
    """G (x_{1..N} = x_free + G δ) and the transitions T_kj = A_k ⋯ A_j straight from the nominal's
    linearisation, by the textbook recursion (no windows)."""
    n, N, A, B = mpc.n, mpc.N, mpc.lin.A, mpc.lin.B
    r = 2 * n
    G, T = np.zeros((r * N, n * N)), np.zeros((r * N, r * N))
    for k in range(N):
        for j in range(k + 1):
            G[r * k : r * (k + 1), n * j : n * (j + 1)] = (
                B[j] if j == k else A[k] @ G[r * (k - 1) : r * k, n * j : n * (j + 1)]
            )
            T[r * k : r * (k + 1), r * j : r * (j + 1)] = (
                A[k] if j == k else A[k] @ T[r * (k - 1) : r * k, r * j : r * (j + 1)]
            )
    return G, T


@pytest.mark.parametrize("shifts", [1, 3])
def test_a_condensed_form_shifted_poses_the_qp_a_fresh_one_does(shifts):
    """The fast check of the condensed form's shift (the slow test below goes through the windows'
    wrap): after one shift, or three pending at once, the QP equals a form built afresh."""
    mpc, state, _ = make_mpc(["controllers.dynamic_mpc.formulation=condensed", "controllers.dynamic_mpc.horizon=6"])
    state = moving_state(mpc, 300)  # moving: every stage's linearisation is its own
    x0 = np.concatenate([state.q, state.dq])
    mpc.rollout_fresh(300, x0)
    mpc.build_qp(x0)
    mpc.advance_nominal(300 + shifts)
    mpc.build_qp(x0)
    fresh = type(mpc.form)(mpc.cost, mpc.lin, mpc.u_max, mpc.semi_implicit)
    fresh.build(x0, TickTerms(mpc.tau_prev, *mpc.state_bounds(), mpc.damping_target(), mpc.rate_reference()))
    np.testing.assert_allclose(mpc.form.G, fresh.G, rtol=0, atol=1e-12 * np.abs(fresh.G).max())
    np.testing.assert_allclose(mpc.form.Pu, fresh.Pu, rtol=0, atol=1e-10 * np.abs(fresh.Pu).max())
    np.testing.assert_allclose(mpc.qp.q, fresh.qp.q, rtol=0, atol=1e-9 * max(1.0, np.abs(fresh.qp.q).max()))


@pytest.mark.slow
@pytest.mark.parametrize("terms", TORQUE_TERMS)
def test_the_shifted_condensed_matrices_equal_a_fresh_condensing(terms):
    """Shift after shift, through the windows' wrap round their buffers (G and the transitions are
    mirrored there as they are written), the condensed matrices equal the textbook recursion, and
    the shifted Hessian (torque terms included) a fresh condensing."""
    N = 8
    mpc, state, _ = make_mpc(
        [*terms, "controllers.dynamic_mpc.formulation=condensed", f"controllers.dynamic_mpc.horizon={N}"]
    )
    state = moving_state(mpc, 300)
    x0 = np.concatenate([state.q, state.dq])
    mpc.rollout_fresh(300, x0)
    mpc.build_qp(x0)
    form = mpc.form  # the condensed QP
    offsets = [form._G.offset]
    for tick in range(301, 301 + SlidingWindow.CAPACITY * N + 2):
        mpc.advance_nominal(tick)
        mpc.build_qp(x0)
        offsets.append(form._G.offset)
        G, T = transitions_and_G(mpc)
        np.testing.assert_allclose(form.G, G, rtol=0, atol=1e-12 * np.abs(G).max(), err_msg=f"offset {offsets[-1]}")
        np.testing.assert_allclose(
            form._T.view, T, rtol=0, atol=1e-12 * np.abs(T).max(), err_msg=f"offset {offsets[-1]}"
        )
    assert sum(b < a for a, b in zip(offsets, offsets[1:])) == 1  # wrapped once
    mpc.advance_nominal(303 + SlidingWindow.CAPACITY * N + 2)  # three at once
    mpc.build_qp(x0)
    # a form built afresh on the same (shifted) nominal, by the O(N³) recursion, poses the same QP
    fresh = type(form)(mpc.cost, mpc.lin, mpc.u_max, mpc.semi_implicit)
    tick = TickTerms(mpc.tau_prev, *mpc.state_bounds(), mpc.damping_target(), mpc.rate_reference())
    fresh.build(x0, tick)
    np.testing.assert_allclose(form.G, fresh.G, rtol=0, atol=1e-12 * np.abs(fresh.G).max())
    np.testing.assert_allclose(form.Pu, fresh.Pu, rtol=0, atol=1e-10 * np.abs(fresh.Pu).max())
    for name in ("q", "l", "u", "lb", "ub"):
        a, b = getattr(form.qp, name), getattr(fresh.qp, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * max(1.0, np.abs(b).max()), err_msg=name)


def test_solver_settings_from_the_config_reach_the_solver():
    """``solver_settings`` goes to the solver as given: two Clarabel iterations cannot solve the
    QP that the defaults solve, and the tick says so (and falls back) instead of using the iterate."""
    for settings, solved in (([], True), (["controllers.dynamic_mpc.solver_settings.max_iter=2"], False)):
        mpc, state, _ = make_mpc(settings)
        mpc.compute(0.0, state)
        assert (mpc.last_stats.status == "Solved") is solved, mpc.last_stats.status
        assert mpc.last_stats.iterations <= (2 if not solved else 1000)


def test_a_blown_up_nominal_is_a_counted_failure_then_rolled_out_afresh():
    """From a state no model rollout survives the nominal goes non-finite: the tick is a failed,
    counted step (never a solver call on garbage, never an exception), and the next sane state
    rolls the nominal out afresh and solves."""
    mpc, state, _ = make_mpc()
    mpc.compute(0.0, state)
    wild = RobotState(state.q + 0.5, np.full(6, 1e155))  # past the re-anchor tolerance: rolled out from here
    mpc.compute(0.001, wild)
    assert mpc.last_stats.solver_failed and not mpc.last_stats.nominal_fallback  # counted; the last plan used
    mpc.compute(0.002, state)
    assert mpc.last_stats.status == "Solved" and mpc.last_stats.nominal_rollout


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["payload.mass_kg=30"],
        ["controllers.dynamic_mpc.correction_rate_weight=1e-8", "payload.mass_kg=30"],
        ["controllers.dynamic_mpc.damping_reference=rest"],
    ],
    ids=["payload", "saturating", "correction-rate", "damping-to-rest"],
)
def test_the_stagewise_qp_solved_by_riccati_gives_the_sparse_plan(overrides):
    """Same state, same nominal: the stage-wise form (rate term as an augmented state) solved by
    riccati plans what Clarabel finds on the sparse form, with the torque limits binding or not."""
    from hmpc_cli.qp import QpSolver

    sparse_mpc, _, _ = make_mpc(overrides)
    stage_mpc, _, _ = make_mpc(
        [*overrides, "controllers.dynamic_mpc.solver=riccati", "controllers.dynamic_mpc.formulation=stagewise"]
    )
    assert stage_mpc.config.formulation == "stagewise"
    tick = 300
    state = moving_state(sparse_mpc, tick)
    x0 = np.concatenate([state.q, state.dq])
    plans = []
    for mpc, solver, settings in ((sparse_mpc, "clarabel", {"tolerance": 1e-10}), (stage_mpc, "riccati", {})):
        same_rate_terms(mpc, sparse_mpc)  # the rate terms' u_-1 and û_-1: the same for both
        mpc.rollout_fresh(tick, x0)
        mpc.build_qp(x0)
        result = QpSolver(mpc.qp, solver, **settings).solve()
        assert result.solved, result.status
        plans.append(mpc.unpack(result.x, x0))
    (x_ref, u_ref), (x_st, u_st) = plans
    assert np.all(np.abs(u_st) <= stage_mpc.u_max + 1e-7)
    if overrides == ["payload.mass_kg=30"]:  # the limits bind in this plan
        assert np.isclose(np.abs(u_ref), sparse_mpc.u_max, rtol=1e-6).any()
    np.testing.assert_allclose(u_st[0], u_ref[0], atol=1e-2)
    np.testing.assert_allclose(x_st, x_ref, atol=1e-5)


def _numpy_stagewise_build(form, x0, tick):
    """The stage-wise QP of a tick written in numpy as ``StagewiseForm.build`` lists its terms (the code
    the compiled kernel replaced), on a copy of the form's QP."""
    import copy

    cost, n, N, lin, c = form.cost, form.n, form.N, form.lin, form.cost.cost_scale
    qp = copy.deepcopy(form.qp)
    qp.b[:] = 0.0
    qp.b[:, : 2 * n] = lin.r[:N]
    P_q, lin_q = form.task_terms()
    qp.Q[1:, :n, :n] = P_q * c
    qp.q[:] = 0.0
    qp.q[1:, :n] = lin_q * c
    if tick.damping_target is not None:
        qp.q[1:, n : 2 * n] = tick.damping_target * (-2.0 * cost.Q_d * c)
    qp.r[:] = lin.u[:N] * (-2.0 * cost.Q_n * c)
    if tick.rate_reference is not None:
        qp.r -= c * tick.rate_reference
        qp.q[:N, 2 * n :] += c * tick.rate_reference
    x_bar = np.zeros((N + 1, qp.nx))
    x_bar[:, : 2 * n] = lin.x
    qp.x0[: 2 * n] = x0
    if qp.nx > 2 * n:
        qp.x0[2 * n :] = tick.tau_prev
        x_bar[0, 2 * n :] = tick.tau_prev
        x_bar[1:, 2 * n :] = lin.u[:N]
    qp.lx[1:, : 2 * n], qp.ux[1:, : 2 * n] = tick.state_lo, tick.state_hi
    qp.lu[:], qp.uu[:] = -form.u_max, form.u_max
    qp.recentre(x_bar, lin.u[:N])
    return qp


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["controllers.dynamic_mpc.correction_rate_weight=1e-8", "controllers.dynamic_mpc.torque_rate_weight=1e-6"],
        ["controllers.dynamic_mpc.damping_reference=rest", "controllers.dynamic_mpc.nominal_torque_weight=1e-6"],
        ["controllers.dynamic_mpc.horizon=1"],
    ],
    ids=["shipped", "rate-terms", "damping-to-rest-torque-pull", "horizon-1"],
)
def test_the_compiled_stagewise_build_writes_the_numpy_qp(overrides):
    """Every array of the stage-wise QP the kernel writes equals the numpy build's, on a moving nominal,
    the terminal box on and off."""
    from hmpc_cli.controllers.dynamic_cost import TickTerms

    mpc, _, _ = make_mpc(
        [*overrides, "controllers.dynamic_mpc.solver=riccati", "controllers.dynamic_mpc.formulation=stagewise"]
    )
    state = moving_state(mpc, 300)
    x0 = np.concatenate([state.q, state.dq]) + 1e-3
    same_rate_terms(mpc, mpc)
    lo, hi = mpc.x_lo_all.copy(), mpc.x_hi_all.copy()
    lo[-1] = np.maximum(lo[-1], mpc.lin.x[mpc.N] - 0.01)  # a terminal box
    for bounds in ((mpc.x_lo_all, mpc.x_hi_all), (lo, hi)):
        tick = TickTerms(mpc.tau_prev + 1.0, *bounds, mpc.damping_target(), mpc.rate_reference())
        expected = _numpy_stagewise_build(mpc.form, x0, tick)
        mpc.form.build(x0, tick)
        names = ["A", "B", "b", "Q", "S", "R", "q", "r", "x0", "lx", "ux", "lu", "uu"]
        # the kernel writes the recentred QP at once; the numpy build recentres the plain one, where the
        # task block's gradient at the nominal is c (P_q x̂ + lin_q), a difference of terms ~1e7 times it:
        # the two agree to those terms' rounding
        cancelled = mpc.cost.cost_scale * max(np.abs(mpc.lin.lin_q).max(), 1.0)
        for name, a, b in zip(names, mpc.qp.arrays, expected.arrays):
            atol = max(1e-9, 8 * np.finfo(float).eps * cancelled) if name == "q" else 1e-9
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=atol, err_msg=name)


def test_the_linearisations_windows_shift_as_copies_would_past_the_buffers_end():
    """``Linearisation`` advances windows into a buffer twice as long and copies back at its end: after
    any number of shifts (three wraps here) every array holds what shifting a plain array in place
    (``a[:-1] = a[1:]``) and writing the last stage would."""
    from hmpc_cli.controllers.dynamic_mpc import Linearisation

    N, n, rows = 4, 2, 3
    lin = Linearisation(N, n, rows)
    rng = np.random.default_rng(0)
    plain = {name: rng.normal(size=getattr(lin, name).shape) for name in Linearisation.NAMES}
    for name, value in plain.items():
        getattr(lin, name)[:] = value
    for _ in range(3 * (N + 1) + 2):
        lin.shift()
        for name, value in plain.items():
            value[:-1] = value[1:].copy()
            value[-1] = rng.normal(size=value.shape[1:])
            getattr(lin, name)[-1] = value[-1]
        for name, value in plain.items():
            array = getattr(lin, name)
            assert array.shape == value.shape and array.flags.c_contiguous
            np.testing.assert_array_equal(array, value, err_msg=name)
