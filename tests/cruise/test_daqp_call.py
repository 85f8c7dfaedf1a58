"""The horizon QP's cold solve through daqp's C library (safefilter/cruise/prediction/daqp_call.py).

The structs are written by hand from daqp's headers, so the answers are checked on their own terms
(the KKT conditions of the projection) and against daqp's Python interface on the same problems: a
field at the wrong offset gives a wrong point, a wrong multiplier or a wrong exit flag.
"""

import math

import daqp
import numpy as np
import pytest

from safefilter import PAPER
from safefilter._numba import kernel
from safefilter.cruise.prediction import INVALID_INPUT, OPTIMAL, RELAXED, HorizonPlanner, daqp_call, solver
from safefilter.cruise.prediction import work as work_layout


@kernel
def _project(w_nom, G, h, w, lam, buffer):
    return daqp_call.project(w_nom, G, h, w, lam, buffer)


def _problems(count, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(1, work_layout.INPUTS_MAX + 1))
        m = int(rng.integers(1, work_layout.ROWS_MAX + 1))
        G = rng.normal(size=(m, n))
        G[rng.random(m) < 0.2] *= 1e3  # rows of very different scales, as the horizon's are
        yield rng.normal(size=n) * 2.0, G, rng.normal(size=m) + 0.3


def _solve(w_nom, G, h):
    n, m = w_nom.size, h.size
    w, lam = np.full(n, np.nan), np.full(m + n, np.nan)
    found = _project(w_nom, G, h, w, lam, np.zeros(daqp_call.buffer_size(m)))
    return found, w, lam[:m]


def test_the_projection_meets_its_kkt_conditions_and_agrees_with_daqps_python_interface():
    optimal = empty = 0
    for w_nom, G, h in _problems(300):
        found, w, lam = _solve(w_nom, G, h)
        x, _fval, flag, info = daqp.solve(np.eye(w_nom.size), -w_nom, G, h, np.full(h.size, -1e30))
        assert found == (flag > 0)
        if not found:
            empty += 1
            continue
        optimal += 1
        scale = np.abs(G).max(axis=1) * max(1.0, np.abs(w).max())
        assert np.all(G @ w - h <= 1e-9 * scale + 1e-9)  # feasible
        assert np.all(lam >= 0.0)  # every row an upper bound: multipliers not negative
        assert np.all(np.abs(lam * (G @ w - h)) <= 1e-8 * (1.0 + lam) * scale)  # complementary
        np.testing.assert_allclose(w - w_nom + G.T @ lam, 0.0, atol=1e-8 * (1.0 + np.abs(G.T @ lam).max()))
        np.testing.assert_allclose(w, x, rtol=0, atol=1e-9 * (1.0 + np.abs(x).max()))
        np.testing.assert_allclose(lam, info["lam"], rtol=1e-8, atol=1e-9)
    assert optimal > 100 and empty > 10  # both outcomes were seen


def test_an_empty_set_is_reported_not_solved():
    found, _w, _lam = _solve(np.zeros(2), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]))
    assert not found


def test_a_non_finite_horizon_problem_is_invalid_input_not_a_call_into_daqp():
    """``_cold_solve`` checks what it hands to daqp: a NaN row or bound is INVALID_INPUT, an
    empty set RELAXED, and the multipliers it leaves are zero either way."""
    planner = HorizonPlanner(PAPER.params.replace(u_min=0.0, nominal="predictive"))
    u0, status = planner.solve(0.3, 0.0, 0.5, 3.0, 0.1, 0.0)
    assert status == OPTIMAL and math.isfinite(u0)
    pw = planner.work
    n, m = 3, 4
    Gw = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    w_nom, w, dual = np.ones(n), np.zeros(n), np.ones(m + n)
    for name, hv in (("NaN bound", np.array([1.0, 1.0, math.nan, 1.0])),
                     ("-inf bound", np.array([1.0, -math.inf, 1.0, 1.0]))):
        dual[:] = 1.0
        assert solver._cold_solve(pw, n, m, Gw, hv, w_nom, w, dual) == INVALID_INPUT, name
        assert not dual.any(), name
    bad = Gw.copy()
    bad[1, 2] = math.inf
    assert solver._cold_solve(pw, n, m, bad, np.ones(m), w_nom, w, dual) == INVALID_INPUT
    # w_i <= 1 and w_1 + w_2 + w_3 >= 4: no point
    dual[:] = 1.0
    assert solver._cold_solve(pw, n, m, np.vstack([Gw[:3], -Gw[3]]), np.array([1.0, 1.0, 1.0, -4.0]), w_nom, w,
                              dual) == RELAXED
    assert not dual.any()
    assert solver._cold_solve(pw, n, m, Gw, np.ones(m), w_nom, w, dual) == OPTIMAL
    np.testing.assert_allclose(w, np.full(n, 1.0 / 3.0))  # the projection of (1,1,1) onto sum <= 1
    np.testing.assert_allclose(dual[:m], [0.0, 0.0, 0.0, 2.0 / 3.0])


@pytest.mark.parametrize("seed", [1, 2])
def test_the_planner_never_sends_a_plan_outside_its_rows(seed):
    """Closed loop over random states: every ``OPTIMAL`` plan meets the horizon's rows and ``U``
    (the cold solves are daqp's, the warm ones the remembered active set's)."""
    params = PAPER.params.replace(u_min=0.0, nominal="predictive")
    planner = HorizonPlanner(params, params.horizon, params.block)
    rng = np.random.default_rng(seed)
    solved = 0
    for _ in range(200):
        state = (rng.uniform(0, 10), 0.0, rng.uniform(0, 0.6), rng.uniform(0.3, 6.0), rng.uniform(0, 0.4), 0.0)
        u0, status = planner.solve(*state)
        if status != OPTIMAL:
            continue
        solved += 1
        H, f, G, h, _ = planner.build(*state)
        planner.solve(*state)
        plan = planner.plan
        assert np.all(G @ plan - h <= 1e-7 * (1.0 + np.abs(h)))
        assert params.u_min <= u0 <= params.u_max
    assert solved > 100
