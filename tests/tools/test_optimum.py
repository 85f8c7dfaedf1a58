"""The horizon optimum J*: against an independent NLP solve, feasibility verdicts, and as a lower bound."""

import numpy as np
import pytest
from scipy.optimize import minimize

from safefilter import PAPER, FrontCar, simulate
from safefilter.cli import CONTROLLER_MB, CONTROLLER_OPT, COMPARE_PARAMS, compare_scenarios
from safefilter.tools.optimum import true_optimum
from safefilter.cruise.plant import front_trajectory
from safefilter.tools.simulation import rollout


def _sample_c(sc, p):
    cp = sc.params
    t = np.arange(len(p)) * cp.dt
    p_f, _, _ = front_trajectory(sc.front, t)
    return cp.delta - cp.xi * (p_f - p)


def test_matches_an_independent_slsqp_solve_with_an_active_constraint():
    """Small horizon, constraint active: SLSQP on the rollout's exact cost and sampled c."""
    cp = PAPER.params.replace(T=2.0, u_min=0.0)
    sc = PAPER.replace(params=cp, front=FrontCar(p0=1.6, v0=0.1))
    star = true_optimum(sc)
    assert star.feasible
    n = len(star.u)

    def cost(u):
        return rollout(sc, u, cp)[2]

    def neg_c(u):
        return -_sample_c(sc, rollout(sc, u, cp)[0])[1:]

    ref = minimize(cost, np.full(n, 0.2), method="SLSQP", bounds=[(cp.u_min, cp.u_max)] * n,
                   constraints=[{"type": "ineq", "fun": neg_c}], options=dict(ftol=1e-14, maxiter=500))
    assert ref.success, ref.message
    assert np.max(-neg_c(ref.x)) <= 1e-8
    # the constraint is active, i.e. this is not the unconstrained problem
    assert np.max(star.c) > -1e-6
    assert star.J == pytest.approx(ref.fun, rel=1e-7)
    np.testing.assert_allclose(star.u, ref.x, atol=1e-4)
    assert star.J <= ref.fun + 1e-9


def test_paper_numbers_are_feasible_over_the_15s_horizon():
    """k_hat*u_min = 0.14 > v_f = 0.1 only rules out holding the gap *forever*: u = u_min
    throughout keeps c <= 0 for 15 s, so OSQP must solve the problem, not call it infeasible."""
    cp = PAPER.params
    n = round(cp.T / cp.dt)
    p_witness, _, _ = rollout(PAPER, np.full(n, cp.u_min))
    assert np.max(_sample_c(PAPER, p_witness)) < 0.0  # an admissible safe input exists
    star = true_optimum(PAPER)
    assert star.feasible and star.status == "OSQP_SOLVED"
    assert star.max_violation <= 1e-9
    assert np.all((star.u >= cp.u_min) & (star.u <= cp.u_max))
    p, _, J = rollout(PAPER, star.u)
    np.testing.assert_allclose(star.p, p, atol=1e-14)
    assert star.J == pytest.approx(J, rel=1e-14)
    assert star.J <= rollout(PAPER, np.full(n, cp.u_min))[2]


@pytest.mark.parametrize("front_p0, T", [(1.5, 15.0), (2.0, 30.0)])
def test_infeasible_variant_is_reported_with_the_least_violation_optimum(front_p0, T):
    """With the front car close (or a long horizon) no admissible input keeps c <= 0."""
    cp = PAPER.params.replace(T=T)
    sc = PAPER.replace(params=cp, front=FrontCar(p0=front_p0, v0=0.1))
    n = round(cp.T / cp.dt)
    c_slowest = _sample_c(sc, rollout(sc, np.full(n, cp.u_min), cp)[0])
    assert np.max(c_slowest) > 0.0  # even the slowest admissible input violates
    star = true_optimum(sc)
    assert not star.feasible
    assert "INFEASIBLE" in star.status
    # least violation: no random admissible input violates any sample less
    rng = np.random.default_rng(0)
    viol_star = np.maximum(star.c, 0.0)
    for _ in range(20):
        u = rng.uniform(cp.u_min, cp.u_max, n)
        viol = np.maximum(_sample_c(sc, rollout(sc, u, cp)[0]), 0.0)
        assert np.sum(viol**2) >= np.sum(viol_star**2) - 1e-9
    assert np.sum(viol_star**2) == pytest.approx(np.sum(np.maximum(c_slowest, 0.0) ** 2), rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("name, scenario", compare_scenarios()[1:])
def test_j_star_bounds_every_safe_law_from_below(name, scenario):
    star = true_optimum(scenario)
    assert star.feasible, name
    laws = [
        dict(mode="paper", controller=CONTROLLER_OPT),
        dict(mode="paper", controller=CONTROLLER_MB),
        dict(mode="hocbf", controller=CONTROLLER_MB, params=scenario.params.replace(**COMPARE_PARAMS)),
        dict(mode="robust", controller=CONTROLLER_MB, params=scenario.params.replace(**COMPARE_PARAMS)),
        # a very conservative safe law, so at least one more safe run is compared
        dict(mode="robust", controller=CONTROLLER_MB,
             params=scenario.params.replace(**dict(COMPARE_PARAMS, alpha1=0.2, alpha2=0.2))),
    ]
    n_safe = 0
    for kw in laws:
        tr = simulate(scenario, **kw)
        if tr.max_c <= 1e-9:
            n_safe += 1
            assert star.J <= tr.J_act + 1e-9, (name, kw["mode"], star.J, tr.J_act)
    assert n_safe >= 1, name
