"""The predictive nominal: its horizon QP against independent computations and OSQP, recursive
feasibility on the random family, and how the filter uses its first input (or falls back)."""

import math

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from scipy.integrate import quad

from safefilter.cruise import pmp
from safefilter.cruise.filter import CruiseFilter
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.cruise.params import CruiseParams, FrontCar
from safefilter.cruise.plant import front_state, step_cost, zoh_step
from safefilter.cruise.prediction import HorizonPlanner
from safefilter.cruise.prediction import horizon as hz
from safefilter.cruise.prediction import work
from safefilter.tools.simulation import simulate
from safefilter.tools.study import StudyConfig, draw_scenario

PARAMS = CruiseParams(u_min=0.0, u_max=0.4, horizon_margin=0.02)


def _random_problems(count, seed):
    """Random models, states and front cars (constant and braking) with a feasible-looking gap."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        tau, k = rng.uniform(0.05, 0.5), rng.uniform(0.8, 2.0)
        horizon, block = int(rng.integers(1, 17)), int(rng.integers(1, 13))
        s = float(rng.choice([0.0, rng.uniform(0.0, 15.0), rng.uniform(14.0, 20.0)]))
        v = rng.uniform(0.0, 0.6)
        v_f = rng.uniform(0.0, 0.4)
        a_f = float(rng.choice([0.0, -rng.uniform(0.01, 0.3), rng.uniform(0.0, 0.05)]))
        gap = rng.uniform(1.5, 8.0)
        yield tau, k, horizon, block, (s, 1.0, v, 1.0 + gap, v_f, a_f)


def _predicted_on_model(params, tau, k, meas, u_blocks, lengths):
    """Roll the plan out tick by tick on the model (plant.zoh_step, plant.step_cost) with the front car
    extrapolated independently; returns (cost, c at block ends, terminal quantity)."""
    s, p, v, p_f, v_f, a_f = meas
    # a braking front car extrapolated at its measured speed and deceleration is FrontCar "braking"
    front = (FrontCar(profile="braking", p0=p_f, v0=v_f, t_brake=0.0, decel=-a_f) if a_f < 0.0 and v_f > 0.0
             else None)
    cost, t, c_ends = 0.0, 0.0, []
    for u, length in zip(u_blocks, lengths):
        for _ in range(int(length)):
            cost += step_cost(v, u, params.dt, tau, k, params.q, params.r, params.v_ref)
            p, v = zoh_step(p, v, u, params.dt, tau, k)
            t += params.dt
        if front is not None:
            pf_t, vf_t, _ = front_state(front, t)
        else:
            pf_t, vf_t = p_f + v_f * t + 0.5 * a_f * t * t, v_f + a_f * t
        c_ends.append(params.delta - params.xi * (pf_t - p))
    terminal = c_ends[-1] + params.xi * tau * (v - vf_t)
    return cost, v, np.array(c_ends), terminal


def _ticks_left(params, s, lengths):
    n_ticks = round(params.T / params.dt)
    tick = math.floor(s / params.dt + 0.5)
    return n_ticks - tick - int(np.sum(lengths)) if tick < n_ticks else -1


def test_terminal_weight_is_the_cost_of_the_pmp_law():
    # P(H) w0^2 = int_0^H q w*^2 + r a*^2 ds + h w*(H)^2 along the PMP law of pmp.py
    for q, r, h, H in ((1.0, 0.5, 1.0, 3.0), (2.0, 0.1, 0.0, 7.5), (0.3, 2.0, 5.0, 0.4), (1.0, 0.5, 1.0, 40.0)):
        params = CruiseParams(q=q, r=r, h=h, T=H)
        v0 = params.v_ref + 1.0

        def stage(s):
            w = pmp.v_star(s, v0, params) - params.v_ref
            return q * w * w + r * pmp.a_star(s, v0, params) ** 2

        total = quad(stage, 0.0, H, limit=200, epsabs=1e-12, epsrel=1e-12)[0]
        total += h * (pmp.v_star(H, v0, params) - params.v_ref) ** 2
        assert hz.terminal_weight(H, q, r, h) == pytest.approx(total, rel=1e-9)
    assert hz.terminal_weight(0.0, 1.0, 0.5, 2.0) == 2.0
    assert hz.terminal_weight(4.0, 0.0, 0.5, 2.0) == pytest.approx(0.5 * 2.0 / (0.5 + 2.0 * 4.0))


def test_horizon_qp_is_the_model_cost_and_the_predicted_constraints():
    """The QP's objective differs from the exact tick-by-tick model cost by a constant, and its rows are
    the predicted c at block ends, the terminal condition and U."""
    rng = np.random.default_rng(7)
    for tau, k, horizon, block, meas in _random_problems(40, 1):
        planner = HorizonPlanner(PARAMS, horizon, block)
        H, f, G, h, lengths = planner.build(*meas, tau=tau, k=k)
        n = H.shape[0]
        assert lengths.sum() <= horizon * block and np.all(lengths >= 1) and np.all(lengths <= block)
        P = hz.terminal_weight(max(_ticks_left(PARAMS, meas[0], lengths), 0) * PARAMS.dt, PARAMS.q, PARAMS.r,
                               PARAMS.h)
        offsets = []
        for _ in range(3):
            u = rng.uniform(-0.2, 0.6, n)
            cost, v_end, c_ends, terminal = _predicted_on_model(PARAMS, tau, k, meas, u, lengths)
            cost += P * (v_end - PARAMS.v_ref) ** 2
            offsets.append(cost - (0.5 * u @ H @ u + f @ u))
            rows = G @ u - h
            # the plan's rows are c + horizon_margin <= 0
            margin = PARAMS.horizon_margin
            np.testing.assert_allclose(rows[:n], c_ends + margin, rtol=0, atol=1e-12 * (1 + np.abs(h[:n]).max()))
            assert np.all(np.isfinite(h))
            assert rows[n] == pytest.approx(terminal + margin, abs=1e-12 * (1 + abs(terminal)))
            np.testing.assert_allclose(rows[n + 1:], np.concatenate([u - PARAMS.u_max, PARAMS.u_min - u]),
                                       atol=1e-15)
        assert np.ptp(offsets) <= 1e-10 * (1 + abs(offsets[0])), offsets


def _osqp_plan(H, f, G, h):
    prob = osqp.OSQP()
    prob.setup(sp.csc_matrix(np.triu(H)), f, sp.csc_matrix(G), np.full(len(h), -np.inf), h, eps_abs=1e-11,
               eps_rel=1e-11, polishing=True, max_iter=100_000, verbose=False)
    # (OSQP prints "Polishing not needed" when no row is active; that is stdout, not a warning)
    res = prob.solve(raise_error=False)
    return res.x, res.info.status


def test_plan_agrees_with_osqp_on_the_same_qp():
    solved = infeasible = 0
    for tau, k, horizon, block, meas in _random_problems(60, 2):
        planner = HorizonPlanner(PARAMS, horizon, block)
        u0, status = planner.solve(*meas, tau=tau, k=k)
        H, f, G, h, _ = planner.build(*meas, tau=tau, k=k)
        x, osqp_status = _osqp_plan(H, f, G, h)
        if status == OPTIMAL:
            solved += 1
            assert osqp_status == "solved", osqp_status
            plan = planner.plan
            assert u0 == plan[0]
            # the core's plan is feasible to rounding and its cost is OSQP's
            assert np.all(G @ plan - h <= 1e-9 * (1 + np.abs(h)))
            cost = lambda u: 0.5 * u @ H @ u + f @ u  # noqa: E731
            assert cost(plan) <= cost(x) + 1e-9 * (1 + abs(cost(x)))
            np.testing.assert_allclose(plan, x, atol=2e-5)
        else:
            assert status == RELAXED and math.isnan(u0)
            assert osqp_status in ("primal infeasible", "primal infeasible inaccurate"), osqp_status
            infeasible += 1
    assert solved >= 40


def test_infeasible_horizon_is_reported():
    # the ego already 0.5 m inside the margin and closing on a stopped car: no plan keeps c <= 0 at the block ends
    planner = HorizonPlanner(PARAMS, 16, 8)
    u0, status = planner.solve(0.0, 0.0, 0.5, 0.5, 0.0, 0.0)
    assert status == RELAXED and math.isnan(u0) and planner.relaxed_count == 1


def test_bad_planner_inputs_are_invalid_and_counted():
    # a non-finite measurement or a model without a lag or a gain: no plan (not one from s = 0 or
    # the clamped numbers), INVALID_INPUT, and counted as not solved like RELAXED
    planner = HorizonPlanner(PARAMS, 16, 8)
    good = dict(s=0.0, p=0.0, v=0.5, p_f=4.0, v_f=0.1, a_f=0.0)
    assert planner.solve(**good)[1] == OPTIMAL
    bad = [dict(good, **{name: value}) for name in good for value in (math.nan, math.inf)]
    bad += [dict(good, tau=0.0), dict(good, k=-1.0), dict(good, tau=math.nan), dict(good, tau_rows=math.inf),
            dict(good, k_spread=math.nan)]
    for count, kw in enumerate(bad, start=1):
        u0, status = planner.solve(**kw)
        assert status == INVALID_INPUT and math.isnan(u0), kw
        assert planner.relaxed_count == count, kw
    assert planner.solve(**good)[1] == OPTIMAL and planner.relaxed_count == len(bad)


@pytest.mark.parametrize("horizon, block", [(16, 8), (16, 2), (6, 1), (2, 1)])
def test_recursively_feasible_on_the_random_family(horizon, block):
    """With the plant as its model (no noise), the horizon problem stays feasible every tick of every
    run: the previous plan's tail with the front's speed appended is feasible (time-aligned blocks and
    the terminal condition); the nominal alone (paper mode: no row before the latch) keeps c < 0."""
    config = StudyConfig(plants=30, seed=4, model=None)
    for i in range(config.plants):
        sc = draw_scenario(config, i)
        params = config.controller_params("predictive", (sc.tau_hat, sc.k_hat)).replace(horizon=horizon, block=block)
        tr = simulate(sc, mode="paper", params=params)
        assert tr.horizon_fallbacks == 0, (i, sc)
        assert tr.max_c <= 1e-12, (i, tr.max_c)


def test_terminal_condition_is_what_keeps_it_feasible():
    """Planted defect: without the terminal row a short horizon plans into states from which the line
    cannot be held, and later horizon problems are infeasible (with the row: none, test above)."""
    config = StudyConfig(plants=4, seed=4, model=None)
    real_build = hz.build.py_func

    def build_without_terminal(pw, *args):
        n, m = real_build(pw, *args)
        pw[work._OFF_HV + n] = np.inf
        return n, m

    fallbacks = 0
    for i in range(config.plants):
        sc = draw_scenario(config, i)
        params = config.controller_params("predictive", (sc.tau_hat, sc.k_hat))
        pw = HorizonPlanner(params, 2, 1).work
        p, v = sc.p0, sc.v0
        for tick in range(round(params.T / params.dt)):
            t = tick * params.dt
            pf, vf, af = front_state(sc.front, t)
            n, m = build_without_terminal(pw, sc.tau_hat, sc.k_hat, t, p, v, pf, vf, af)
            H, f, G, h, _ = work.problem(pw)
            x, status = _osqp_plan(np.array(H), np.array(f), np.array(G), np.array(h))
            if status != "solved":
                fallbacks += 1
                x = [min(max(pmp.u_receding(t, v, params), params.u_min), params.u_max)]
            p, v = zoh_step(p, v, x[0], params.dt, sc.tau_hat, sc.k_hat)
    assert fallbacks > 0


def test_filter_uses_the_first_input_and_falls_back_to_the_pmp_law():
    params = PARAMS.replace(nominal="predictive")
    filt = CruiseFilter(params, mode="hocbf")
    planner = HorizonPlanner(params, params.horizon, params.block)
    rng = np.random.default_rng(3)
    for _ in range(30):
        s, v, v_f, gap = rng.uniform(0, 15), rng.uniform(0, 0.6), rng.uniform(0, 0.3), rng.uniform(2.5, 8)
        r = filt.step(s, 0.0, v, gap, v_f, 0.0)
        u0, status = planner.solve(s, 0.0, v, gap, v_f, 0.0)
        assert status == OPTIMAL
        assert r.u_nom == pytest.approx(min(max(u0, params.u_min), params.u_max), abs=1e-12)
        # the mode's row then projects it as with the PMP nominal
        assert r.u == CruiseFilter(params.replace(nominal="receding")).filter_command(r.u_nom, 0.0, v, gap, v_f,
                                                                                     0.0).u
    assert filt.horizon_fallbacks == 0
    # infeasible horizon: the receding PMP law for that tick, counted; the row still projects it
    r = filt.step(3.0, 0.0, 0.5, 0.5, 0.0, 0.0)
    assert filt.horizon_fallbacks == 1
    assert r.u_nom == min(max(pmp.u_receding(3.0, 0.5, params), params.u_min), params.u_max)
    assert r.u == CruiseFilter(params.replace(nominal="receding")).step(3.0, 0.0, 0.5, 0.5, 0.0, 0.0).u
    # a non-finite measurement is the filter's INVALID_INPUT, not a horizon fallback
    filt.step(3.0, 0.0, math.nan, 4.0, 0.1, 0.0)
    assert filt.horizon_fallbacks == 1
    assert CruiseFilter(PARAMS).horizon_fallbacks == 0


def test_horizon_and_block_are_validated():
    for kw, name in ((dict(horizon=0), "horizon"), (dict(horizon=17), "horizon"), (dict(block=65), "block"),
                     (dict(block=2.5), "block"), (dict(horizon=True), "horizon")):
        with pytest.raises(ValueError, match=name):
            CruiseParams(**kw)
    assert CruiseParams(horizon=4.0).horizon == 4 and isinstance(CruiseParams(horizon=4.0).horizon, int)


def test_adaptive_mode_plans_on_the_learned_estimate():
    """mode="adaptive": the horizon QP uses the set-membership estimate of this tick, not the
    configured model; after a few holds on the plant the estimate and the plan follow the plant."""
    params = PARAMS.replace(nominal="predictive", sampling="exact", tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0,
                            alpha1=3.0)
    filt = CruiseFilter(params, mode="adaptive")
    planner = HorizonPlanner(params, params.horizon, params.block)
    tau_hat, k_hat = 0.12, 1.8
    p, v, gap, v_f = 0.0, 0.5, 5.0, 0.2
    filt.reset(v)
    differs = 0
    for i in range(40):
        s, p_f = i * params.dt, gap + v_f * i * params.dt
        r = filt.step(s, p, v, p_f, v_f, 0.0)
        tau_est, k_est = filt.model_estimate()
        u0, status = planner.solve(s, p, v, p_f, v_f, 0.0, tau=tau_est, k=k_est)
        # (to rounding: the planner's warm start has another history than the filter's)
        assert status == OPTIMAL and r.u_nom == pytest.approx(min(max(u0, params.u_min), params.u_max), abs=1e-12)
        fixed, _ = planner.solve(s, p, v, p_f, v_f, 0.0)  # on the configured model (0.3, 1.2)
        differs += abs(fixed - u0) > 1e-3
        p, v = zoh_step(p, v, r.u, params.dt, tau_hat, k_hat)
    assert abs(filt.model_estimate()[1] - k_hat) < 0.05 and differs > 20


def test_absurd_finite_measurements_never_break_the_tick():
    """Finite but absurd values (1e300, 1e-300, huge times) overflow the horizon QP; the tick still
    returns a command in U (the horizon problem falls back or the filter reports INVALID_INPUT)."""
    import itertools

    filt = CruiseFilter(PARAMS.replace(nominal="predictive"), mode="hocbf")
    values = [0.0, 1e-300, 1e300, -1e300, 1e150, 5.0]
    for s, p, v, p_f, v_f, a_f in itertools.product([0.0, 1e300, -5.0], values[:4], values, values, values[:4],
                                                    [0.0, -1e300, 1e300]):
        r = filt.step(s, p, v, p_f, v_f, a_f)
        assert math.isfinite(r.u) and PARAMS.u_min <= r.u <= PARAMS.u_max and math.isfinite(r.u_nom)
    assert filt.horizon_fallbacks > 0
    # and the next ordinary tick plans again
    before = filt.horizon_fallbacks
    r = filt.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
    assert filt.horizon_fallbacks == before and r.status == OPTIMAL


def test_warm_start_gives_the_cold_answer():
    """The previous tick's active set, tried first, is accepted only when it is the answer: along
    closed-loop runs (and after a jump in the state) warm and cold plans agree to rounding, and the
    warm start does the work on most ticks."""
    config = StudyConfig(plants=8, seed=2, model=None)
    worst, hits, ticks = 0.0, 0, 0
    for i in range(config.plants):
        sc = draw_scenario(config, i)
        params = config.controller_params("predictive", (sc.tau_hat, sc.k_hat))
        warm = HorizonPlanner(params, 16, 8, warm_start=True)
        cold = HorizonPlanner(params, 16, 8, warm_start=False)
        p, v = sc.p0, sc.v0
        for tick in range(150):
            s = tick * params.dt
            p_f, v_f, a_f = front_state(sc.front, s)
            if tick == 75:  # a jump (a new measurement source): the old active set is wrong
                v, p = v + 0.15, p + 0.3
            u_warm, st_warm = warm.solve(s, p, v, p_f, v_f, a_f)
            u_cold, st_cold = cold.solve(s, p, v, p_f, v_f, a_f)
            assert st_warm == st_cold == OPTIMAL
            worst = max(worst, float(np.max(np.abs(warm.plan - cold.plan))))
            p, v = zoh_step(p, v, u_cold, params.dt, sc.tau_hat, sc.k_hat)
            ticks += 1
        assert cold.warm_hits == 0
        hits += warm.warm_hits
    assert worst <= 1e-12
    assert hits >= 0.8 * ticks
