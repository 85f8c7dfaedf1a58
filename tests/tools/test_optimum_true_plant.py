"""The true optimum of a delayed and of a second-order plant (safefilter.tools.optimum)."""

import numpy as np
import pytest

from safefilter import PAPER, FrontCar
from safefilter.cruise.plant import step_cost, zoh_step
from safefilter.tools.optimum import true_optimum
from safefilter.tools.simulation import rollout

PARAMS = PAPER.params.replace(T=6.0, u_min=0.0)
BASE = PAPER.replace(params=PARAMS, tau_hat=0.2, k_hat=1.3, front=FrontCar(profile="constant", p0=2.6, v0=0.15))


def test_a_delay_of_one_tick_is_the_paper_problem_one_tick_later():
    """With ``cmd_delay = dt`` the first hold is fixed (``v0/k_hat`` in force) and the rest is the
    paper's problem from the state at ``dt``: the same inputs, the same cost (independent solver path)."""
    dt = PARAMS.dt
    delayed = true_optimum(BASE.replace(cmd_delay=dt))
    assert delayed.feasible
    u0 = BASE.v0 / BASE.k_hat
    p1, v1 = zoh_step(BASE.p0, BASE.v0, u0, dt, BASE.tau_hat, BASE.k_hat)
    later = BASE.replace(p0=p1, v0=v1, front=BASE.front.__class__(profile="constant", p0=BASE.front.p0 + BASE.front.v0 * dt,
                                                                  v0=BASE.front.v0),
                         params=PARAMS.replace(T=PARAMS.T - dt))
    ideal = true_optimum(later)
    assert ideal.feasible
    np.testing.assert_allclose(delayed.u[:-1], ideal.u, atol=2e-5)
    first_hold = step_cost(BASE.v0, u0, dt, BASE.tau_hat, BASE.k_hat, PARAMS.q, PARAMS.r, PARAMS.v_ref)
    assert delayed.J == pytest.approx(first_hold + ideal.J, rel=1e-6)


@pytest.mark.parametrize("delay, tau2", [(0.047, 0.0), (0.0, 0.03), (0.083, 0.02)])
def test_the_optimum_is_safe_on_the_true_plant_and_beats_every_perturbation(delay, tau2):
    sc = BASE.replace(cmd_delay=delay, tau2=tau2)
    star = true_optimum(sc)
    assert star.feasible
    p, _, J = rollout(sc, star.u)
    c = PARAMS.delta - PARAMS.xi * (star.p_f - p)
    assert np.max(c[1:]) <= 1e-6  # the rows bind: a controller that ignores the delay crosses here
    assert np.max(c[1:]) >= -1e-3
    assert J == pytest.approx(star.J, rel=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(20):
        u = np.clip(star.u + 0.01 * rng.standard_normal(star.u.size), PARAMS.u_min, PARAMS.u_max)
        p_u, _, J_u = rollout(sc, u)
        if np.max(PARAMS.delta - PARAMS.xi * (star.p_f[1:] - p_u[1:])) <= 0.0:
            assert J_u >= star.J - 1e-9


def test_the_first_order_optimum_ignoring_the_delay_crosses_on_the_delayed_plant():
    """Why the extension matters: the paper plant's optimum applied to the delayed robot crosses."""
    sc = BASE.replace(cmd_delay=0.083, tau2=0.02)
    ideal = true_optimum(BASE)
    p, _, _ = rollout(sc, ideal.u)
    assert np.max(PARAMS.delta - PARAMS.xi * (ideal.p_f - p)) > 1e-4
