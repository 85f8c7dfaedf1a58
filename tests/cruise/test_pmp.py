"""The closed-form PMP law against an independent BVP solution and the paper's formula."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_bvp

from safefilter import PAPER, CruiseParams
from safefilter.cruise.pmp import a_star, pmp_B, u_constrained, u_receding, u_unconstrained, v_star


def naive(s, v0, p):
    """The paper's formulas, literally (cosh/sinh)."""
    om = math.sqrt(p.q / p.r)
    w0 = v0 - p.v_ref
    cT, sT = math.cosh(om * p.T), math.sinh(om * p.T)
    B = -w0 * (p.h / p.r * cT + om * sT) / (om * cT + p.h / p.r * sT)
    w = w0 * math.cosh(om * s) + B * math.sinh(om * s)
    a = om * (w0 * math.sinh(om * s) + B * math.cosh(om * s))
    # rounding scale of the naive sums (their terms can cancel)
    scale_w = abs(w0) * math.cosh(om * s) + abs(B) * math.sinh(om * s)
    scale_a = om * (abs(w0) * math.sinh(om * s) + abs(B) * math.cosh(om * s))
    return B, p.v_ref + w, a, scale_w, scale_a


def bvp(v0, p, s):
    """Independent numerical solution: w'' = omega^2 w, w(0) = w0, r*a(T) + h*w(T) = 0."""
    om2 = p.q / p.r
    w0 = v0 - p.v_ref
    mesh = np.linspace(0.0, p.T, 400)
    guess = np.zeros((2, mesh.size))
    guess[0] = w0 * (1.0 - mesh / p.T)
    sol = solve_bvp(
        lambda t, y: np.vstack([y[1], om2 * y[0]]),
        lambda ya, yb: np.array([ya[0] - w0, p.r * yb[1] + p.h * yb[0]]),
        mesh,
        guess,
        tol=1e-10,
        max_nodes=200000,
    )
    assert sol.success, sol.message
    y = sol.sol(s)
    return p.v_ref + y[0], y[1]


@pytest.mark.parametrize(
    "fields, v0",
    [
        ({}, 0.5),  # the paper: omega*T = 21.2
        ({"T": 3.0}, 0.5),
        ({"q": 2.0, "r": 1.0, "h": 0.0, "T": 5.0}, 0.9),  # no terminal cost
        ({"q": 0.1, "r": 1.0, "h": 10.0, "T": 8.0}, 0.0),  # heavy terminal cost
        ({"q": 0.0, "r": 0.5, "h": 1.0, "T": 15.0}, 0.2),  # omega = 0: the linear limit
    ],
)
def test_matches_bvp_solution(fields, v0):
    p = PAPER.params.replace(**fields)
    s = np.linspace(0.0, p.T, 61)
    v_ref_sol, a_ref_sol = bvp(v0, p, s)
    np.testing.assert_allclose(v_star(s, v0, p), v_ref_sol, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a_star(s, v0, p), a_ref_sol, rtol=0, atol=1e-6)


@pytest.mark.parametrize("T", [0.5, 3.0, 15.0])
def test_paper_B_satisfies_transversality(T):
    p = PAPER.params.replace(T=T)
    v0 = 0.5
    B, vT, aT, sw, sa = naive(T, v0, p)
    # lambda2(T) = 2h(v(T) - v_ref) with lambda2 = -2 r a
    assert abs(p.r * aT + p.h * (vT - p.v_ref)) <= 1e-12 * (p.r * sa + p.h * sw)
    assert pmp_B(v0, p) == pytest.approx(B, rel=1e-12)
    # and the stable evaluation satisfies it too, and the initial condition exactly
    assert abs(p.r * a_star(T, v0, p) + p.h * (v_star(T, v0, p) - p.v_ref)) <= 1e-14
    assert v_star(0.0, v0, p) == pytest.approx(v0, rel=1e-15)


@pytest.mark.parametrize("omega_T", [1e-6, 1.0, 50.0, 700.0, 1e3, 1e4, 1e6])
def test_finite_for_large_omega_T(omega_T):
    T = 10.0
    omega = omega_T / T
    p = CruiseParams(q=omega**2 * 0.5, r=0.5, h=1.0, T=T)
    s = np.array([0.0, 1e-9, 0.5 * T, T - 1e-3, T, 2 * T])
    v = v_star(s, 0.5, p)
    a = a_star(s, 0.5, p)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(a))
    w0 = 0.5 - p.v_ref
    assert v[0] == pytest.approx(0.5, rel=1e-15)
    # terminal condition r*a(T) + h*w(T) = 0 at any stiffness
    assert abs(p.r * a[4] + p.h * (v[4] - p.v_ref)) <= 1e-12 * abs(w0) * max(1.0, p.r * omega)
    assert v[5] == v[4] and a[5] == a[4]  # past T: hold
    if omega_T >= 50:
        # boundary layers at both ends; in between the plan sits on v_ref
        assert abs(v[2] - p.v_ref) <= abs(w0) * math.exp(-omega_T / 2) * 2 + 1e-300


@settings(max_examples=200, deadline=None)
@given(
    q=st.floats(1e-4, 1e4),
    r=st.floats(1e-3, 1e2),
    h=st.floats(0.0, 1e3),
    T=st.floats(0.01, 50.0),
    frac=st.floats(0.0, 1.0),
    v0=st.floats(-2.0, 2.0),
)
def test_agrees_with_naive_formula(q, r, h, T, frac, v0):
    p = CruiseParams(q=q, r=r, h=h, T=T)
    s = frac * T
    try:
        B, v_n, a_n, sw, sa = naive(s, v0, p)
    except OverflowError:
        return  # the naive formula is not finite here
    if not all(math.isfinite(x) for x in (B, v_n, a_n, sw, sa)):
        return
    v = v_star(s, v0, p)
    a = a_star(s, v0, p)
    # 1e-12 relative to the size of the naive formula's own terms
    assert abs((v - p.v_ref) - (v_n - p.v_ref)) <= 1e-12 * sw + 1e-300
    assert abs(a - a_n) <= 1e-12 * sa + 1e-300
    assert pmp_B(v0, p) == pytest.approx(B, rel=1e-12, abs=1e-300)


def test_unconstrained_and_constrained_arcs():
    p = PAPER.params.replace(T=3.0)  # omega*T = 4.2: the paper's cosh/sinh formula is accurate here
    s = np.linspace(0, p.T, 7)
    u = u_unconstrained(s, 0.5, p)
    # independent: the input that makes the model v' = (k*u - v)/tau follow the paper's formula
    expect = []
    for si in s:
        _B, v_naive, a_naive, _, _ = naive(si, 0.5, p)
        expect.append((v_naive + p.tau * a_naive) / p.k)
    np.testing.assert_allclose(u, expect, rtol=1e-12)
    assert u_constrained(0.1, 0.0, p) == pytest.approx(0.1 / 1.2, rel=1e-15)
    assert u_constrained(0.3, -0.2, p) == pytest.approx((0.3 - 0.3 * 0.2) / 1.2, rel=1e-15)


@pytest.mark.parametrize("q", [1.0, 0.0])
def test_receding_replan_on_the_plan_reproduces_the_plan(q):
    """Principle of optimality: re-planning from v*(s) over T - s gives the open-loop arc."""
    p = PAPER.params.replace(q=q)
    for s in np.linspace(0.0, p.T, 11):
        v = v_star(s, 0.5, p)
        assert u_receding(s, v, p) == pytest.approx(u_unconstrained(s, 0.5, p), rel=1e-9, abs=1e-12)
        # and it is the open-loop law at s' = 0 of the remaining problem
        rest = p.replace(T=p.T - s)
        assert u_receding(s, 0.3, p) == pytest.approx(u_unconstrained(0.0, 0.3, rest), rel=1e-12)


def test_bad_input():
    p = PAPER.params
    with pytest.raises(ValueError, match="q"):
        pmp_B(0.5, p.replace(q=0.0))
    with pytest.raises(ValueError, match="params"):
        v_star(0.0, 0.5, {"q": 1})
    with pytest.raises(ValueError, match="v0"):
        v_star(0.0, math.nan, p)
    with pytest.raises(ValueError, match="s"):
        a_star([0.0, math.nan], 0.5, p)


@pytest.mark.parametrize("q", [1.0, 0.0])
def test_zero_horizon_is_the_terminal_condition(q):
    """T = 0: only r*a(0) + h*w(0) = 0 is left, so a(0) = -h*w0/r."""
    p = PAPER.params.replace(T=0.0, q=q)
    assert v_star(0.0, 0.5, p) == pytest.approx(0.5, rel=1e-15)
    assert a_star(0.0, 0.5, p) == pytest.approx(-p.h * (0.5 - p.v_ref) / p.r, rel=1e-14)
    assert a_star(3.0, 0.5, p) == a_star(0.0, 0.5, p)  # past T: hold
