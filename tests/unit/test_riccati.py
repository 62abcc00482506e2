"""The stage-wise QP and its Riccati interior point (solver: riccati) against Clarabel and daqp."""

from __future__ import annotations

import numpy as np
import pytest

from hmpc_cli.qp import INFINITY, QpSolver, StageQp
from hmpc_cli.qp.clarabel import TIGHT_CLARABEL
from hmpc_cli.qp.riccati import RiccatiSolver


def random_qp(
    seed: int, N: int = 8, nx: int = 4, nu: int = 2, state_box: float = 3.0, input_box: float = 0.5, nw: int = 0
):
    """A convex stage-wise QP with cross terms, affine dynamics and boxes on u and x; with nw = nu
    the last nu states are the previous input (their w_{k+1} = u_k + b_w)."""
    rng = np.random.default_rng(seed)
    qp = StageQp(N, nx, nu, nw)
    ny = nx - nw
    for k in range(N):
        qp.A[k] = np.eye(ny) + 0.1 * rng.normal(size=(ny, ny))
        qp.B[k] = rng.normal(size=(ny, nu))
        qp.b[k] = 0.1 * rng.normal(size=nx)
        M = rng.normal(size=(nx + nu, nx + nu))
        H = M @ M.T / (nx + nu) + 0.01 * np.eye(nx + nu)
        qp.R[k], qp.S[k] = H[:nu, :nu], H[:nu, nu:]
        if k > 0:
            qp.Q[k] = H[nu:, nu:]
        qp.r[k] = rng.normal(size=nu)
        qp.q[k] = rng.normal(size=nx)
    M = rng.normal(size=(nx, nx))
    qp.Q[N] = M @ M.T / nx
    qp.q[N] = rng.normal(size=nx)
    qp.x0[:] = rng.normal(size=nx)
    qp.lu[:], qp.uu[:] = -input_box, input_box
    qp.lx[1:], qp.ux[1:] = -state_box, state_box
    return qp


def reference(qp: StageQp, solver: str = "clarabel"):
    """Clarabel (tight) or daqp on the same problem as a general QP: (x, u, objective)."""
    settings = TIGHT_CLARABEL if solver == "clarabel" else {}
    result = QpSolver(qp.dense(), solver, **settings).solve()
    assert result.solved, result.status
    X = qp.N * qp.nx
    x, u = result.x[:X].reshape(qp.N, qp.nx), result.x[X:].reshape(qp.N, qp.nu)
    return x, u, qp.objective(x, u)


def solve(qp: StageQp, **kw):
    solver = RiccatiSolver(qp, **kw)
    status, solved, iterations = solver.solve()
    return solver, status, solved, iterations


def check_feasible(qp: StageQp, x: np.ndarray, u: np.ndarray, tol: float = 1e-7) -> None:
    np.testing.assert_allclose(x, qp.rollout(u), atol=tol)
    assert np.all(u >= qp.lu - tol) and np.all(u <= qp.uu + tol)
    assert np.all(x >= qp.lx[1:] - tol) and np.all(x <= qp.ux[1:] + tol)


@pytest.mark.parametrize("nw", [0, 2], ids=["general", "previous-input states"])
@pytest.mark.parametrize("seed", range(8))
def test_random_problems_with_active_bounds_reach_clarabels_optimum(seed, nw):
    """Also with the state ending in the previous input (the recursion's closed form for w, the
    rate term's structure), against Clarabel on the whole matrices (``StageQp.dense``)."""
    qp = random_qp(seed, nx=4 + nw, nw=nw, state_box=5.0 if nw else 3.0)
    solver, status, solved, iterations = solve(qp)
    assert solved, status
    x_ref, u_ref, f_ref = reference(qp)
    f = qp.objective(solver.x, solver.u)
    assert abs(f - f_ref) <= 1e-6 * max(1.0, abs(f_ref))
    check_feasible(qp, solver.x, solver.u)
    # the bounds do bind: the problem is not an unconstrained LQ in disguise
    assert np.isclose(np.abs(u_ref), 0.5, atol=1e-6).any()
    assert iterations < 30


def test_active_state_bounds_and_a_terminal_box():
    qp = random_qp(11, N=10, state_box=0.8, input_box=2.0)
    qp.lx[-1], qp.ux[-1] = -0.05, 0.05  # the terminal box: x_N near the origin
    solver, status, solved, _ = solve(qp)
    assert solved, status
    x_ref, _, f_ref = reference(qp)
    assert abs(qp.objective(solver.x, solver.u) - f_ref) <= 1e-6 * max(1.0, abs(f_ref))
    check_feasible(qp, solver.x, solver.u)
    assert np.isclose(np.abs(x_ref), 0.8, atol=1e-6).any() and np.isclose(np.abs(x_ref[-1]), 0.05, atol=1e-6).any()


def test_one_sided_and_absent_bounds():
    qp = random_qp(5)
    qp.lu[:, 0] = -INFINITY  # u_0 bounded above only
    qp.ux[1:, 1] = INFINITY  # x_1 bounded below only
    qp.lx[1:, 2], qp.ux[1:, 2] = -INFINITY, INFINITY  # x_2 free
    solver, status, solved, _ = solve(qp)
    assert solved, status
    # Clarabel calls this one dual infeasible (its ±1e9 rows for the absent bounds); daqp drops them
    _, _, f_ref = reference(qp, "daqp")
    assert abs(qp.objective(solver.x, solver.u) - f_ref) <= 1e-6 * max(1.0, abs(f_ref))


def test_an_unconstrained_problem_is_one_riccati_solve():
    qp = random_qp(2)
    qp.lu[:], qp.uu[:] = -INFINITY, INFINITY
    qp.lx[:], qp.ux[:] = -INFINITY, INFINITY
    solver, status, solved, iterations = solve(qp)
    assert solved and iterations == 1, (status, iterations)
    _, _, f_ref = reference(qp, "daqp")
    assert abs(qp.objective(solver.x, solver.u) - f_ref) <= 1e-8 * max(1.0, abs(f_ref))


def test_an_unreachable_terminal_box_is_a_failure_not_an_iterate():
    qp = random_qp(3, input_box=0.01)
    qp.lx[-1], qp.ux[-1] = 50.0, 51.0  # far outside what |u| ≤ 0.01 can reach
    qp.lx[1:-1], qp.ux[1:-1] = -INFINITY, INFINITY
    solver, status, solved, _ = solve(qp, max_iter=40)
    assert not solved and status in ("MaxIterations", "PrimalInfeasible", "NumericalError")
    result = QpSolver(qp, "riccati", max_iter=40).solve()
    assert not result.solved and result.x is None


def test_crossed_bounds_are_reported_at_once():
    qp = random_qp(4)
    qp.lu[2, 1], qp.uu[2, 1] = 1.0, -1.0
    _, status, solved, iterations = solve(qp)
    assert not solved and status == "PrimalInfeasible" and iterations == 0


def test_non_finite_data_is_refused_before_the_solver():
    qp = random_qp(6)
    qp.A[3, 0, 0] = np.nan
    result = QpSolver(qp, "riccati").solve()
    assert not result.solved and result.status == "NonFiniteData"


def test_warm_and_cold_starts_reach_the_same_optimum():
    qp = random_qp(7)
    warm = RiccatiSolver(qp, warm_start=True)
    assert warm.solve()[1]
    f_first = qp.objective(warm.x, warm.u)
    qp.x0 += 0.01  # the next tick: a nearby problem, started from the shifted solution
    assert warm.solve()[1]
    cold = RiccatiSolver(qp, warm_start=False)
    assert cold.solve()[1]
    f_warm, f_cold = qp.objective(warm.x, warm.u), qp.objective(cold.x, cold.u)
    assert abs(f_warm - f_cold) <= 1e-7 * max(1.0, abs(f_cold))
    assert f_first != f_warm


def test_warm_starts_keep_the_far_bounds_multipliers_out_of_the_denormals():
    """A closed loop's warm starts, tick after tick, on bounds that never bind: each iteration shrinks
    their multipliers ~200 ×, so carried on they used to sink through the denormals to 0 in ~130 ticks,
    where the start took 1 and the tick 4-6 iterations (every ~130 ms, the dynamic MPC's p99). Floored
    at the warm start, every tick stays at the one or two iterations of its neighbours."""
    qp = random_qp(3, N=10, state_box=1e3, input_box=1e3)
    solver = RiccatiSolver(qp)
    iterations = []
    for tick in range(300):
        qp.x0[:] = np.sin(0.05 * tick + np.arange(qp.nx))  # a state that moves, as a closed loop's does
        status, solved, its = solver.solve()
        assert solved, status
        iterations.append(its)
        held = solver.lam[solver.lam > 0]
        assert held.min() > 1e-300, f"tick {tick}: a multiplier sank to {held.min():.3g}"
    assert max(iterations[10:]) <= max(iterations[10:20]) + 1, iterations
    # where nothing binds the corrector is skipped (its right-hand side ~1e-20 of the gradients): the
    # predictor's full step still lands on the optimum
    x_ref, u_ref, f_ref = reference(qp)
    np.testing.assert_allclose(solver.u, u_ref, atol=1e-7)
    assert abs(qp.objective(solver.x, solver.u) - f_ref) <= 1e-9 * max(1.0, abs(f_ref))


@pytest.mark.parametrize("nw", [0, 2], ids=["general", "previous-input states"])
@pytest.mark.parametrize("box", [1e3, 0.6], ids=["far boxes", "binding boxes"])
def test_warm_started_ticks_end_where_the_full_stopping_test_would(box, nw):
    """Closed-loop warm starts, tick after tick. The kernel stops after a full Newton step whose
    second-order terms are negligible without the last residual pass (the residuals are linear in the
    step): what it returns must be what the full test accepts. Far boxes (nothing binds, the short exit
    every tick): handed back as a start with no iteration allowed, each solution passes the full test
    (gradients, costates, the bounds' and dynamics' residuals and the gap evaluated afresh). Binding
    boxes (a start is pulled 1 % inside a box, so that check does not apply there): every tenth tick
    reaches Clarabel's optimum."""
    from hmpc_cli.qp import riccati_kernels as rk

    qp = random_qp(11, N=12, state_box=box, input_box=box, nx=4 + nw, nw=nw)
    solver = RiccatiSolver(qp)
    u_start, lam = np.zeros_like(solver.u_start), np.zeros_like(solver.lam)  # the kernel's own warm start
    bound = False
    for tick in range(100):
        qp.x0[: qp.nx - nw] = 0.5 * np.sin(0.05 * tick + np.arange(qp.nx - nw))
        if box > 1.0:
            x, u = np.zeros_like(solver.x), np.zeros_like(solver.u)
            status, _ = rk.solve_stagewise(*qp.arrays, u_start, lam, solver.tolerance, 50, x, u)
            assert status == rk.SOLVED, (tick, status)
            again = rk.solve_stagewise(*qp.arrays, u.copy(), lam.copy(), solver.tolerance, 0, x.copy(), u.copy())
            assert again == (rk.SOLVED, 0), f"tick {tick}: returned as solved, but the full test fails"
            rk.shift_warm_start(u, u_start, lam, qp.nx)
        else:
            status, solved, _ = solver.solve()
            assert solved, (tick, status)
            if tick % 10 == 0:
                x_ref, u_ref, f_ref = reference(qp)
                assert abs(qp.objective(solver.x, solver.u) - f_ref) <= 1e-6 * max(1.0, abs(f_ref)), tick
                bound = bound or np.isclose(np.abs(u_ref), box, atol=1e-6).any()
    assert box > 1.0 or bound  # the binding boxes do bind


def test_the_solution_layout_is_states_then_inputs():
    qp = random_qp(8)
    result = QpSolver(qp, "riccati").solve()
    assert result.solved and result.x.size == qp.n
    X = qp.N * qp.nx
    x, u = result.x[:X].reshape(qp.N, qp.nx), result.x[X:].reshape(qp.N, qp.nu)
    check_feasible(qp, x, u)


def test_solvers_refuse_the_other_kind_of_qp():
    from hmpc_cli.errors import SolverError

    qp = random_qp(9)
    with pytest.raises(SolverError, match="stage-wise"):
        QpSolver(qp, "clarabel")
    with pytest.raises(SolverError, match="stage-wise"):
        QpSolver(qp.dense(), "riccati")


def test_riccati_settings_are_checked():
    from hmpc_cli.errors import SolverError
    from hmpc_cli.qp import check_solver_settings

    check_solver_settings("riccati", {"max_iter": 30, "warm_start": False})
    with pytest.raises(SolverError, match="no setting tol"):
        check_solver_settings("riccati", {"tol": 1e-3})
    with pytest.raises(SolverError, match="max_iter"):
        check_solver_settings("riccati", {"max_iter": 0})


def test_recentring_moves_the_minimiser_and_nothing_else():
    qp = random_qp(12)
    solver, _, solved, _ = solve(qp)
    assert solved
    x, u = solver.x.copy(), solver.u.copy()
    rng = np.random.default_rng(0)
    x_bar, u_bar = rng.normal(size=(qp.N + 1, qp.nx)), 0.1 * rng.normal(size=(qp.N, qp.nu))
    qp.recentre(x_bar, u_bar)
    solver, _, solved, _ = solve(qp)
    assert solved
    np.testing.assert_allclose(solver.u + u_bar, u, atol=1e-6)
    np.testing.assert_allclose(solver.x + x_bar[1:], x, atol=1e-6)
