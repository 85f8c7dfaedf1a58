"""``project_feasible_into``: the core's solve without its stages for an empty set, for callers
with a fallback of their own.

Its contract (safefilter/core/kernels.py): where the set has a point it is the projection (the
answer of ``project_into``, bit for bit beyond two inputs; checked against quadprog); where it
has none it says ``RELAXED`` with ``u_nom`` clipped to the box, never ``OPTIMAL``.
"""

from __future__ import annotations

import numpy as np
import pytest

from safefilter.core.kernels import (
    INVALID_INPUT,
    OPTIMAL,
    RELAXED,
    project_feasible_into,
    project_feasible_planar_into,
    project_into,
    workspace,
)
from tests.core.core_cases import SIZES_M, SIZES_N, quadprog_projection, random_problem, row_scale


def _solve(kernel, u_nom, lb, ub, G, h):
    n, m = u_nom.shape[0], G.shape[0]
    u, slack, dual = np.zeros(n), np.zeros(m), np.zeros(m + n)
    fwork, iwork = workspace()
    status = kernel(u_nom, lb, ub, np.ascontiguousarray(G).reshape(m, n), h, u, slack, dual, fwork, iwork)
    return status, u, slack, dual


@pytest.mark.parametrize("kernel", [project_feasible_into, project_feasible_planar_into])
@pytest.mark.parametrize("n", SIZES_N)
@pytest.mark.parametrize("m", SIZES_M)
def test_where_the_set_has_a_point_it_is_the_projection(kernel, n, m):
    rng = np.random.default_rng([n, m, 11])
    feasible = infeasible = 0
    for _ in range(60):
        problem = random_problem(rng, n, m)
        u_nom, lb, ub, G, h = problem
        reference, u_ref, _, _ = _solve(project_into, *problem)
        status, u, slack, dual = _solve(kernel, *problem)
        if reference == OPTIMAL:
            feasible += 1
            assert status == OPTIMAL
            exact = quadprog_projection(*problem)
            assert np.max(np.abs(u - exact)) <= 1e-9 * max(1.0, np.max(np.abs(exact)))
            if n > 2 or (n == 2 and kernel is project_feasible_planar_into):  # the same solves in the same order
                assert np.array_equal(u, u_ref)
            else:  # project_into's one- and two-input paths: other arithmetic
                assert np.max(np.abs(u - u_ref)) <= 1e-9 * max(1.0, np.max(np.abs(u_ref)))
            assert np.all(G @ u - h <= 1e-12 * row_scale(G, h, u))
            assert np.all(lb <= u) and np.all(u <= ub)
            assert not slack.any()
            # stationarity with the multipliers it reports: u - u_nom + G' dual_rows + dual_bounds = 0
            assert np.all(dual[:m] >= 0.0)
            residual = u - u_nom + G.T @ dual[:m] + dual[m:]
            assert np.max(np.abs(residual)) <= 1e-9 * max(1.0, np.max(np.abs(u_nom)))
        else:
            assert reference == RELAXED
            infeasible += 1
            assert status == RELAXED
            clipped = np.clip(u_nom, lb, ub)
            assert np.array_equal(u, clipped)
            assert np.allclose(slack, np.maximum(G @ u - h, 0.0), rtol=1e-13, atol=1e-15)
            assert not dual.any()
    assert feasible > 0
    if m > n:  # both branches taken where rows can exclude the box
        assert infeasible > 0


def test_a_row_no_input_satisfies_is_relaxed_not_optimal():
    # 0 . u <= -1 cannot hold; the other row alone is feasible
    u_nom = np.array([1.0, 2.0])
    G = np.array([[0.0, 0.0], [1.0, 0.0]])
    h = np.array([-1.0, 0.5])
    lb, ub = np.full(2, -np.inf), np.full(2, np.inf)
    status, u, slack, _ = _solve(project_feasible_into, u_nom, lb, ub, G, h)
    assert status == RELAXED
    assert np.array_equal(u, u_nom)
    assert slack[0] == 1.0


def test_bad_input_is_invalid_with_the_core_fallback_point():
    u_nom = np.array([np.nan, 0.3, 0.1])
    lb, ub = np.array([0.2, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    G, h = np.ones((2, 3)), np.ones(2)
    reference, u_ref, _, _ = _solve(project_into, u_nom, lb, ub, G, h)
    status, u, _, _ = _solve(project_feasible_into, u_nom, lb, ub, G, h)
    assert reference == status == INVALID_INPUT
    assert np.array_equal(u, u_ref)
    # sizes that do not fit: answered without touching memory outside the arrays
    status, u, _, _ = _solve(project_feasible_into, np.zeros(17), np.full(17, -1.0), np.ones(17), np.ones((1, 17)),
                             np.ones(1))
    assert status == INVALID_INPUT
