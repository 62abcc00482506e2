"""The solver boundary: the same QP through every installed solver; updates; failures."""

import numpy as np
import pytest
from scipy import sparse

from hmpc_cli.qp import QpData, QpSolver, available_solvers


def random_qp(seed=0, n=8, m=6):
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(n, n))
    data = QpData(sparse.csc_matrix(L @ L.T + np.eye(n)), sparse.csc_matrix(rng.normal(size=(m, n))))
    data.q[:] = 5 * rng.normal(size=n)
    data.l[:] = -1.0
    data.u[:] = 1.0
    data.l[0] = data.u[0] = 0.3  # one equality row
    return data


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_solvers_agree_on_a_constrained_qp(solver):
    if solver not in available_solvers():
        pytest.skip(f"{solver} not installed")
    data = random_qp()
    reference = QpSolver(data, "clarabel").solve()
    other = QpSolver(data, solver).solve()
    assert reference.solved and other.solved
    np.testing.assert_allclose(other.x, reference.x, atol=1e-7)
    Cx = data.C @ reference.x
    assert Cx[0] == pytest.approx(0.3, abs=1e-8)
    assert np.all(Cx >= -1 - 1e-8) and np.all(Cx <= 1 + 1e-8)
    assert np.sum(np.isclose(np.abs(Cx[1:]), 1.0, atol=1e-7)) >= 1  # some bound is active


def test_an_updated_clarabel_solve_equals_a_fresh_one():
    data = random_qp(1)
    solver = QpSolver(data, "clarabel")
    solver.solve()
    data.q[:] *= -1
    data.P_data[:] *= 2
    data.u[1] = 0.2
    updated = solver.solve()
    fresh = QpSolver(data, "clarabel").solve()
    np.testing.assert_allclose(updated.x, fresh.x, atol=1e-9)


def test_infeasible_and_non_finite_problems_are_failures_not_iterates():
    data = random_qp(2)
    data.l[1], data.u[1] = 5.0, 5.0  # together with the box on the same row below: infeasible
    data.C_data[:] = 0.0
    data.C_data[data.positions("C", np.array([1]), np.array([0]))] = 1.0
    result = QpSolver(data, "clarabel").solve()
    assert not result.solved and result.x is None
    data = random_qp(3)
    data.q[2] = np.nan
    result = QpSolver(data, "clarabel").solve()
    assert not result.solved and result.status == "NonFiniteData"


OTHER_SOLVERS = ["daqp", "quadprog", "osqp", "piqp"]


def bounded_qp(seed=0, n=10, m=8, full=False):
    """A strictly convex QP with an equality row, two-sided rows and variable bounds, some active."""
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(n, n))
    C = rng.normal(size=(m, n))
    data = QpData(sparse.csc_matrix(np.triu(L @ L.T + np.eye(n))), sparse.csc_matrix(np.ones((m, n)) if full else C))
    if full:
        data.C_dense[:] = C
    else:
        data.C_data[:] = sparse.csc_matrix(C).data
    data.q[:] = 5 * rng.normal(size=n)
    data.l[:], data.u[:] = -1.0, 1.0
    data.l[0] = data.u[0] = 0.3
    data.lb[:], data.ub[:] = -0.4, 0.5
    return data


def assert_feasible(data, x, tol=1e-6):
    P, q, C, lo, hi = data.dense()
    Cx = C @ x
    assert np.all(Cx >= lo - tol) and np.all(Cx <= hi + tol)


@pytest.mark.parametrize("solver", OTHER_SOLVERS)
@pytest.mark.parametrize("full", [False, True])
def test_every_solver_finds_the_same_optimum_with_bounds(solver, full):
    if solver not in available_solvers():
        pytest.skip(f"{solver} not installed")
    data = bounded_qp(full=full)
    reference = QpSolver(data, "clarabel").solve()
    other = QpSolver(data, solver).solve()
    assert reference.solved and other.solved, other.status
    assert_feasible(data, reference.x)
    np.testing.assert_allclose(other.x, reference.x, atol=1e-5 if solver == "osqp" else 1e-7)
    assert np.sum(np.isclose(reference.x, 0.5) | np.isclose(reference.x, -0.4)) >= 1  # a bound is active


@pytest.mark.parametrize("settings", [{"factorize": "daqp"}, {"factorize": "lapack", "lazy_rows": False}, {}])
def test_daqp_forms_agree_and_lazy_rows_end_feasible(settings):
    if "daqp" not in available_solvers():
        pytest.skip("daqp not installed")
    data = bounded_qp(seed=4, n=30, m=60, full=True)
    data.l[:], data.u[:] = -0.6, 0.6  # tight rows: the bound-only relaxation violates some
    reference = QpSolver(data, "clarabel").solve()
    other = QpSolver(data, "daqp", **settings).solve()
    assert reference.solved and other.solved
    np.testing.assert_allclose(other.x, reference.x, atol=1e-7)
    assert_feasible(data, other.x)


def test_warm_starts_across_shifted_stages_change_nothing_but_the_work():
    if "daqp" not in available_solvers():
        pytest.skip("daqp not installed")
    data = bounded_qp(seed=5, n=12, m=12, full=True)
    data.set_stage_shift([(0, 4, 3)], [(0, 4, 3)])
    warm = QpSolver(data, "daqp")
    warm.solve()
    rng = np.random.default_rng(1)
    for _ in range(5):
        data.q[:] += 0.5 * rng.normal(size=data.n)
        x_warm = warm.solve().x
        x_cold = QpSolver(data, "daqp", warm_start=False).solve().x
        np.testing.assert_allclose(x_warm, x_cold, atol=1e-9)


def test_a_dense_hessian_reaches_sparse_and_dense_solvers_alike():
    data = bounded_qp(seed=6, full=True)
    data2 = QpData(sparse.csc_matrix(np.ones((data.n, data.n))), sparse.csc_matrix(np.ones((data.m, data.n))))
    for name in ("q", "l", "u", "lb", "ub"):
        getattr(data2, name)[:] = getattr(data, name)
    data2.C_dense[:] = data.C_dense
    data2.set_hessian_dense(data.hessian_dense().copy())
    reference = QpSolver(data, "clarabel").solve()
    via_dense = QpSolver(data2, "clarabel").solve()
    np.testing.assert_allclose(via_dense.x, reference.x, atol=1e-8)
    data2.q[0] = np.nan
    assert QpSolver(data2, "clarabel").solve().status == "NonFiniteData"


@pytest.mark.parametrize("solver", ["clarabel", *OTHER_SOLVERS])
def test_crossed_bounds_are_infeasible_for_every_solver(solver):
    """A QP whose lower bound passes its upper one (a terminal box outside the joint limits, say) is
    not solved — never the previous tick's solution handed back as solved (OSQP's update refuses such
    data with only a printed error, and its solve then returns the old problem's solution)."""
    if solver not in available_solvers():
        pytest.skip(f"{solver} not installed")
    data = bounded_qp(seed=4)
    qp = QpSolver(data, solver)
    assert qp.solve().solved
    data.l[1], data.u[1] = 0.8, 0.7  # a row
    assert not qp.solve().solved
    data.l[1], data.u[1] = -1.0, 1.0
    assert qp.solve().solved
    data.lb[2], data.ub[2] = 0.6, 0.5  # a variable bound
    result = qp.solve()
    assert not result.solved and result.x is None


@pytest.mark.parametrize(
    ("solver", "settings", "expected"),
    [
        ("clarabel", {"max_iter": -5}, "max_iter: -5 must be a whole number from 1 to 10,000,000"),
        ("clarabel", {"max_iter": 10**23}, "max_iter: 1e+23 must be a whole number"),
        ("osqp", {"max_iter": -1}, "max_iter: -1 must be a whole number"),
        ("riccati", {"max_iter": 10**23}, "max_iter: 1e+23 must be a whole number"),
        ("piqp", {"max_iter": -1}, "max_iter: -1 must be a whole number"),
        ("daqp", {"iter_limit": -1}, "iter_limit: -1 must be a whole number"),
        ("clarabel", {"tol_gap_abs": 0.0}, "tol_gap_abs: 0 must be positive"),
        ("clarabel", {"tol_feas": float("nan")}, "tol_feas: nan is not a finite number"),
    ],
)
def test_solver_settings_out_of_range_are_refused_before_any_solver_sees_them(solver, settings, expected):
    """Issue 30 B: these crashed Clarabel and OSQP with tracebacks, or were taken silently by piqp and daqp
    (every QP then failed), or passed the check and crashed the run (riccati)."""
    from hmpc_cli.errors import SolverError
    from hmpc_cli.qp.settings import check_solver_settings

    with pytest.raises(SolverError, match=expected.replace("(", r"\(").replace("+", r"\+")):
        check_solver_settings(solver, settings)


def test_settings_in_range_with_iter_or_tol_in_their_words_pass():
    from hmpc_cli.qp.settings import check_ranges

    check_ranges(
        {"iterative_refinement_stop_ratio": 4.5, "cycle_tol": 10, "equilibrate_max_iter": 20, "verbose": False}
    )
