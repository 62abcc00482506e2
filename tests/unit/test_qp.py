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
