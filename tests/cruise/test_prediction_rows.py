"""The predictive nominal's graded block schedule, its lead and rate rows and its caution: against
independent tick-by-tick computations, recursive feasibility, and the rows not braking the plan."""

import math

import numpy as np
import pytest

from safefilter.cruise.filter import CruiseFilter
from safefilter.names import OPTIMAL
from safefilter.cruise.params import CruiseParams
from safefilter.cruise.plant import step_cost, zoh_step
from safefilter.cruise.prediction import HorizonPlanner
from safefilter.cruise.prediction import horizon as hz
from safefilter.cruise.prediction import work
from safefilter.tools.simulation import simulate
from safefilter.tools.study import StudyConfig, draw_scenario, run_study, summarise

RATE = CruiseParams(u_min=0.0, u_max=0.4, nominal="predictive", sampling="exact", alpha1=30.0, horizon=16, block=16,
                    graded_blocks=1, horizon_rows="rate", horizon_margin=0.0)


def _ends(pw, tick):
    n, _ = hz._blocks(pw, tick)
    lengths = pw[work._OFF_LEN:work._OFF_LEN + n].astype(int)
    return lengths, tick + np.cumsum(lengths)


@pytest.mark.parametrize("horizon, block, graded", [(16, 16, 1), (16, 32, 2), (16, 8, 2), (16, 16, 3), (7, 4, 2),
                                                    (16, 8, 0), (5, 1, 4)])
def test_graded_schedule_is_nested_in_time(horizon, block, graded):
    """Ends only appear, never move: the ends of tick t + 1 contain those of tick t (after t + 1),
    the last end never moves back, there are exactly ``horizon`` blocks until T, the first 2g
    blocks last one tick and no block is longer than ``block``."""
    params = CruiseParams(horizon=horizon, block=block, graded_blocks=graded)
    pw = work.work_for(params)
    n_ticks = round(params.T / params.dt)
    previous = None
    for tick in range(0, n_ticks + 80):
        lengths, ends = _ends(pw, tick)
        assert np.all(lengths >= 1) and np.all(lengths <= block) and len(lengths) <= horizon
        if tick < n_ticks:
            assert ends[-1] <= n_ticks
        if ends[-1] < n_ticks or tick >= n_ticks:
            assert len(lengths) == horizon, (tick, lengths)
        if graded and block > 1 and ends[-1] < n_ticks:
            assert np.all(lengths[:min(2 * graded, horizon)] == 1), (tick, lengths)
        if previous is not None and tick != n_ticks:
            assert set(previous[previous > tick].tolist()) <= set(ends.tolist()), (tick, previous, ends)
            assert ends[-1] >= previous[-1]
        previous = ends


def test_graded_schedule_sizes():
    # graded_blocks = 1, block = 16 from tick 0: 1, 1, 2, 4, 8 then 16s to 12.8 s and the rest to T
    lengths, ends = _ends(work.work_for(CruiseParams(horizon=16, block=16, graded_blocks=1)), 0)
    assert lengths.tolist() == [1, 1, 2, 4, 8] + [16] * 8 + [6] and ends[-1] == 150
    # graded_blocks = 0 is the uniform schedule of before: the multiples of block
    lengths, ends = _ends(work.work_for(CruiseParams(horizon=16, block=8)), 3)
    assert lengths.tolist() == [5] + [8] * 15 and np.all(ends % 8 == 0)


def test_graded_blocks_are_validated():
    for kw, name in ((dict(graded_blocks=1, block=12), "block"), (dict(graded_blocks=3, block=64, horizon=18), "horizon"),
                     (dict(graded_blocks=3, block=64, horizon=16), "horizon"), (dict(graded_blocks=-1), "graded_blocks"),
                     (dict(graded_blocks=1.5), "graded_blocks"), (dict(horizon_rows="c"), "horizon_rows"),
                     (dict(horizon_caution=-1.0), "horizon_caution")):
        with pytest.raises(ValueError, match=name):
            CruiseParams(**kw)
    assert CruiseParams(graded_blocks=2, block=8, horizon=7).graded_blocks == 2


def _random_states(count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        tau, k = rng.uniform(0.05, 0.5), rng.uniform(0.8, 2.0)
        s = float(rng.choice([0.0, rng.uniform(0.0, 15.0)]))
        yield tau, k, (s, 1.0, rng.uniform(0.0, 0.6), 1.0 + rng.uniform(1.5, 8.0), rng.uniform(0.0, 0.4), 0.0)


def _lead_along(params, tau, k, tau_rows, meas, u_blocks, lengths):
    """Hn = c + xi*tau_rows*(v - v_f) + xi*(w_p + tau_rows*w_v) at every tick of the plan, rolled out
    tick by tick on the model (plant.zoh_step) with the front at constant speed; with
    ``front_decel_max = D > 0`` the lead is over the front's worst stop, ``tau_rows*v - v_f^2/(2D)``."""
    s, p, v, p_f, v_f, _ = meas
    shift = params.xi * (params.p_noise_bound + tau_rows * params.v_noise_bound)
    out, t = [], 0.0
    decel = params.front_decel_max
    # told a braking front, the rest point also takes the block's command in flight after each tick:
    # k*u*(input_delay_hi + odom_latency_max + dt), as the real robot's row counts it
    in_flight = k * (params.input_delay_hi + params.odom_latency_max + params.dt) if decel > 0.0 else 0.0
    ahead = (lambda v: tau_rows * v - v_f * v_f / (2.0 * decel)) if decel > 0.0 else (lambda v: tau_rows * (v - v_f))
    lead = lambda p, v, t, u: (params.delta + params.horizon_margin - params.xi * (p_f + v_f * t - p)  # noqa: E731
                               + params.xi * (ahead(v) + in_flight * u) + shift)
    out.append(lead(p, v, t, 0.0))
    for u, length in zip(u_blocks, lengths):
        for _ in range(int(length)):
            p, v = zoh_step(p, v, u, params.dt, tau, k)
            t += params.dt
            out.append(lead(p, v, t, u))
    return np.array(out)


@pytest.mark.parametrize("front_decel_max", [0.0, 1.5])
def test_rate_rows_are_the_exact_rows_condition_at_the_last_tick_of_each_block(front_decel_max):
    """Row j of the rate QP is Hn(e_{j+1}) - kappa_j*Hn(e_j) (computed tick by tick on the model),
    and a solved plan meets the exact rows' Hn(i+1) <= rho*Hn(i) at every tick, not only at block ends.
    Told a braking front (the real robot's row), the lead is over its worst stop, with the block's
    command in flight."""
    real = dict(front_decel_max=front_decel_max, input_delay_hi=0.1, odom_latency_max=0.06) if front_decel_max else {}
    params = RATE.replace(v_noise_bound=0.002, p_noise_bound=0.002, **real)
    rho = math.exp(-params.alpha1 * params.dt)
    rng = np.random.default_rng(5)
    solved = 0
    for tau, k, meas in _random_states(40, 3):
        tau_rows = tau * rng.uniform(1.0, 1.5)
        planner = HorizonPlanner(params)
        H, f, G, h, lengths = planner.build(*meas, tau=tau, k=k, tau_rows=tau_rows)
        n = len(lengths)
        ends = np.concatenate([[0], np.cumsum(lengths)]).astype(int)
        for _ in range(3):
            u = rng.uniform(0.0, 0.4, n)
            lead = _lead_along(params, tau, k, tau_rows, meas, u, lengths)
            kappa = rho / (lengths * (1.0 - rho) + rho)
            expected = lead[ends[1:]] - kappa * lead[ends[:-1]]
            np.testing.assert_allclose(G[:n] @ u - h[:n], expected, rtol=0, atol=1e-11 * (1 + np.abs(lead).max()))
        u0, status = planner.solve(*meas, tau=tau, k=k)
        if status == OPTIMAL:
            solved += 1
            lead = _lead_along(params, tau, k, tau, meas, planner.plan, lengths)
            assert np.all(lead[1:] <= rho * lead[:-1] + 1e-9 * (1 + np.abs(lead).max())), (tau, k, meas)
    assert solved >= 30


def test_caution_is_the_expected_cost_of_the_first_hold():
    """With horizon_caution = w and a gain interval of width s, the objective grows by w times the
    first hold's cost averaged over a gain uniform on k +- s/2, minus its cost at k (quadrature of
    plant.step_cost, exact: the cost is quadratic in k)."""
    nodes, weights = np.polynomial.legendre.leggauss(3)
    rng = np.random.default_rng(9)
    for tau, k, meas in _random_states(20, 4):
        caution, spread = rng.uniform(0.2, 3.0), rng.uniform(0.0, 1.2)
        params = RATE.replace(horizon_caution=caution)
        planner = HorizonPlanner(params)
        H0, f0, _, _, lengths = planner.build(*meas, tau=tau, k=k)
        H1, f1, _, _, _ = planner.build(*meas, tau=tau, k=k, k_spread=spread)
        hold = lengths[0] * params.dt
        v = meas[2]
        for _ in range(3):
            u = rng.uniform(0.0, 0.4, len(lengths))
            at = lambda kk: step_cost(v, u[0], hold, tau, kk, params.q, params.r, params.v_ref)  # noqa: E731
            mean = sum(w / 2 * at(k + x * spread / 2) for x, w in zip(nodes, weights))
            grown = (0.5 * u @ H1 @ u + f1 @ u) - (0.5 * u @ H0 @ u + f0 @ u)
            assert grown == pytest.approx(caution * (mean - at(k)), rel=1e-9, abs=1e-13)


@pytest.mark.parametrize("rows, graded, block, alpha1", [("rate", 1, 16, 30.0), ("rate", 2, 8, 3.0),
                                                         ("lead", 1, 32, 10.0), ("rate", 0, 8, 10.0)])
def test_lead_and_rate_rows_are_recursively_feasible(rows, graded, block, alpha1):
    """Model = plant, no noise, constant fronts: no horizon fallback on any tick of 30 runs, with a
    graded schedule too (new ends inside old blocks are covered: H <= 0, and the rate, hold along
    every tick of the old plan), and the plan alone keeps c <= 0."""
    config = StudyConfig(plants=30, seed=4, model=None)
    for i in range(config.plants):
        sc = draw_scenario(config, i)
        params = config.controller_params("predictive", (sc.tau_hat, sc.k_hat)).replace(
            horizon_rows=rows, graded_blocks=graded, block=block, alpha1=alpha1, horizon_margin=0.0)
        tr = simulate(sc, mode="paper", params=params)
        assert tr.horizon_fallbacks == 0, (i, sc)
        assert tr.max_c <= 1e-12, (i, tr.max_c)


def _braked_ticks(rows, plants=20):
    """Ticks where the exact rows (model = plant, measurement noise 2 mm, 2 mm/s) change u_nom."""
    config = StudyConfig(plants=plants, seed=1, model=None, v_noise=0.002, p_noise=0.002)
    braked = 0
    for i in range(config.plants):
        sc = draw_scenario(config, i)
        params = config.controller_params("predictive", (sc.tau_hat, sc.k_hat)).replace(
            sampling="exact", alpha1=30.0, horizon_rows=rows, graded_blocks=1, block=16, horizon_margin=0.0)
        tr = simulate(sc, mode="hocbf", params=params)
        assert tr.max_c < 0.0 and tr.horizon_fallbacks == 0
        braked += int(np.count_nonzero(np.abs(tr.u - tr.u_nom) > 1e-9))
    return braked


def test_the_rows_do_not_brake_a_plan_that_knows_them():
    """rate rows: the plan meets the exact rows of its model, noise tightening included, so they
    never change its first input; the gap plan on the same runs is braked by them."""
    assert _braked_ticks("rate") == 0
    assert _braked_ticks("gap") > 0


def test_the_new_plan_costs_less_on_the_random_family():
    """adaptive + exact, noise 2 mm and 2 mm/s, 30 plants of seed 1: the graded rate plan with caution
    against the uniform gap plan of before (gains 30 for both): lower median and 90th percentile of
    J_act/J*, no sample with c > 0."""
    base = CruiseParams(sampling="exact", alpha1=30.0, alpha2=30.0)
    new = base.replace(graded_blocks=1, block=16, horizon_rows="rate", horizon_margin=0.0, horizon_caution=1.0)
    stats = []
    for params in (base, new):
        config = StudyConfig(plants=30, seed=1, v_noise=0.002, p_noise=0.002, modes=("adaptive",),
                             nominals=("predictive",), params=params)
        stats.append(summarise(run_study(config))["adaptive/predictive"])
    old, now = stats
    assert now["median"] < old["median"] and now["p90"] < old["p90"], (old, now)
    assert now["runs_violating"] == 0 and now["horizon_fallbacks"] == 0


def test_filter_passes_the_rows_lag_and_the_gain_interval_to_the_plan():
    """adaptive mode: u_nom is the plan on the estimate with the set's tau_hi as the rows' lag and its
    gain interval for the caution (a planner given the same reproduces it; one given neither differs)."""
    params = RATE.replace(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0, horizon_caution=1.0)
    filt = CruiseFilter(params, mode="adaptive")
    same, other = HorizonPlanner(params), HorizonPlanner(params)
    tau_hat, k_hat = 0.3, 1.6
    p, v, gap, v_f = 0.0, 0.5, 4.0, 0.2
    filt.reset(v)
    differs = 0
    for i in range(30):
        s, p_f = i * params.dt, gap + v_f * i * params.dt
        r = filt.step(s, p, v, p_f, v_f, 0.0)
        tau_est, k_est = filt.model_estimate()
        tau_lo, tau_hi, k_lo, k_hi = filt.parameter_box()
        u0, status = same.solve(s, p, v, p_f, v_f, 0.0, tau=tau_est, k=k_est, tau_rows=tau_hi, k_spread=k_hi - k_lo)
        assert status == OPTIMAL and r.u_nom == pytest.approx(min(max(u0, params.u_min), params.u_max), abs=1e-12)
        plain, _ = other.solve(s, p, v, p_f, v_f, 0.0, tau=tau_est, k=k_est)
        differs += abs(plain - u0) > 1e-4
        p, v = zoh_step(p, v, r.u, params.dt, tau_hat, k_hat)
    assert differs > 0
