"""The lean paths of the projection core (issue 8, speed) against the code they shortcut.

- one input: ``project_into`` first tries ``kernels._interval_lean`` (interval and
  multipliers in one pass); its answers must be those of the general one-input code
  (``project_interval``, the contract rule, ``_interval_duals``) bit for bit, and it must
  decline (``-1``) exactly the cases it leaves to that code;
- ``n > 1``: ``fast_path._setup`` skips the largest-coefficient pass when the sum of
  squares is in range; its accept / reject decisions must stay those of the rule it
  replaces (``1e-150 < max_j |G_ij| < 1e150``, zero rows off).
"""

from __future__ import annotations

import numpy as np
import pytest

from safefilter.core import OPTIMAL, RELAXED
from safefilter.core import fast_path, kernels
from safefilter.core.kernels import project_into, workspace
from tests.core.core_cases import DEGENERATE_FAMILIES, check_kkt, degenerate_problem, random_problem


def _general_one_input(u_nom, lb, ub, G, h):
    """The one-input branch of ``project_into`` without the lean pass: the code it
    falls back to (and the whole branch before issue 8's speed work)."""
    m = G.shape[0]
    g = np.ascontiguousarray(G[:, 0])
    slack = np.zeros(m)
    dual = np.zeros(m + 1)
    u0, status = kernels.project_interval(u_nom[0], lb[0], ub[0], g, h, slack)
    u = np.array([u0])
    if status == RELAXED and kernels._contract_excess(G, h, u) <= kernels.CONTRACT:
        status = OPTIMAL
        slack[:] = 0.0
    if status == OPTIMAL:
        kernels._interval_duals(u_nom[0], u0, lb[0], ub[0], g, h, m, dual)
    return u, status, slack, dual


def _one_input_problems(rng):
    for m in (0, 1, 2, 4, 8):
        for _ in range(300):
            yield random_problem(rng, 1, m)
    for family in DEGENERATE_FAMILIES:
        for scale in (1e-4, 1.0, 1e4):
            for _ in range(40):
                yield degenerate_problem(rng, 1, family, scale)[0]
    # ties: rows with the same limit h_i / g_i (the multiplier goes to the first)
    for _ in range(200):
        g = rng.choice([-2.0, -1.0, 0.5, 1.0, 4.0], size=int(rng.integers(2, 6)))
        limit = rng.normal()
        yield (np.array([rng.normal() * 3.0]), np.array([-5.0]), np.array([5.0]), g[:, None], g * limit)


def test_one_input_lean_pass_equals_the_general_code_bit_for_bit():
    """On random, degenerate and tied one-input problems ``project_into`` returns the
    general one-input code's status, answer, slack and multipliers exactly; the lean
    pass answers most of them itself (else this would compare the general code with
    itself), and what it answers is the general code's answer too."""
    rng = np.random.default_rng(81)
    lean_answered = 0
    total = 0
    for u_nom, lb, ub, G, h in _one_input_problems(rng):
        m = G.shape[0]
        u_ref, status_ref, slack_ref, dual_ref = _general_one_input(u_nom, lb, ub, G, h)
        u, slack, dual = np.full(1, np.nan), np.full(m, np.nan), np.full(m + 1, np.nan)
        status = project_into(u_nom, lb, ub, G, h, u, slack, dual, *workspace())
        assert status == status_ref
        assert np.array_equal(u, u_ref) and np.array_equal(slack, slack_ref) and np.array_equal(dual, dual_ref)
        if status == OPTIMAL:
            check_kkt(u_nom, lb, ub, G, h, u, dual, tol_kkt=1e-12, tol_feas=1e-12)
        u2, slack2, dual2 = np.full(1, np.nan), np.full(m, np.nan), np.full(m + 1, np.nan)
        lean = kernels._interval_lean(G, h, u_nom, lb, ub, u2, slack2, dual2, m)
        total += 1
        if lean >= 0:
            lean_answered += 1
            assert lean == OPTIMAL == status_ref
            assert np.array_equal(u2, u_ref) and np.array_equal(slack2, slack_ref) and np.array_equal(dual2, dual_ref)
    assert lean_answered >= 0.6 * total


def _float_interval(g, h):
    """The rows' interval in floating point: each limit ``h_i / g_i`` stepped inwards
    until ``g_i * limit <= h_i`` holds as computed."""
    lo, hi = -np.inf, np.inf
    for gi, hi_row in zip(g, h):
        limit = hi_row / gi
        while gi * limit > hi_row:
            limit = np.nextafter(limit, -np.inf if gi > 0 else np.inf)
        if gi > 0:
            hi = min(hi, limit)
        else:
            lo = max(lo, limit)
    return lo, hi


def _pinned_by_rounding():
    """Two rows tight at one point ``x0`` from both sides (``h = g * x0`` rounded)
    whose floating-point interval is empty: the set is ``{x0}`` to rounding."""
    rng = np.random.default_rng(3)
    while True:
        x0 = rng.normal()
        g = np.array([abs(rng.normal()), -abs(rng.normal())])
        h = g * x0
        lo, hi = _float_interval(g, h)
        if lo > hi:
            return g[:, None], h


@pytest.mark.parametrize(
    "case",
    [
        "empty interval",  # rows that no point of the box satisfies together: RELAXED
        "zero row that cannot hold",  # 0 * u <= -1
        "thinner than rounding",  # rows tight at one point from both sides, no float in between
        "nan in h",
        "lower above upper",
    ],
)
def test_one_input_lean_pass_declines_what_the_general_code_decides(case):
    """The lean pass answers only valid problems with a non-empty interval; for the
    rest it returns -1 and the general code decides (status RELAXED / INVALID_INPUT /
    the single point), which ``project_into`` then reports."""
    u_nom, lb, ub = np.array([0.3]), np.array([-1.0]), np.array([1.0])
    if case == "empty interval":
        G, h = np.array([[1.0], [-1.0]]), np.array([-0.5, -0.5])  # u <= -0.5 and u >= 0.5
    elif case == "zero row that cannot hold":
        G, h = np.array([[0.0], [1.0]]), np.array([-1.0, 0.2])
    elif case == "thinner than rounding":
        G, h = _pinned_by_rounding()
    elif case == "nan in h":
        G, h = np.array([[1.0]]), np.array([np.nan])
    else:
        lb = np.array([2.0])
        G, h = np.array([[1.0]]), np.array([1.0])
    m = G.shape[0]
    assert kernels._interval_lean(G, h, u_nom, lb, ub, np.empty(1), np.empty(m), np.empty(m + 1), m) == -1
    u, slack, dual = np.empty(1), np.empty(m), np.empty(m + 1)
    status = project_into(u_nom, lb, ub, G, h, u, slack, dual, *workspace())
    u_ref, status_ref, slack_ref, dual_ref = _general_one_input(u_nom, lb, ub, G, h)
    if case in ("nan in h", "lower above upper"):
        assert status == kernels.INVALID_INPUT
    else:
        assert status == status_ref
        assert np.array_equal(u, u_ref) and np.array_equal(slack, slack_ref) and np.array_equal(dual, dual_ref)
    expected = {"empty interval": RELAXED, "zero row that cannot hold": RELAXED, "thinner than rounding": OPTIMAL}
    if case in expected:
        assert status == expected[case]


@pytest.mark.parametrize("n", [2, 3, 16])
def test_setup_decides_by_the_largest_coefficient(n):
    """``_setup`` hands a problem to the careful solver exactly when a row's largest
    coefficient is outside (1e-150, 1e150) (its squares could under- or overflow) and
    the row is not a zero row (all coefficients <= 1e-290, or h = +inf: off, unless it
    cannot hold); rows in range are normalised to unit norm."""
    rng = np.random.default_rng(n)
    for exponent in (-300, -291, -289, -200, -152, -150, -149, -100, 0, 100, 149, 150, 151, 200, 300):
        for spread in (0.0, 3.0):  # equal coefficients, or the others up to 1e3 smaller
            row = rng.uniform(0.5, 1.0, n) * 10.0 ** (-rng.uniform(0.0, spread, n)) * 10.0**exponent
            row *= rng.choice([-1.0, 1.0], n)
            for h_row in (1.0, -1.0, np.inf):
                G = np.vstack([rng.normal(size=n), row])
                h = np.array([2.0, h_row])
                w = np.zeros(fast_path.fast_work_size(n, 2))
                accepted = fast_path._setup(G, h, n, 2, w)
                largest = np.abs(row).max()
                zero_row = h_row == np.inf or largest <= 1e-290
                if zero_row:
                    assert accepted == (h_row >= 0.0), (exponent, spread, h_row)
                    if accepted:
                        assert w[2 * n + 1] == np.inf  # b: off
                else:
                    assert accepted == (1e-150 < largest < 1e150), (exponent, spread, h_row)
                    if accepted:
                        A = w[:2 * n].reshape(2, n)
                        np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0, rtol=4e-16 * n)
                        np.testing.assert_allclose(w[2 * n:2 * n + 2] * np.linalg.norm(G, axis=1), h, rtol=4e-16 * n)
