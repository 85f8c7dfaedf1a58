"""The projection core against the KKT conditions and an independent exact solver (quadprog)."""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import zlib
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safefilter.core import INVALID_INPUT, M_MAX, N_MAX, OPTIMAL, RELAXED, Projector, project, project_interval
from safefilter._numba import cache as _numba_cache
from safefilter.core import dual_active_set, fast_path, kernels
from safefilter.core.kernels import CONTRACT, FWORK_SIZE, IWORK_SIZE, project_into, workspace
from tests.core.core_cases import (
    DEGENERATE_FAMILIES,
    SIZES_M,
    SIZES_N,
    check_kkt,
    degenerate_problem,
    exact_certificate,
    daqp_projection,
    least_violation_reference,
    quadprog_projection,
    random_problem,
    row_scale,
    violation_objective,
)

INSTANCES_PER_SIZE = 400  # 25 sizes -> 10,000 instances


def _solve(problem):
    u_nom, lb, ub, G, h = problem
    projector = Projector(u_nom.shape[0], G.shape[0])
    u, status, slack = projector.solve(u_nom, lb, ub, G, h, check=True)
    return u.copy(), status, slack.copy(), projector.dual.copy()


@pytest.mark.parametrize("n,m", list(itertools.product(SIZES_N, SIZES_M)))
def test_random_instances_kkt_and_quadprog(n, m):
    rng = np.random.default_rng(1000 * n + m)
    counts = {OPTIMAL: 0, RELAXED: 0}
    for _ in range(INSTANCES_PER_SIZE):
        problem = random_problem(rng, n, m)
        u, status, slack, dual = _solve(problem)
        assert status in counts
        counts[status] += 1
        assert np.all(np.isfinite(u))
        if status == OPTIMAL:
            check_kkt(*problem, u, dual)
            reference = quadprog_projection(*problem)
            np.testing.assert_allclose(u, reference, rtol=0, atol=1e-9 * max(1.0, np.abs(reference).max()))
            assert np.all(slack == 0.0)
        else:
            # quadprog must agree that no point satisfies rows and box
            with pytest.raises(ValueError, match="inconsistent"):
                quadprog_projection(*problem)
            u_nom, lb, ub, G, h = problem
            assert np.all(u >= lb) and np.all(u <= ub)
            # the same sum in another order: equal to a few ulps of the row's terms
            terms = np.abs(h) + np.abs(G) @ np.abs(u)
            assert np.all(np.abs(slack - np.maximum(G @ u - h, 0.0)) <= 4 * np.finfo(float).eps * terms)
            assert slack.max() > 0.0
    if m == 0:
        assert counts[RELAXED] == 0
    if m >= 4 and n <= 6:
        # the generator must exercise both branches where both occur
        assert counts[RELAXED] > 0 and counts[OPTIMAL] > 0


finite_floats = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def problems(draw):
    n = draw(st.integers(1, 6))
    m = draw(st.integers(0, 10))
    u_nom = draw(arrays(np.float64, n, elements=finite_floats))
    # coefficients either exactly zero or of a size quadprog (the reference) does not round away
    coefficient = st.one_of(st.just(0.0), st.floats(1e-6, 10), st.floats(-10, -1e-6))
    G = draw(arrays(np.float64, (m, n), elements=coefficient))
    h = draw(arrays(np.float64, m, elements=st.floats(-10, 10, allow_nan=False)))
    lo = draw(arrays(np.float64, n, elements=st.floats(-100, 0, allow_nan=False)))
    width = draw(arrays(np.float64, n, elements=st.floats(0, 100, allow_nan=False)))
    return u_nom, lo, lo + width, G, h


@settings(max_examples=int(os.environ.get("SAFEFILTER_HYPOTHESIS_EXAMPLES", "400")), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_hypothesis_problems(problem):
    u, status, slack, dual = _solve(problem)
    u_nom, lb, ub, G, h = problem
    assert np.all(np.isfinite(u)) and np.all(u >= lb) and np.all(u <= ub)
    if status == OPTIMAL:
        check_kkt(*problem, u, dual)
        # the projection, certified in exact arithmetic (another solver's answer on these extreme
        # draws depends on its rounding, i.e. on the CPU)
        shift, residual = exact_certificate(*problem, u, dual)
        size = max(1.0, np.abs(u).max(), np.abs(u_nom).max())
        assert shift <= CONTRACT and residual <= 1e-9 * size, (shift, residual)
    else:
        reference, exitflag = daqp_projection(*problem)
        if exitflag != 1:  # daqp may call a tightly feasible problem infeasible
            reference = None
        assert status == RELAXED
        assert slack.max() > 0.0
        # where daqp finds a point within its tolerance, ours violates no more
        if reference is not None:
            assert violation_objective(G, h, reference) >= violation_objective(G, h, u) - 1e-12


# ------------------------------------------------------------------ degenerate cases


def _box(n, lo=-1.0, hi=1.0):
    return np.full(n, lo), np.full(n, hi)


def test_feasible_nominal_is_returned_unchanged():
    lb, ub = _box(3)
    G = np.array([[1.0, 1.0, 1.0]])
    u_nom = np.array([0.1, -0.2, 0.3])
    u, status, slack = project(u_nom, lb, ub, G, np.array([1.0]))
    assert status == OPTIMAL and np.array_equal(u, u_nom) and slack[0] == 0.0


def test_duplicate_and_parallel_rows():
    lb, ub = _box(2, -10, 10)
    row = np.array([1.0, 2.0])
    G = np.vstack([row, row, 3.0 * row, 0.5 * row])
    h = np.array([1.0, 1.0, 3.0, 0.4])  # the last one is the tightest: row.u <= 0.8
    u_nom = np.array([3.0, 3.0])
    u, status, slack = project(u_nom, lb, ub, G, h)
    expected = u_nom - (row @ u_nom - 0.8) / (row @ row) * row
    assert status == OPTIMAL
    np.testing.assert_allclose(u, expected, atol=1e-14)
    np.testing.assert_allclose(u, quadprog_projection(u_nom, lb, ub, G, h), atol=1e-12)


def test_zero_rows():
    lb, ub = _box(2)
    u_nom = np.array([2.0, 0.0])
    G = np.array([[0.0, 0.0], [1.0, 0.0]])
    # 0 <= 1 always holds: ignored
    u, status, slack = project(u_nom, lb, ub, G, np.array([1.0, 0.5]))
    assert status == OPTIMAL and np.allclose(u, [0.5, 0.0]) and np.all(slack == 0)
    # 0 <= -2 never holds: RELAXED, slack 2, the rest solved as usual
    u, status, slack = project(u_nom, lb, ub, G, np.array([-2.0, 0.5]))
    assert status == RELAXED
    np.testing.assert_allclose(u, [0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(slack, [2.0, 0.0])
    # one input, same
    u, status, slack = project(np.array([2.0]), [-1.0], [1.0], np.array([[0.0], [1.0]]), np.array([-2.0, 0.5]))
    assert status == RELAXED and u[0] == 0.5 and slack[0] == 2.0


def test_pair_of_rows_pinning_a_point():
    lb, ub = _box(2, -5, 5)
    G = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
    h = np.array([1.0, -1.0, 0.0, 0.0])  # x + y = 1, x - y = 0
    u, status, slack = project(np.array([3.0, -2.0]), lb, ub, G, h)
    assert status == OPTIMAL
    np.testing.assert_allclose(u, [0.5, 0.5], atol=1e-15)
    # in one dimension: a <= u <= a
    u, status, _ = project(np.array([3.0]), [-5.0], [5.0], np.array([[2.0], [-2.0]]), np.array([1.4, -1.4]))
    assert status == OPTIMAL and u[0] == pytest.approx(0.7, abs=1e-15)


@pytest.mark.parametrize("side", ["lower", "upper", "both"])
def test_infinite_bounds(side):
    n = 3
    lb, ub = _box(n)
    if side in ("lower", "both"):
        lb[:] = -np.inf
    if side in ("upper", "both"):
        ub[:] = np.inf
    G = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    h = np.array([-3.0, -4.0])  # u0 <= -3, u1 >= 4: outside the finite box
    u_nom = np.array([5.0, -5.0, 7.0])
    u, status, slack = project(u_nom, lb, ub, G, h)
    try:
        reference = quadprog_projection(u_nom, lb, ub, G, h)
    except ValueError:
        reference = None
    if side == "both":
        assert status == OPTIMAL
        np.testing.assert_allclose(u, [-3.0, 4.0, 7.0], atol=1e-15)
    else:
        # one finite side always blocks one of the two rows
        assert status == RELAXED and reference is None
        assert np.all(np.isfinite(u))


@pytest.mark.parametrize("scale", [1e-8, 1e-4, 1.0, 1e4, 1e8])
def test_scales(scale):
    rng = np.random.default_rng(7)
    for _ in range(200):
        n, m = 4, 6
        u_nom, lb, ub, G, h = random_problem(rng, n, m)
        lb, ub = np.nan_to_num(lb, neginf=-3.0), np.nan_to_num(ub, posinf=3.0)
        # scale the rows and the whole geometry independently
        problem = (u_nom * scale, lb * scale, ub * scale, G / scale, h)
        u, status, slack, dual = _solve(problem)
        base_u, base_status, _, _ = _solve((u_nom, lb, ub, G, h))
        assert status == base_status
        np.testing.assert_allclose(u / scale, base_u, rtol=1e-9, atol=1e-9)
        if status == OPTIMAL:
            check_kkt(*problem, u, dual)
            # quadprog itself is not scale-robust: compare with its answer to the unscaled problem
            reference = quadprog_projection(u_nom, lb, ub, G, h) * scale
            np.testing.assert_allclose(u, reference, rtol=0, atol=1e-9 * np.abs(reference).max())


def test_exact_row_satisfaction_at_the_boundary():
    """A safety filter may not overshoot its row by a solver tolerance."""
    rng = np.random.default_rng(3)
    worst = 0.0
    on_boundary = 0
    for _ in range(2000):
        n = int(rng.integers(2, 8))
        G = rng.normal(size=(3, n))
        h = rng.normal(size=3)
        u_nom = rng.normal(size=n) * 10
        lb, ub = _box(n, -100, 100)
        u, status, _ = project(u_nom, lb, ub, G, h)
        if status == OPTIMAL and np.any(G @ u_nom > h):
            # a row was violated by u_nom, so the answer sits on the boundary
            on_boundary += 1
            worst = max(worst, np.max((G @ u - h) / row_scale(G, h, u)))
    assert on_boundary >= 1500  # the loop must have something to check (1733 of the 2000)
    assert worst <= 1e-12 * 1e-2  # a few ulps, two orders below the contract


# ------------------------------------------------------------------ degenerate feasible sets (issue 8)


@pytest.mark.parametrize("family", DEGENERATE_FAMILIES)
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_degenerate_feasible_sets_are_optimal(family, n):
    """Sets around a known feasible point x0, thinner than rounding or pinned to x0, at
    scales 1e-4 .. 1e4 with rows scaled by 1e-8 .. 1e8: always OPTIMAL, KKT to 1e-12,
    the independent solver's answer, and the same answer when the rows are rescaled."""
    rng = np.random.default_rng(zlib.crc32(f"{family}-{n}".encode()))
    for scale in (1e-4, 1e-2, 1.0, 1e2, 1e4):
        for _ in range(40):
            problem, x0, pinned = degenerate_problem(rng, n, family, scale)
            u_nom, lb, ub, G, h = problem
            u, status, slack, dual = _solve(problem)
            assert status == OPTIMAL, (family, scale, problem)
            assert np.all(slack == 0.0)
            check_kkt(*problem, u, dual, tol_kkt=1e-12, tol_feas=1e-12)
            size = max(1.0, np.abs(x0).max(), np.abs(u).max())
            if pinned:
                np.testing.assert_allclose(u, x0, rtol=0, atol=1e-9 * size)
            # the projection, certified exactly (the same on every CPU): rows within the contract,
            # and u the exact projection of a point within 1e-11 of u_nom onto the set with rows moved by that
            shift, residual = exact_certificate(*problem, u, dual)
            assert shift <= CONTRACT, (family, scale, shift)
            assert residual <= 1e-11 * size, (family, scale, residual)
            # rescaling a row (by a power of two: exact) or all rows (not exact) keeps the answer
            factor = 2.0 ** rng.integers(-30, 31, size=G.shape[0])
            u2, status2, _, _ = _solve((u_nom, lb, ub, G * factor[:, None], h * factor))
            assert status2 == OPTIMAL
            np.testing.assert_allclose(u2, u, rtol=0, atol=1e-9 * size)


def test_one_input_rows_tight_from_both_sides():
    """The issue's 3% case: one input, several rows tight at x0 from both sides; x0 is
    a common point of rows and box, so the answer is x0 and OPTIMAL (it was RELAXED)."""
    rng = np.random.default_rng(8)
    relaxed = 0
    for _ in range(2000):
        x0 = rng.normal() * 10.0 ** rng.integers(-4, 5)
        g = rng.normal(size=int(rng.integers(2, 6)))
        g[0], g[1] = abs(g[0]), -abs(g[1])  # both signs
        h = g * x0
        u, status, slack = project(np.array([x0 + rng.normal() * 3.0]), [x0 - 5.0], [x0 + 5.0], g[:, None], h)
        relaxed += status != OPTIMAL
        assert np.all(slack == 0.0) or status != OPTIMAL
        assert abs(u[0] - x0) <= 1e-15 * max(1.0, abs(x0)) * 4
    assert relaxed == 0


# ------------------------------------------------------------------ infeasible sets


def test_relaxed_answer_is_the_least_violation(subtests=None):
    rng = np.random.default_rng(11)
    checked = 0
    while checked < 60:
        n = int(rng.choice([2, 3, 6]))
        m = int(rng.choice([4, 8]))
        problem = random_problem(rng, n, m)
        u, status, slack, _ = _solve(problem)
        if status != RELAXED:
            continue
        u_nom, lb, ub, G, h = problem
        reference = least_violation_reference(u_nom, lb, ub, G, h, rng)
        ours = violation_objective(G, h, u)
        assert ours <= reference * (1 + 1e-7) + 1e-12, f"violation {ours} > reference {reference}"
        assert ours >= reference * (1 - 1e-6) - 1e-9  # the reference is not worse than a local answer
        checked += 1


def test_relaxed_one_input_exact():
    """One input: the minimiser of sum (g_i u - h_i)_+^2 on [lb, ub], by a fine grid and a scalar minimiser."""
    from scipy.optimize import minimize_scalar

    rng = np.random.default_rng(5)
    done = 0
    while done < 200:
        m = int(rng.integers(2, 9))
        g = rng.normal(size=m)
        h = rng.normal(size=m)
        lb, ub = sorted(rng.normal(size=2) * 2)
        slack = np.empty(m)
        u, status = project_interval(0.3, lb, ub, g, h, slack)
        if status != RELAXED:
            continue
        f = lambda x: float(np.sum(np.maximum(g * x - h, 0.0) ** 2))  # noqa: E731
        grid = np.linspace(lb, ub, 20001)
        x_grid = grid[np.argmin([f(x) for x in grid])]
        res = minimize_scalar(f, bounds=(max(lb, x_grid - 1e-3 * (ub - lb)), min(ub, x_grid + 1e-3 * (ub - lb))),
                              method="bounded", options=dict(xatol=1e-13))
        assert f(u) <= f(res.x) + 1e-13
        assert abs(u - res.x) <= 1e-6 * max(1.0, abs(u))
        np.testing.assert_allclose(slack, np.maximum(g * u - h, 0.0), atol=1e-15)
        done += 1


def test_relaxed_rows_that_can_hold_do_hold():
    """Issue 12, defect 3: u0 <= -3 can hold, u1 >= 4 cannot (ub = 1). The least violation
    is (0, 3) exactly; stage 1's weight used to leave slack[0] at 3e-10 .. 8e-10."""
    G = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    h = np.array([-3.0, -4.0])
    for u_nom in ([5.0, -5.0, 7.0], [0.0, 0.0, 0.0], [100.0, -3.0, 0.0], [-2.0, 0.5, 3.0], [1e4, 1e4, -1e4]):
        u, status, slack = project(np.array(u_nom), np.full(3, -np.inf), np.ones(3), G, h)
        assert status == RELAXED
        assert slack[0] <= 1e-12 * row_scale(G, h, u)[0], slack
        assert slack[1] == 3.0 and u[1] == 1.0
        # then the closest such point: u0 = min(u_nom0, -3), u2 = min(u_nom2, 1)
        np.testing.assert_allclose(u[[0, 2]], [min(u_nom[0], -3.0), min(u_nom[2], 1.0)], rtol=1e-15)


def test_relaxed_satisfiable_block_holds_exactly():
    """Random instances of the same structure: coordinates split in two blocks, rows on the
    first block that contradict the box, rows on the second that hold somewhere (some tight,
    scaled by 1e-4 .. 1e4 next to each other: see kernels._PROXIMAL_PASSES). The second
    block's rows must hold within the
    contract, the first block's violation must be the exact least one."""
    rng = np.random.default_rng(12)
    for _ in range(300):
        n1, n2 = int(rng.integers(1, 3)), int(rng.integers(1, 4))
        n = n1 + n2
        lb, ub = -np.ones(n), np.ones(n)
        lb[n1:] = -np.inf
        # block 1: e_j . u >= 1 + a_j (a_j > 0): least violation a_j at u_j = 1
        excess = rng.uniform(0.01, 2.0, n1)
        G1 = np.hstack([-np.eye(n1), np.zeros((n1, n2))])
        h1 = -(1.0 + excess)
        # block 2: rows through x0 (half of them tight), wildly scaled
        x0 = rng.normal(size=n2) * 3.0
        B = rng.normal(size=(int(rng.integers(1, 5)), n2))
        B *= 10.0 ** rng.integers(-4, 5, size=(B.shape[0], 1))
        h2 = B @ x0 + np.where(rng.random(B.shape[0]) < 0.5, 0.0, np.abs(B).sum(axis=1))
        G2 = np.hstack([np.zeros((B.shape[0], n1)), B])
        ub[n1:] = np.maximum(x0 + 1.0, 1.0)
        G, h = np.vstack([G1, G2]), np.concatenate([h1, h2])
        u_nom = rng.normal(size=n) * 5.0
        u, status, slack, _ = _solve((u_nom, lb, ub, G, h))
        assert status == RELAXED
        np.testing.assert_array_equal(u[:n1], 1.0)
        np.testing.assert_array_equal(slack[:n1], -1.0 - h1)  # (G u - h) at u_j = 1, exactly
        assert np.all(slack[n1:] <= 1e-12 * row_scale(G2, h2, u)), slack[n1:]


def test_verified_rejects_a_violated_row():
    """_verified is the last line of defence of the active-set solve: an ill-conditioned
    active set may end on a point that misses a row, and the solve must then not say
    OPTIMAL. No natural instance reaches it in the suite (it is defensive), so it is
    forced here: a point off a unit row by 1e-9 is rejected, one on it accepted."""
    A = np.zeros((2, 3))
    A[0, :2] = [0.6, 0.8]
    A[1, 2] = 1.0
    b = np.array([1.0, 0.5])
    norm = np.ones(2)
    on_row = np.array([0.6, 0.8, 0.0])
    assert dual_active_set._verified(A, b, norm, 2, 2, on_row) == dual_active_set._GI_OK
    off_row = on_row * (1.0 + 1e-9)
    assert dual_active_set._verified(A, b, norm, 2, 2, off_row) == dual_active_set._GI_INFEASIBLE
    # the active row too: the third coordinate breaks row 1
    assert dual_active_set._verified(A, b, norm, 2, 3, np.array([0.0, 0.0, 0.5 + 1e-9])) == dual_active_set._GI_INFEASIBLE


def test_paper_numbers_one_input():
    """The cruise row on the paper's numbers at steady state: (k/tau) u <= v_f/tau with k u_min > v_f."""
    tau, k, v_f, u_min, u_max = 0.3, 1.2, 0.1, 0.1, 0.4
    slack = np.empty(1)
    u, status = project_interval(0.4, u_min, u_max, np.array([k / tau]), np.array([v_f / tau]), slack)
    assert status == RELAXED and u == u_min
    assert slack[0] == pytest.approx((k * u_min - v_f) / tau, rel=1e-15)


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "field,value",
    [
        ("u_nom", np.nan),
        ("u_nom", np.inf),
        ("G", np.nan),
        ("G", -np.inf),
        ("h", np.nan),
        ("h", -np.inf),
        ("lb", np.nan),
        ("ub", np.nan),
        ("lb", np.inf),
        ("ub", -np.inf),
    ],
)
@pytest.mark.parametrize("n", [1, 3])
def test_invalid_values_give_a_finite_fallback(field, value, n):
    lb, ub = np.full(n, 0.1), np.full(n, 0.4)
    args = dict(u_nom=np.full(n, 0.3), lb=lb.copy(), ub=ub.copy(), G=np.ones((2, n)), h=np.ones(2))
    args[field] = args[field].copy()
    args[field].flat[0] = value
    u, status, slack = project(**args)
    assert status == INVALID_INPUT
    assert np.all(np.isfinite(u)) and np.all(slack == 0.0)
    # inside the box where the box is finite: the admissible point nearest zero
    lo = np.where(np.isfinite(args["lb"]), args["lb"], -np.inf)
    hi = np.where(np.isfinite(args["ub"]), args["ub"], np.inf)
    ok = lo <= hi
    assert np.all(u[ok] >= lo[ok]) and np.all(u[ok] <= hi[ok])
    assert np.all(u[1:] == 0.1)


def test_lower_above_upper_is_invalid():
    u, status, slack = project(np.array([0.0, 0.0]), [0.5, -1.0], [0.2, 1.0], np.zeros((0, 2)), np.zeros(0))
    assert status == INVALID_INPUT and np.all(np.isfinite(u)) and u[1] == 0.0
    slack1 = np.empty(1)
    u1, status1 = project_interval(0.0, 0.5, 0.2, np.array([1.0]), np.array([1.0]), slack1)
    assert status1 == INVALID_INPUT and np.isfinite(u1)


def test_positive_infinite_h_disables_the_row():
    u, status, slack = project(np.array([2.0, 2.0]), [-5, -5], [5, 5], np.array([[1.0, 0.0], [0.0, 1.0]]),
                               np.array([np.inf, 1.0]))
    assert status == OPTIMAL and np.array_equal(u, [2.0, 1.0]) and np.array_equal(slack, [0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(u_nom=np.zeros((2, 2))), "u_nom"),
        (dict(u_nom=np.zeros(N_MAX + 1)), "u_nom"),
        (dict(lb=np.zeros(3)), "lb"),
        (dict(ub=np.zeros(1)), "ub"),
        (dict(G=np.zeros((1, 3))), "G"),
        (dict(G=np.zeros((M_MAX + 1, 2)), h=np.zeros(M_MAX + 1)), "G"),
        (dict(h=np.zeros(3)), "h"),
    ],
)
def test_wrong_shapes_raise_value_error_naming_the_argument(kwargs, name):
    args = dict(u_nom=np.zeros(2), lb=-np.ones(2), ub=np.ones(2), G=np.zeros((1, 2)), h=np.zeros(1))
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        project(**args)


def test_projector_answers_another_size_invalid_input():
    """Issue 12, defect 2: without check=True a problem of another size used to be solved
    (n = 3 into a 1-input projector: OPTIMAL with a 1-element u) or read past the arrays."""
    u_nom, lb, ub = np.array([0.5, 0.2, 0.1]), -np.ones(3), np.ones(3)
    G, h = np.ones((1, 3)), np.ones(1)
    u, status, slack = Projector(1, 1).solve(u_nom, lb, ub, G, h)
    assert status == INVALID_INPUT and u.shape == (1,) and u[0] == 0.0 and slack[0] == 0.0
    # more rows than the projector's m, more inputs than N_MAX, short bounds, short h
    assert Projector(3, 1).solve(u_nom, lb, ub, np.ones((2, 3)), np.ones(2))[1] == INVALID_INPUT
    big = np.zeros(N_MAX + 1)
    assert Projector(2, 1).solve(big, big - 1, big + 1, np.ones((1, N_MAX + 1)), h)[1] == INVALID_INPUT
    projector = Projector(3, 1)
    assert projector.solve(u_nom, lb[:2], ub, G, h)[1] == INVALID_INPUT
    assert projector.solve(u_nom, lb, ub, G, np.ones(0))[1] == INVALID_INPUT
    assert projector.solve(u_nom, lb, ub, np.ones((1, 2)), h)[1] == INVALID_INPUT
    # and the same projector still solves its own problem
    u, status, _ = projector.solve(u_nom, lb, ub, G, np.array([0.5]))
    assert status == OPTIMAL and abs(u.sum() - 0.5) < 1e-15


def test_compiled_entry_never_touches_memory_outside_the_arrays():
    """Every array a view of a larger buffer filled with a sentinel: inconsistent sizes
    give INVALID_INPUT, and no sentinel is read into the answer or overwritten."""
    sentinel = 12345.0

    def view(values, room=8):
        buffer = np.full(len(values) + room, sentinel)
        buffer[:len(values)] = values
        return buffer, buffer[:len(values)]

    n, m = 3, 2
    good = dict(u_nom=[0.5, 0.2, 0.1], lb=[-1.0] * 3, ub=[1.0] * 3, h=[1.0, 1.0], u=[0.0] * 3, slack=[0.0] * 2,
                dual=[0.0] * 5)
    for short in good:
        values = {k: list(v) for k, v in good.items()}
        values[short] = values[short][:-1]
        buffers = {k: view(v) for k, v in values.items()}
        G_buffer = np.full((m + 4, n), sentinel)
        G_buffer[:m] = 1.0
        fwork, iwork = workspace()
        args = {k: b[1] for k, b in buffers.items()}
        status = project_into(args["u_nom"], args["lb"], args["ub"], G_buffer[:m], args["h"], args["u"], args["slack"],
                              args["dual"], fwork, iwork)
        assert status == INVALID_INPUT, short
        for k, (buffer, inner) in buffers.items():
            assert np.all(buffer[len(inner):] == sentinel), (short, k)
        assert np.all(np.abs(args["u"]) <= 1.0) and np.all(args["slack"] == 0.0) and np.all(args["dual"] == 0.0)
        assert np.all(G_buffer[m:] == sentinel)
    # short work arrays
    fwork, iwork = workspace()
    u = np.zeros(3)
    args = (np.zeros(3), -np.ones(3), np.ones(3), np.ones((2, 3)), np.ones(2), u, np.zeros(2), np.zeros(5))
    assert project_into(*args, fwork[:FWORK_SIZE - 1], iwork) == INVALID_INPUT
    assert project_into(*args, fwork, iwork[:IWORK_SIZE - 1]) == INVALID_INPUT
    assert project_into(*args, fwork, iwork) == OPTIMAL


def test_projector_rejects_sizes():
    with pytest.raises(ValueError, match="n must"):
        Projector(0, 1)
    with pytest.raises(ValueError, match="m must"):
        Projector(2, M_MAX + 1)


# ------------------------------------------------------------------ hot path


@numba.njit
def _allocate_one():
    return np.empty(3)


@numba.njit
def _solve_repeatedly(times, u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    status = 0
    for _ in range(times):
        status = project_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork)
    return status


def test_no_allocation_per_call():
    """numba's runtime counts every array it allocates: the kernel makes none.

    Counted inside a compiled loop (passing arrays in from Python counts
    their wrappers): 1 call and 200 calls must allocate the same.
    """
    from numba.core.runtime import _nrt_python as _nrt
    from numba.core.runtime import rtsys

    rng = np.random.default_rng(0)
    cases = [random_problem(rng, n, m) for n, m in [(1, 4), (2, 4), (6, 8), (16, 64)] for _ in range(5)]
    _nrt.memsys_enable_stats()
    try:
        for u_nom, lb, ub, G, h in cases:
            n, m = u_nom.shape[0], G.shape[0]
            arrays = (np.empty(n), np.empty(m), np.empty(m + n), *workspace())
            counts = []
            for times in (1, 200):
                before = rtsys.get_allocation_stats().alloc
                _solve_repeatedly(times, u_nom, lb, ub, G, h, *arrays)
                counts.append(rtsys.get_allocation_stats().alloc - before)
            assert counts[0] == counts[1], f"n={n}, m={m}: {counts[1] - counts[0]} allocations in 199 calls"
        # the counter itself works: a compiled np.empty is counted
        before = rtsys.get_allocation_stats().alloc
        _allocate_one()
        assert rtsys.get_allocation_stats().alloc > before
    finally:
        _nrt.memsys_disable_stats()


def test_ensure_writable_cache_picks_the_first_writable_place(tmp_path, monkeypatch):
    """The read-only-install logic itself, without needing a second user: a "package folder"
    under a regular file can never be created (not even by root)."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    read_only_package = blocker / "safefilter" / "core"
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    chosen = _numba_cache.ensure_writable_cache(read_only_package)
    assert chosen == str(tmp_path / "xdg" / "safefilter" / "numba") == numba.config.CACHE_DIR
    # no usable XDG folder: the home folder's cache
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "xdg"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert _numba_cache.ensure_writable_cache(read_only_package) == str(tmp_path / "home" / ".cache" / "safefilter"
                                                                        / "numba")
    # neither: the per-user temporary folder
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("HOME", str(blocker / "home"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    chosen = _numba_cache.ensure_writable_cache(read_only_package)
    assert chosen is not None and Path(chosen).parent == tmp_path / "tmp" and Path(chosen).is_dir()
    # a writable package folder, or the user's own choice: numba's default is left alone
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    assert _numba_cache.ensure_writable_cache(tmp_path / "pkg") is None and numba.config.CACHE_DIR == ""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert _numba_cache.ensure_writable_cache(read_only_package) is None and numba.config.CACHE_DIR == ""


@pytest.fixture
def world_readable_dir():
    # pytest's tmp_path lives under a 0700 folder that another user cannot enter
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="safefilter-readonly-"))
    os.chmod(folder, 0o755)
    yield folder
    for path, dirs, files in os.walk(folder):
        os.chmod(path, 0o755)
    shutil.rmtree(folder, ignore_errors=True)


def test_read_only_install_still_imports_and_runs(world_readable_dir):
    """The package folder read-only and no writable home: numba's cache must go elsewhere."""
    tmp_path = world_readable_dir
    source = Path(__file__).resolve().parents[2] / "safefilter"
    target = tmp_path / "site" / "safefilter"
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    script = textwrap.dedent(
        """
        import numpy as np, numba, safefilter.core as core
        # the one-input projection: a cached kernel that compiles in seconds, not the general one's minute
        u, status = core.project_interval(2.0, -1.0, 1.0, np.array([1.0]), np.array([0.5]), np.zeros(1))
        assert status == core.OPTIMAL and u == 0.5, (u, status)
        print("CACHE", numba.config.CACHE_DIR)
        """
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CACHE_DIR", "XDG_CACHE_HOME"))}
    env["PYTHONPATH"] = str(target.parent)
    env["HOME"] = "/nonexistent"
    env["TMPDIR"] = str(tmp_path / "tmp")
    (tmp_path / "tmp").mkdir()
    if os.geteuid() == 0:
        # root writes through permission bits: run as 'nobody' instead
        os.chmod(tmp_path / "tmp", 0o777)
        for folder, dirs, files in os.walk(tmp_path / "site"):
            os.chmod(folder, 0o755)
        command = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-c", script]
        probe = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable,
                                "-c", "import numba"], env=env, capture_output=True)
        if probe.returncode != 0:
            pytest.skip(f"user nobody cannot run this interpreter: {probe.stderr.decode()[-200:]}")
    else:
        for folder, dirs, files in os.walk(tmp_path / "site"):
            os.chmod(folder, 0o555)
        command = [sys.executable, "-c", script]
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"CACHE {tmp_path / 'tmp'}" in result.stdout
    assert not (target / "core" / "__pycache__").exists() or not any(
        p.suffix in (".nbi", ".nbc") for p in (target / "core" / "__pycache__").iterdir()
    )
    assert any(p.suffix == ".nbi" for p in (tmp_path / "tmp").rglob("*"))


def _slowly_varying(rng, n, m, steps, drift):
    """A feasible problem whose nominal and row limits drift a little each step
    (a control loop's ticks), as a list of problems."""
    u_nom, lb, ub, G, h = random_problem(rng, n, m)
    direction = rng.standard_normal(n)
    h_direction = rng.uniform(-1.0, 1.0, m)
    return [
        (u_nom + drift * t * direction, lb, ub, G, np.where(np.isfinite(h), h + drift * t * h_direction, h))
        for t in range(steps)
    ]


@pytest.mark.parametrize("n, m", [(2, 4), (3, 6), (6, 8), (16, 64)])
@pytest.mark.parametrize("drift", [1e-4, 1e-2, 0.3])
def test_warm_start_equals_cold_bit_for_bit(n, m, drift):
    """project_warm_into (the previous active set tried first) returns the
    cold solve's answer, status, slack and multipliers exactly, on sequences
    whose active set stays (small drift) or changes (large drift); and the
    warm set is accepted on most ticks of a slow sequence (else the test
    would only compare the cold solve with itself)."""
    rng = np.random.default_rng(1000 * n + m + int(1e4 * drift))
    warm_arrays = (np.empty(n), np.empty(m), np.empty(m + n), *workspace())
    accepted = 0
    eligible = 0  # ticks after one the lean path answered (the others are cold by design)
    for _sequence in range(5):
        for u_nom, lb, ub, G, h in _slowly_varying(rng, n, m, 40, drift):
            cold = (np.empty(n), np.empty(m), np.empty(m + n), *workspace())
            cold_status = project_into(u_nom, lb, ub, G, h, *cold)
            # would the recorded set be accepted as it is?
            iwork = warm_arrays[4]
            record = iwork[kernels._IOFF_WARM:kernels.IWORK_SIZE]
            q = record[0]
            if q >= 0:
                eligible += 1
                w = warm_arrays[3][kernels._OFF_A:kernels._OFF_J].copy()
                act = record[1:1 + n].copy()
                if fast_path._setup(G, h, n, m, w) and fast_path._active_set_point(
                        u_nom, lb, ub, n, m, w, act, q, np.empty(n), np.empty(m + n)):
                    accepted += 1
            warm_status = kernels.project_warm_into(u_nom, lb, ub, G, h, *warm_arrays)
            assert warm_status == cold_status
            for warm_out, cold_out in zip(warm_arrays[:3], cold[:3]):
                assert np.array_equal(warm_out, cold_out)
    assert eligible >= 10
    if drift <= 1e-4:
        assert accepted >= 0.8 * eligible
    elif drift <= 1e-2:
        assert accepted >= 0.5 * eligible


@pytest.mark.parametrize("n, m", [(2, 4), (6, 8), (16, 64)])
def test_lean_path_answers_within_the_stricter_check(n, m):
    """When the lean solve (fast_path) accepts, its answer holds every row to
    64 ulps of its terms (so within the contract), every multiplier is >= 0,
    and it is the careful solver's projection (quadprog to 1e-9)."""
    rng = np.random.default_rng(7 * n + m)
    accepted = 0
    for _ in range(200):
        u_nom, lb, ub, G, h = random_problem(rng, n, m)
        u, dual = np.empty(n), np.empty(m + n)
        w = np.zeros(fast_path.fast_work_size(n, m))
        if not fast_path.fast_project(u_nom, lb, ub, G, h, u, dual, w, np.zeros(n + 1, np.int64),
                                      np.zeros(m + 2 * n, np.int64), np.zeros(N_MAX + 1, np.int64)):
            continue
        accepted += 1
        assert kernels._contract_excess(G, h, u) <= kernels.CONTRACT
        assert np.all(lb <= u) and np.all(u <= ub)
        assert np.all(dual[:m] >= 0.0)
        check_kkt(u_nom, lb, ub, G, h, u, dual)
        reference = quadprog_projection(u_nom, lb, ub, G, h)
        assert np.max(np.abs(u - reference)) <= 1e-9 * (1.0 + np.max(np.abs(reference)))
    assert accepted >= 50  # the rest: infeasible (a quarter, more with 64 rows) or rejected


@pytest.mark.parametrize("warm_start", [False, True])
@pytest.mark.parametrize("n, m", [(1, 3), (2, 4), (6, 8), (16, 64)])
def test_bound_projector_equals_unbound(n, m, warm_start):
    """bind() + solve() gives the same bits as solve(arrays), for feasible,
    infeasible and invalid problems, also after the bound arrays are
    rewritten in place; and the warm projector the same as the cold one."""
    rng = np.random.default_rng(31 * n + m)
    cold = Projector(n, m)
    unbound = Projector(n, m, warm_start=warm_start)
    problem = random_problem(rng, n, m)
    bound = Projector(n, m, warm_start=warm_start).bind(*problem)
    statuses = set()
    for step in range(150):
        u_nom, lb, ub, G, h = random_problem(rng, n, m) if step % 3 == 0 else problem
        u_nom = u_nom + 1e-3 * step * np.ones(n)
        if step % 50 == 7:
            u_nom = u_nom.copy()
            u_nom[0] = np.nan
        bound.u_nom[:], bound.lb[:], bound.ub[:], bound.G[:], bound.h[:] = u_nom, lb, ub, G, h
        u_b, status_b, slack_b = bound.solve()
        u_u, status_u, slack_u = unbound.solve(u_nom, lb, ub, G, h)
        u_c, status_c, slack_c = cold.solve(u_nom, lb, ub, G, h)
        assert status_b == status_u == status_c
        assert np.array_equal(u_b, u_u) and np.array_equal(u_u, u_c)
        assert np.array_equal(slack_b, slack_u) and np.array_equal(slack_u, slack_c)
        assert np.array_equal(bound.dual, unbound.dual) and np.array_equal(unbound.dual, cold.dual)
        statuses.add(int(status_b))
    assert {OPTIMAL, INVALID_INPUT} <= statuses


def test_bind_checks_and_solve_without_bind_raises():
    projector = Projector(2, 1)
    with pytest.raises(ValueError, match="bind"):
        projector.solve()
    with pytest.raises(ValueError, match="G"):
        projector.bind(np.zeros(2), -np.ones(2), np.ones(2), np.ones((1, 3)), np.ones(1))
    with pytest.raises(ValueError, match="n=2, m=2"):
        projector.bind(np.zeros(2), -np.ones(2), np.ones(2), np.ones((2, 2)), np.ones(2))
    projector.bind(np.array([2.0, 0.0]), -np.ones(2), np.ones(2), np.array([[1.0, 1.0]]), np.array([0.5]))
    u, status, _ = projector.solve()
    assert status == OPTIMAL and np.allclose(u, [1.0, -0.5])  # row and the bound u_0 <= 1 active
    with pytest.raises(ValueError, match="bind"):
        projector.solve(lb=np.zeros(2))
