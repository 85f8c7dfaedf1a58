"""The OSQP backend and the qpsolvers path against the exact core, on the same instances."""

from __future__ import annotations

import itertools

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from safefilter.core import INVALID_INPUT, OPTIMAL, RELAXED, project
from safefilter.qp import INACCURATE, OSQP_SETTINGS, ROW_TOLERANCE, OsqpProjector, project_qpsolvers, row_violation
from tests.core_cases import SIZES_M, SIZES_N, random_problem, violation_objective

pytestmark = [pytest.mark.filterwarnings("ignore:OSQP exited"), pytest.mark.filterwarnings("ignore:The default value of raise_error")]


def assert_same_answer(problem, u_core, status_core, u, status):
    """OPTIMAL: the same point to 1e-6, and OSQP's within the row tolerance.

    RELAXED: OSQP's two stages are first-order accurate, and on nearly
    feasible problems its point is up to ~1e-4 off; the core's answer must
    be at least as good in the lexicographic order (violation, then distance).
    """
    assert status == status_core
    u_nom, lb, ub, G, h = problem
    if status == OPTIMAL:
        np.testing.assert_allclose(u, u_core, rtol=0, atol=1e-6)
        assert row_violation(G, h, u) <= ROW_TOLERANCE
        assert np.all(u >= lb) and np.all(u <= ub)
    else:
        ours, theirs = violation_objective(G, h, u_core), violation_objective(G, h, u)
        assert ours <= theirs * (1 + 1e-6) + 1e-12
        if ours >= theirs * (1 - 1e-6):
            assert np.linalg.norm(u_core - u_nom) <= np.linalg.norm(u - u_nom) * (1 + 1e-6) + 1e-9
        np.testing.assert_allclose(u, u_core, rtol=0, atol=1e-3)


@pytest.mark.parametrize("n,m", list(itertools.product(SIZES_N, SIZES_M)))
def test_osqp_projector_agrees_with_core(n, m):
    rng = np.random.default_rng(1000 * n + m)  # the first instances of test_core's stream
    projector = OsqpProjector(n, m)  # one workspace for all: the control-loop use
    for _ in range(40):
        problem = random_problem(rng, n, m)
        u_core, status_core, slack_core = project(*problem)
        u, status, slack = projector.solve(*problem)
        assert status in (OPTIMAL, RELAXED, INACCURATE)
        if status == INACCURATE:
            continue  # allowed, never silently wrong: checked below that OPTIMAL is never off
        assert_same_answer(problem, u_core, status_core, u, status)


@pytest.mark.parametrize("n,m", [(1, 4), (2, 4), (3, 8), (6, 8), (16, 64)])
def test_qpsolvers_path_agrees_with_core(n, m):
    rng = np.random.default_rng(77 + n + m)
    inaccurate = 0
    for _ in range(12):
        problem = random_problem(rng, n, m)
        u_core, status_core, _ = project(*problem)
        u, status, slack = project_qpsolvers(*problem)
        if status == INACCURATE:
            inaccurate += 1
            continue
        assert_same_answer(problem, u_core, status_core, u, status)
    assert inaccurate <= 2


def test_osqp_never_reports_optimal_for_a_violating_point():
    """Many warm-started solves through one workspace: every OPTIMAL is within 1e-9."""
    rng = np.random.default_rng(5)
    projector = OsqpProjector(6, 8)
    worst = 0.0
    optimal = 0
    for _ in range(300):
        u_nom, lb, ub, G, h = random_problem(rng, 6, 8)
        u, status, _ = projector.solve(u_nom, lb, ub, G, h)
        if status == OPTIMAL:
            optimal += 1
            worst = max(worst, row_violation(G, h, u))
    assert optimal > 100
    assert worst <= ROW_TOLERANCE


def test_default_osqp_tolerances_overshoot_the_row():
    """Why the defaults are not acceptable: at eps = 1e-3 OSQP's points violate rows far beyond 1e-9."""
    rng = np.random.default_rng(9)
    worst_default = 0.0
    worst_tight = 0.0
    for _ in range(200):
        u_nom, lb, ub, G, h = random_problem(rng, 6, 8)
        u_core, status, _ = project(u_nom, lb, ub, G, h)
        if status != OPTIMAL:
            continue
        A = sp.csc_matrix(np.vstack([G, np.eye(6)]))
        l = np.concatenate([np.full(8, -np.inf), lb])
        u = np.concatenate([h, ub])
        solver = osqp.OSQP()
        solver.setup(P=sp.eye(6, format="csc"), q=-u_nom, A=A, l=l, u=u, verbose=False)
        x = solver.solve(raise_error=False).x
        worst_default = max(worst_default, row_violation(G, h, x))
        tight, tight_status, _ = OsqpProjector(6, 8).solve(u_nom, lb, ub, G, h)
        if tight_status == OPTIMAL:
            worst_tight = max(worst_tight, row_violation(G, h, tight))
    assert worst_default > 1e-4, worst_default
    assert worst_tight <= ROW_TOLERANCE


def test_relaxed_answers_match():
    rng = np.random.default_rng(21)
    found = 0
    projector = OsqpProjector(3, 8)
    while found < 15:
        problem = random_problem(rng, 3, 8)
        u_core, status_core, slack_core = project(*problem)
        if status_core != RELAXED:
            continue
        found += 1
        u, status, slack = projector.solve(*problem)
        assert status == RELAXED
        _, _, _, G, h = problem
        # same least violation, and the same point
        assert violation_objective(G, h, u) == pytest.approx(violation_objective(G, h, u_core), rel=1e-6, abs=1e-9)
        np.testing.assert_allclose(u, u_core, atol=1e-5)


@pytest.mark.parametrize("backend", ["osqp", "qpsolvers"])
def test_invalid_input(backend):
    solve = OsqpProjector(2, 1).solve if backend == "osqp" else project_qpsolvers
    u, status, slack = solve(np.array([np.nan, 0.0]), np.array([0.1, 0.1]), np.array([0.4, 0.4]),
                             np.ones((1, 2)), np.ones(1))
    assert status == INVALID_INPUT and np.all(u == 0.1) and np.all(slack == 0)
    u, status, slack = solve(np.zeros(2), np.array([0.5, 0.0]), np.array([0.1, 1.0]), np.ones((1, 2)), np.ones(1))
    assert status == INVALID_INPUT and np.all(np.isfinite(u))


def test_wrong_sizes_raise():
    with pytest.raises(ValueError, match="n must"):
        OsqpProjector(0, 2)
    projector = OsqpProjector(2, 1)
    with pytest.raises(ValueError, match="projector is n=2, m=1"):
        projector.solve(np.zeros(2), -np.ones(2), np.ones(2), np.ones((2, 2)), np.ones(2))


def test_settings_are_the_documented_ones():
    assert OSQP_SETTINGS["eps_abs"] <= 1e-9 and OSQP_SETTINGS["eps_rel"] <= 1e-9
    assert OSQP_SETTINGS["polishing"] is True
