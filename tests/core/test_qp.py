"""The OSQP backend and the qpsolvers path against the exact core, on the same instances."""

from __future__ import annotations

import itertools

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from safefilter.core import INVALID_INPUT, OPTIMAL, RELAXED, project
from safefilter.qp import INACCURATE, OSQP_SETTINGS, ROW_TOLERANCE, OsqpProjector, project_qpsolvers, row_violation
from tests.core.core_cases import SIZES_M, SIZES_N, random_problem, violation_objective

pytestmark = [pytest.mark.filterwarnings("ignore:OSQP exited"), pytest.mark.filterwarnings("ignore:The default value of raise_error")]


def assert_same_answer(problem, u_core, status_core, u, status):
    """OPTIMAL: the same point, and OSQP's within the row tolerance. OSQP_SETTINGS
    (eps 1e-9, polishing) land within 1.6e-9 of the core on these instances (measured
    over the 785 OPTIMAL answers of test_osqp_projector_agrees_with_core): 5e-9.

    RELAXED: OSQP's two stages are first-order accurate: its least violation is up to
    7% above the core's and its point up to 2.2e-4 away (measured, same instances).
    The core's answer must be at least as good in the lexicographic order (violation,
    then distance); the distance is compared only where the violations tie to 1e-12,
    and then to 1e-6: the violation is flat (quadratic) at its minimum, so a tie to
    1e-12 leaves ~1e-6 of room in the point (5e-11 relative more violation bought 4e-6
    relative less distance on a 2 x 64 instance).
    """
    assert status == status_core
    u_nom, lb, ub, G, h = problem
    if status == OPTIMAL:
        np.testing.assert_allclose(u, u_core, rtol=0, atol=5e-9)
        assert row_violation(G, h, u) <= ROW_TOLERANCE
        assert np.all(u >= lb) and np.all(u <= ub)
    else:
        ours, theirs = violation_objective(G, h, u_core), violation_objective(G, h, u)
        assert ours <= theirs * (1 + 1e-9) + 1e-12
        if ours >= theirs * (1 - 1e-12):
            assert np.linalg.norm(u_core - u_nom) <= np.linalg.norm(u - u_nom) * (1 + 1e-6) + 1e-12
        np.testing.assert_allclose(u, u_core, rtol=0, atol=5e-4)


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


def test_loose_osqp_answers_are_not_optimal():
    """The backend grades every answer itself: at OSQP's default eps (1e-3) without
    polishing, OSQP reports OSQP_SOLVED for points that miss rows by up to ~1e-3; those
    must come back INACCURATE, never OPTIMAL (an OPTIMAL must be within 1e-9)."""
    rng = np.random.default_rng(31)
    projector = OsqpProjector(6, 8, eps_abs=1e-3, eps_rel=1e-3, polishing=False)
    graded = 0
    for _ in range(100):
        problem = random_problem(rng, 6, 8)
        if project(*problem)[1] != OPTIMAL:
            continue  # feasible problems only: RELAXED answers violate rows by design
        u, status, _ = projector.solve(*problem)
        assert projector.last_osqp_status == osqp.SolverStatus.OSQP_SOLVED
        _, _, _, G, h = problem
        if row_violation(G, h, u) > ROW_TOLERANCE:
            graded += 1
            assert status == INACCURATE
        else:
            assert status == OPTIMAL
    assert graded >= 10  # the loose settings do miss rows on these instances


def test_unsolved_osqp_is_inaccurate_even_on_a_good_point():
    """OSQP stopped by max_iter = 1 has not solved anything, whatever its point: with rows
    far away (h = 100) every point of the box meets them, so the clipped point passes the
    row check, and the status must still be INACCURATE (OSQP did not say SOLVED)."""
    rng = np.random.default_rng(32)
    projector = OsqpProjector(3, 2, max_iter=1, polishing=False)
    for _ in range(20):
        G, h = rng.normal(size=(2, 3)), np.full(2, 100.0)
        u, status, _ = projector.solve(rng.normal(size=3) * 3.0, -np.ones(3), np.ones(3), G, h)
        assert projector.last_osqp_status == osqp.SolverStatus.OSQP_MAX_ITER_REACHED
        assert row_violation(G, h, u) <= ROW_TOLERANCE  # the point itself would pass
        assert status == INACCURATE
