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


def _final_gaps_after_a_stop(sc, u, decel):
    """For every tick ``i``: ``p_f``'s stop behind a front braking at ``decel`` from ``t_i``, less where
    the true plant comes to rest after ``u_0 .. u_i`` and ``u = 0`` from ``t_{i+1}`` (simulated)."""
    import copy

    from safefilter.cruise.plant import front_trajectory
    from safefilter.cruise.true_plant import TruePlant

    dt = sc.params.dt
    t = np.arange(u.size + 1) * dt
    p_f, v_f, _ = front_trajectory(sc.front, t)
    plant = TruePlant(sc.tau_hat, sc.k_hat, sc.tau2, sc.cmd_delay, sc.p0, sc.v0)
    gaps = []
    for i in range(u.size):
        plant.command(t[i], float(u[i]))
        stopped = copy.deepcopy(plant)
        stopped.command(t[i] + dt, 0.0)
        stopped.advance(t[i] + 60.0)
        gaps.append(p_f[i] + v_f[i] ** 2 / (2.0 * decel) - stopped.x[0])
        plant.advance(t[i + 1])
    return np.array(gaps)


@pytest.mark.parametrize("delay, tau2", [(0.0, 0.0), (0.083, 0.02), (0.15, 0.0)])
def test_the_braking_floor_keeps_a_stop_behind_a_braking_front_from_every_tick(delay, tau2):
    """The floor's rows are exactly the stopping condition: from every tick, ``u = 0`` from the next one
    leaves the ego at rest ``delta/xi`` or more behind where a front braking at ``D`` stops, with
    equality where it binds; the optimum without the rows does not keep it, and costs less."""
    D = 1.5
    sc = BASE.replace(cmd_delay=delay, tau2=tau2, params=PARAMS.replace(T=10.0))
    floor = true_optimum(sc, front_decel_max=D)
    star = true_optimum(sc)
    assert floor.feasible and star.feasible
    need = PARAMS.delta / PARAMS.xi
    gaps = _final_gaps_after_a_stop(sc, floor.u, D)
    assert gaps.min() >= need - 1e-6
    assert gaps.min() <= need + 1e-4  # binds: the rows ask no more than the stop
    assert _final_gaps_after_a_stop(sc, star.u, D).min() < need - 1e-3
    assert floor.J > star.J


def test_the_braking_floor_refuses_a_floor_without_a_stop_and_bad_decelerations():
    with pytest.raises(ValueError, match="u_min"):
        true_optimum(BASE.replace(params=PARAMS.replace(u_min=0.1)), front_decel_max=1.5)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="front_decel_max"):
            true_optimum(BASE, front_decel_max=bad)
