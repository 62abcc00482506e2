"""The kinematic MPC's QP: data, solution, constraints, terminal box, fallback."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.controllers import RobotState
from hmpc_cli.qp import QpSolver, available_solvers
from tests.conftest import CONFIGS, build_from_scenario

SPARSE = ("controllers.kinematic_mpc.formulation=sparse", "controllers.kinematic_mpc.solver=daqp")


def make_mpc(name="kinematic_mpc", overrides=()):
    """The singularity scenario's kinematic MPC, in the sparse form solved by daqp (whose QP these tests
    read) unless ``overrides`` choose a form or solver (``auto`` picks the stage-wise form at every horizon)."""
    chosen = any(o.split("=")[0].endswith((".formulation", ".solver")) for o in overrides)
    pinned = () if chosen or name != "kinematic_mpc" else SPARSE
    built = build_from_scenario(CONFIGS / "singularity.yaml", name, [*pinned, *overrides])
    return built.controller, built.state, built.setup, built.end_index


def drive_to(mpc, state, tick):
    """Run the MPC open loop (the state follows its commands exactly) up to ``tick``."""
    for k in range(tick):
        command = mpc.compute(k * mpc.dt, state)
        state = RobotState(command.q_ref.copy(), command.dq_ref.copy())
    return state


RICCATI_PLAN_GAP_RAD = 1e-5  # riccati's plan against daqp's on the same QP (see its use)


def plans_of_both_forms(sparse_mpc, staged_mpc, state, tick):
    """The same tick's QP built by both forms from the same nominal and solved by daqp (sparse) and
    riccati (stage-wise): daqp's result and both plans (N × n positions)."""
    for m in (sparse_mpc, staged_mpc):
        m.rollout_fresh(tick, state.q)
        m.build_qp(tick, state.q, state.dq)
    ref = QpSolver(sparse_mpc.qp, "daqp").solve()
    got = QpSolver(staged_mpc.qp, "riccati").solve()
    assert ref.solved and got.solved, got.status
    return ref, sparse_mpc.positions(ref.x), staged_mpc.positions(got.x)


def dense_objective(qp, x):
    P, q, *_ = qp.dense()
    return 0.5 * x @ P @ x + q @ x


def deviation(mpc, plan=None):
    """A plan (N × n positions, the last solved one by default) as the sparse QP's unknowns: its
    deviation from the nominal's positions, flattened."""
    plan = mpc.plan if plan is None else plan
    return (plan - mpc.q_nom[1:]).reshape(-1)


def planned_accelerations(mpc, state, plan):
    """The finite-difference accelerations (N × n) of a plan from the known past (q, q − dt q̇)."""
    past = np.vstack([state.q - mpc.dt * state.dq, state.q, plan])
    return np.diff(past, n=2, axis=0) / mpc.dt**2


def test_at_rest_on_the_path_the_mpc_returns_the_nominal():
    mpc, state, _, _ = make_mpc()
    command = mpc.compute(0.0, state)  # before the move: zero task error, nominal at rest
    assert mpc.last_stats.status == "Solved"
    np.testing.assert_allclose(command.q_ref, mpc.q_nom[1], atol=1e-6)
    np.testing.assert_allclose(mpc.plan, mpc.q_nom[1:], atol=1e-6)
    np.testing.assert_allclose(command.dq_ref, 0.0, atol=1e-4)


def test_without_damping_a_moving_nominal_inside_the_limits_is_returned():
    mpc, state, _, _ = make_mpc(
        overrides=[
            "controllers.kinematic_mpc.damping_weight=0",
            "controllers.kinematic_mpc.acceleration_weight=0",
            "controllers.kinematic_mpc.keep_residual=false",
        ]
    )
    state = drive_to(mpc, state, 900)  # mid-move, far from the singularity
    mpc.compute(900 * mpc.dt, state)
    assert mpc.last_stats.status == "Solved"
    assert np.abs(np.diff(mpc.q_nom, axis=0)).max() > 1e-4  # the nominal does move
    np.testing.assert_allclose(mpc.plan, mpc.q_nom[1:], atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("tick", [600, 2450])
def test_solution_is_the_optimum_and_satisfies_every_constraint(tick):
    mpc, state, _, _ = make_mpc()
    state = drive_to(mpc, state, tick)
    mpc.compute(tick * mpc.dt, state)
    qp = mpc.qp
    x = deviation(mpc)
    P, q, C, lo, hi = qp.dense()
    Cx = C @ x
    assert np.all(Cx >= lo - 1e-7) and np.all(Cx <= hi + 1e-7)
    # optimality (KKT): the gradient is balanced by multipliers of the active bounds only
    grad = P @ x + q
    active = (np.abs(Cx - lo) < 1e-7) | (np.abs(Cx - hi) < 1e-7)
    if not active.any():
        np.testing.assert_allclose(x, np.linalg.solve(P, -q), rtol=1e-6, atol=1e-6)
    else:
        lam, *_ = np.linalg.lstsq(C[active].T, -grad, rcond=None)
        np.testing.assert_allclose(C[active].T @ lam, -grad, atol=1e-5 * max(1.0, np.abs(grad).max()))


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["daqp", "quadprog", "osqp", "piqp"])
def test_clarabel_matches_the_other_solvers(solver):
    if solver not in available_solvers():
        pytest.skip(f"{solver} not installed (optional extra)")
    mpc, state, _, _ = make_mpc()
    state = drive_to(mpc, state, 2450)  # near the singularity: velocity limits active
    mpc.compute(2450 * mpc.dt, state)
    clarabel_x = deviation(mpc)
    other = QpSolver(mpc.qp, solver).solve()
    assert other.solved
    scale = max(1.0, np.abs(clarabel_x).max())
    np.testing.assert_allclose(other.x, clarabel_x, atol=2e-6 * scale)
    assert dense_objective(mpc.qp, other.x) == pytest.approx(dense_objective(mpc.qp, clarabel_x), rel=1e-6, abs=1e-6)


def test_velocity_limits_are_active_where_the_nominal_spikes():
    mpc, state, setup, _ = make_mpc()
    peak = 0.0
    for k in range(2800, 3100):
        command = mpc.compute(k * mpc.dt, state)
        state = RobotState(command.q_ref.copy(), command.dq_ref.copy())
        nominal_speed = np.abs(np.diff(mpc.q_nom, axis=0)).max() / mpc.dt
        peak = max(peak, nominal_speed)
        assert np.all(np.abs(command.dq_ref) <= setup.limits.velocity_rad_s * 0.95 + 1e-6)
    assert peak > setup.limits.velocity_rad_s.max()  # the nominal itself breaks the limits there


def test_horizon_one_works():
    mpc, state, _, _ = make_mpc(overrides=["controllers.kinematic_mpc.horizon=1"])
    state = drive_to(mpc, state, 800)
    assert mpc.plan.shape == (1, 6) and mpc.last_stats.status == "Solved"


@pytest.mark.slow
def test_terminal_box_is_active_at_the_end():
    mpc, state, _, end_index = make_mpc()
    tick = end_index - 5
    state = drive_to(mpc, state, tick)
    assert mpc.terminal_box_active(tick) and not mpc.terminal_box_active(end_index - 11)
    mpc.compute(tick * mpc.dt, state)
    n, N = mpc.n, mpc.N
    eps = mpc.config.terminal_position_tolerance_rad
    last = slice(n * (N - 1), n * N)
    assert np.all(mpc.qp.ub[last] <= eps + 1e-12)  # the QP's unknowns: deviations from the nominal
    assert np.all(mpc.qp.lb[last] >= -eps - 1e-12)
    assert np.all(np.abs(mpc.plan[-1] - mpc.q_nom[N]) <= eps + 1e-7)


def test_an_infeasible_step_falls_back_and_is_counted():
    mpc, state, _, end_index = make_mpc()
    state = drive_to(mpc, state, 300)
    previous_plan = mpc.plan.copy()
    # a terminal box the joints cannot reach within the velocity limits: infeasible
    mpc.end_index = 0
    mpc.q_nom[-1] += 1.0
    mpc.config = mpc.config.model_copy(update={"reanchor_tolerance_rad": 1e9})
    mpc.advance_nominal = lambda i: None
    command = mpc.compute(300 * mpc.dt, state)
    stats = mpc.last_stats
    assert stats.solver_failed and not stats.nominal_fallback and stats.status.startswith("fallback_plan:")
    np.testing.assert_allclose(command.q_ref, previous_plan[1])
    assert np.all(np.isfinite(command.q_ref))


@pytest.mark.parametrize("margin", [0.95, 0.02], ids=["shipped", "velocity-limits-binding"])
def test_the_stagewise_form_solved_by_riccati_plans_what_clarabel_plans(margin):
    """The same tick's QP in both forms (positions as unknowns; state (q, v_prev), input v): the
    riccati plan is daqp's (active set: exact), also where velocity limits (boxes on v in the
    stage-wise form) bind. Clarabel at its default 1e-8 lands 2.6e-5 rad away there (its objective
    4e-4 above both)."""
    extra = [f"controllers.kinematic_mpc.velocity_limit_margin={margin}"]
    mpc, state, setup, _ = make_mpc(
        overrides=["controllers.kinematic_mpc.solver=daqp", *extra]
    )  # (Clarabel: 4 x slower)
    staged, _, _, _ = make_mpc(overrides=["controllers.kinematic_mpc.solver=riccati", *extra])
    assert staged.config.formulation == "stagewise"
    tick = 2450  # approaching the wrist singularity
    state = drive_to(mpc, state, tick)
    ref, x_ref, x_got = plans_of_both_forms(mpc, staged, state, tick)
    velocity = np.diff(np.vstack([state.q, x_got]), axis=0) / mpc.dt
    assert np.all(np.abs(velocity) <= mpc.v_max + 1e-6)
    if margin < 0.5:
        assert np.isclose(np.abs(velocity), mpc.v_max, rtol=1e-5).any()
    # the plans' gap measured (2026-12-17, ticks 2300, 2450 and 2600, both margins): at most 3.4e-6 rad,
    # riccati's relative tolerance 1e-9 on a Hessian that is nearly flat near the singularity; 3 x that
    # (Clarabel's own gap here, 2.6e-5, stays outside it); the objective is the sharper check below
    np.testing.assert_allclose(x_got, x_ref, atol=RICCATI_PLAN_GAP_RAD)
    assert dense_objective(mpc.qp, deviation(mpc, x_got)) == pytest.approx(
        dense_objective(mpc.qp, ref.x), rel=1e-9, abs=1e-15
    )


def _through_the_pass(overrides=()):
    """A kinematic MPC driven open loop into the wrist's flip, where its nominal asks ~49 × J4's and
    J6's acceleration limits: the tick's state, the MPC and the tick."""
    mpc, state, setup, _ = make_mpc(overrides=["controllers.kinematic_mpc.solver=daqp", *overrides])
    tick = 2900
    state = drive_to(mpc, state, tick)
    return mpc, state, setup, tick


@pytest.mark.parametrize("solver", ["daqp", "clarabel", "riccati"])
def test_planned_accelerations_keep_their_limits_where_they_bind(solver):
    extra = [f"controllers.kinematic_mpc.solver={solver}"]
    if solver == "riccati":
        extra.append("controllers.kinematic_mpc.formulation=stagewise")
    mpc, state, setup, tick = _through_the_pass(extra)
    a_max = mpc.config.acceleration_limit_margin * setup.limits.acceleration_rad_s2
    np.testing.assert_allclose(mpc.a_max, a_max)
    bound = 0
    for k in range(tick, tick + 40):
        command = mpc.compute(k * mpc.dt, state)
        assert mpc.last_stats.status == "Solved", mpc.last_stats.status
        acc = planned_accelerations(mpc, state, mpc.plan)
        assert np.all(np.abs(acc) <= a_max * (1 + 1e-6) + 1e-6), np.abs(acc / a_max).max()
        bound += int(np.any(np.abs(acc) >= 0.999 * a_max))
        state = RobotState(command.q_ref.copy(), command.dq_ref.copy())
    assert bound >= 20  # they do bind through the flip (else the test shows nothing)


def test_riccati_and_daqp_plan_the_same_where_acceleration_limits_bind():
    """Velocity increments as the stage-wise form's inputs: the acceleration limits are boxes there, rows of
    C in the sparse form; the same tick's QP gives the same plan."""
    mpc, state, _, tick = _through_the_pass()
    staged, _, _, _ = make_mpc(overrides=["controllers.kinematic_mpc.solver=riccati"])
    assert type(staged.form).__name__ == "StagewiseForm"
    ref, x_ref, x_got = plans_of_both_forms(mpc, staged, state, tick)
    acc = planned_accelerations(mpc, state, x_ref)
    assert np.isclose(np.abs(acc), mpc.a_max, rtol=1e-6).any()  # some bind
    np.testing.assert_allclose(x_got, x_ref, atol=1e-7)


def test_without_acceleration_limits_there_are_no_acceleration_rows():
    from tests.regression.cases import scenario_path

    limited, _, _, _ = make_mpc(overrides=["controllers.kinematic_mpc.solver=daqp"])
    off, _, _, _ = make_mpc(
        overrides=["controllers.kinematic_mpc.solver=daqp", "controllers.kinematic_mpc.acceleration_limits=false"]
    )
    n, N = limited.n, limited.N
    assert limited.qp.m == 2 * N * n and off.qp.m == N * n and off.a_max is None
    # a URDF gives no acceleration limits: none in the QP either (xArm6 from pybullet_data)
    xarm = build_from_scenario(
        scenario_path("xarm6"), "kinematic_mpc", ["controllers.kinematic_mpc.solver=daqp"]
    ).controller
    assert xarm.a_max is None and xarm.qp.m == xarm.N * xarm.n
    staged, _, _, _ = make_mpc(
        overrides=["controllers.kinematic_mpc.solver=riccati", "controllers.kinematic_mpc.acceleration_limits=false"]
    )
    staged.build_qp(0, np.zeros(n), np.zeros(n))
    assert np.all(staged.qp.lu <= -1e8) and np.all(staged.qp.uu >= 1e8)


def test_a_joint_running_into_its_position_limit_brakes_in_time():
    """The first step's braking bound: from the fastest velocity it allows, braking at the assumed
    share of the limit, a joint stops before its limit, and the bound allows that braking every tick."""
    mpc, _, _, _ = make_mpc(overrides=["controllers.kinematic_mpc.solver=daqp"])
    dt, a = mpc.dt, mpc.form.VIABLE_BRAKING * mpc.a_max
    q = mpc.upper - 0.3
    v = mpc.viable_velocity(q)[1]  # at the bound: as fast as allowed towards the upper limit
    for _ in range(100_000):
        q = q + dt * v
        # the bound counts the last, partial braking step as half a step: it can overrun by a dt²/8 then,
        # where the QP (which bounds positions too) takes that step shorter
        assert np.all(q <= mpc.upper + a * dt**2 / 8 + 1e-12)
        bound = mpc.viable_velocity(q)[1]
        v_next = np.maximum(v - a * dt, 0.0)  # braking at the assumed share of the limit
        assert np.all(v_next <= bound + 1e-9)
        v = np.minimum(v_next, bound)
        if not v.any():
            break
    assert not v.any()


def _numpy_stagewise_build(form, q, dq, terminal):
    """The stage-wise QP of a tick written in numpy as ``StagewiseForm.build``'s docstring lists it (the
    code the compiled kernel replaced), on a copy of the form's QP."""
    import copy

    n, N, dt = form.n, form.N, form.dt
    qp = copy.deepcopy(form.qp)
    H, lin = form._task_terms()
    qp.Q[1:, :n, :n] = H
    qp.q[:] = 0.0
    qp.q[1:, :n] = lin
    if form.terminal_P is not None:
        (p11, p12), (_, p22) = form.terminal_P
        H_N = H[-1]
        qp.Q[N, :n, :n] += p11 * H_N
        qp.Q[N, :n, n:] = p12 * H_N
        qp.Q[N, n:, :n] = p12 * H_N
        qp.Q[N, n:, n:] = np.diag(2.0 * form.Q_d) + p22 * H_N
        Hq, Hv = H_N @ form.q_nom[N], H_N @ ((form.q_nom[N] - form.q_nom[N - 1]) / dt)
        qp.q[N, :n] -= p11 * Hq + p12 * Hv
        qp.q[N, n:] -= p12 * Hq + p22 * Hv
    v_nom = np.diff(form.q_nom, axis=0) / dt
    qp.r[:], qp.b[:] = 0.0, 0.0
    qp.x0[:n], qp.x0[n:] = q, dq
    qp.lx[1:, :n], qp.ux[1:, :n] = form.lower, form.upper
    qp.lx[1:, n:], qp.ux[1:, n:] = -form.v_max, form.v_max
    if form.a_max is not None:
        v_lo, v_hi = form.viable_velocity(q)
        qp.lx[1, n:] = np.maximum(qp.lx[1, n:], v_lo)
        qp.ux[1, n:] = np.minimum(qp.ux[1, n:], v_hi)
    if terminal:
        eq, ev = form.bounds.position_tolerance_rad, form.bounds.velocity_tolerance_rad_s
        qp.lx[N, :n] = np.maximum(qp.lx[N, :n], form.q_nom[N] - eq)
        qp.ux[N, :n] = np.minimum(qp.ux[N, :n], form.q_nom[N] + eq)
        qp.lx[N, n:] = np.maximum(qp.lx[N, n:], v_nom[N - 1] - ev)
        qp.ux[N, n:] = np.minimum(qp.ux[N, n:], v_nom[N - 1] + ev)
    if form.a_max is not None:
        qp.lu[:], qp.uu[:] = -form.a_max * dt, form.a_max * dt
        qp.lu[0] = np.minimum(qp.lu[0], qp.ux[1, n:] - dq)
        qp.uu[0] = np.maximum(qp.uu[0], qp.lx[1, n:] - dq)
    centre = np.vstack([np.concatenate([q, dq]), np.hstack([form.q_nom[1:], v_nom])])
    u_centre = np.vstack([v_nom[0] - dq, np.diff(v_nom, axis=0)])
    qp.recentre(centre, u_centre)
    return qp


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["controllers.kinematic_mpc.acceleration_limits=false", "controllers.kinematic_mpc.terminal_bandwidth_rad_s=0"],
        ["controllers.kinematic_mpc.horizon=1", "controllers.kinematic_mpc.nominal_position_weight=1e-3"],
        ["controllers.kinematic_mpc.keep_residual=true", "controllers.kinematic_mpc.terminal_bandwidth_rad_s=20"],
    ],
    ids=["shipped", "no-limits-no-terminal-cost", "horizon-1-posture", "residual-terminal-cost"],
)
def test_the_compiled_stagewise_build_writes_the_numpy_qp(overrides):
    """Every array of the stage-wise QP the kernel writes equals the numpy build's, terminal box on and
    off, on a moving nominal near the wrist singularity and a state off it (velocity bounds binding)."""
    mpc, state, _, _ = make_mpc(overrides=["controllers.kinematic_mpc.formulation=stagewise", *overrides])
    tick = 2450
    state = drive_to(mpc, state, tick)
    mpc.rollout_fresh(tick, state.q)
    form = mpc.form
    dq = state.dq + 0.5 * mpc.v_max  # beyond some joints' limits: the first increment's widening acts
    for terminal in (False, True):
        expected = _numpy_stagewise_build(form, state.q, dq, terminal)
        got = form.build(state.q, dq, terminal)
        for name, a, b in zip(
            ["A", "B", "b", "Q", "S", "R", "q", "r", "x0", "lx", "ux", "lu", "uu"], got.arrays, expected.arrays
        ):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9, err_msg=name)
