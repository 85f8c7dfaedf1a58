"""mode="adaptive": set-membership identification in the tick (docs/design.md, section 6), and the
issue's targets for it (safety over 1000 plants, learning width, cost, falsification)."""

import math

import numpy as np
import pytest

from safefilter import PAPER, CruiseFilter, CruiseParams, FrontCar, Scenario
from safefilter.core import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.tools.optimum import true_optimum
from safefilter.cruise.plant import zoh_step
from safefilter.tools.simulation import simulate

PRIOR = dict(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)
NOISE = dict(v_noise_bound=0.002, p_noise_bound=0.002)
#: The issue's setting: the prior box, U = [0, 0.4], exact rows, noise bounds 2 mm and 2 mm/s.
BASE = PAPER.params.replace(**PRIOR, **NOISE, u_min=0.0, u_max=0.4, sampling="exact")


def random_scenario(rng, i, braking, noise=True):
    front = FrontCar(profile="braking" if braking else "constant", p0=rng.uniform(2.5, 6.0), v0=rng.uniform(0.05, 0.3),
                     t_brake=rng.uniform(1.0, 10.0), decel=rng.uniform(0.05, 0.5))
    w = 0.002 if noise else 0.0
    return Scenario(params=BASE, tau_hat=rng.uniform(0.05, 0.5), k_hat=rng.uniform(0.8, 2.0), p0=0.0, v0=0.5,
                    front=front, v_noise=w, p_noise=w, seed=i)


def front_position(front, t):
    """Closed-form front position (constant or braking to a stop) at the times ``t``."""
    if front.profile == "constant":
        return front.p0 + front.v0 * t
    tb, d, v0 = front.t_brake, front.decel, front.v0
    s = np.clip(t - tb, 0.0, v0 / d)
    return front.p0 + v0 * np.minimum(t, tb) + v0 * s - 0.5 * d * s * s


def largest_c_inside_holds(tr, sc, points=20):
    """The true ``c`` at ``points`` instants inside every hold (and the samples)."""
    p = sc.params
    sigma = np.arange(1, points + 1) / (points + 1) * p.dt
    pos, _ = zoh_step(tr.p[:-1, None], tr.v[:-1, None], tr.u[:, None], sigma[None, :], sc.tau_hat, sc.k_hat)
    t = tr.t[:-1, None] + sigma[None, :]
    c = p.delta - p.xi * (front_position(sc.front, t) - pos)
    return max(float(np.max(c)), tr.max_c)


def test_target_safety_over_1000_plants_of_the_prior_box():
    rng = np.random.default_rng(2026)
    worst = -math.inf
    relaxed_constant = 0
    for i in range(1000):
        braking = i % 2 == 1
        sc = random_scenario(rng, i, braking)
        tr = simulate(sc, mode="adaptive")
        worst = max(worst, largest_c_inside_holds(tr, sc))
        box = tr.box
        assert np.all((box[:, 0] <= sc.tau_hat) & (sc.tau_hat <= box[:, 1])), (i, sc)
        assert np.all((box[:, 2] <= sc.k_hat) & (sc.k_hat <= box[:, 3])), (i, sc)
        assert not tr.falsified and not np.any(tr.status == INVALID_INPUT), (i, sc)
        if not braking:
            relaxed_constant += int(np.sum(tr.status == RELAXED))
    assert worst <= 1e-9
    assert relaxed_constant == 0


@pytest.mark.parametrize("front_speed", [0.1, 0.2])
def test_target_learning_width_on_the_paper_plant(front_speed):
    widths = []
    for seed in range(10):
        params = PAPER.params.replace(**PRIOR, **NOISE, sampling="exact")  # the paper's U = [0.1, 0.4]
        sc = PAPER.replace(params=params, v_noise=0.002, p_noise=0.002, seed=seed,
                           front=FrontCar(p0=4.0, v0=front_speed))
        tr = simulate(sc, mode="adaptive")
        tau_lo, tau_hi, k_lo, k_hi = tr.box[49]  # after the tick at 4.9 s, i.e. 5 s of data
        assert tau_lo <= 0.1 <= tau_hi and k_lo <= 1.4 <= k_hi
        widths.append((tau_hi - tau_lo, k_hi - k_lo))
    widths = np.array(widths)
    assert np.max(widths[:, 1]) <= 0.03
    # the lag is excited by the initial transient only: its width stays a few hundredths
    assert np.max(widths[:, 0]) <= 0.15


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_target_cost_within_2_percent_of_the_true_plant_rows(noise):
    params = PAPER.params.replace(**PRIOR, sampling="exact", v_noise_bound=noise, p_noise_bound=noise)
    sc = PAPER.replace(params=params, v_noise=noise, p_noise=noise, seed=0, front=FrontCar(p0=4.0, v0=0.2))
    learned = simulate(sc, mode="adaptive")
    known = simulate(sc, mode="hocbf", controller=(0.1, 1.4))  # the same rows, the true plant as a point
    assert abs(learned.J_act / known.J_act - 1.0) <= 0.02
    assert np.all(learned.status == OPTIMAL) and np.all(known.status == OPTIMAL)


def test_target_cost_on_the_random_family_against_the_true_optimum():
    """60 plants of the prior box, U = [0, 0.4], constant fronts 0.05-0.3 m/s from 2.5-6 m, v0 = 0.5
    (the issue's baseline: robust median J/J* 5.7). No noise, as in the baseline."""
    rng = np.random.default_rng(0)
    params = BASE.replace(v_noise_bound=0.0, p_noise_bound=0.0)
    ratios, robust = [], []
    for _ in range(60):
        front = FrontCar(profile="constant", p0=rng.uniform(2.5, 6.0), v0=rng.uniform(0.05, 0.3))
        sc = Scenario(params=params, tau_hat=rng.uniform(0.05, 0.5), k_hat=rng.uniform(0.8, 2.0), v0=0.5, front=front)
        J = true_optimum(sc).J
        ratios.append(simulate(sc, mode="adaptive").J_act / J)
        robust.append(simulate(sc, mode="robust", params=params.replace(sampling="continuous")).J_act / J)
    assert np.median(ratios) <= 1.6
    assert np.median(robust) > 3.0  # the baseline this improves on


@pytest.mark.parametrize("falsify_after", [1, 3])
@pytest.mark.parametrize("plant", [(0.1, 3.0), (2.0, 1.4)])
def test_target_plant_outside_the_prior_is_flagged_within_50_ticks(plant, falsify_after):
    sc = PAPER.replace(params=BASE.replace(falsify_after=falsify_after), tau_hat=plant[0], k_hat=plant[1],
                       v_noise=0.002, p_noise=0.002, seed=1, front=FrontCar(p0=6.0, v0=0.3))
    tr = simulate(sc, mode="adaptive")
    assert tr.falsified
    first = int(np.flatnonzero(np.isnan(tr.box[:, 0]))[0])  # the first tick whose rows had no set
    assert first <= 50
    # from then on: the fallback (point of U nearest 0) every tick
    assert np.all(tr.status[first:] == INVALID_INPUT) and np.all(tr.u[first:] == 0.0)
    assert np.all(np.isnan(tr.box[first:]))
    # before it: falsify_after - 1 samples dropped as outliers (the fallback on those ticks)
    dropped = np.flatnonzero(tr.status[:first] == INVALID_INPUT)
    assert len(dropped) == falsify_after - 1 and np.all(tr.u[dropped] == 0.0)


def test_one_speed_outlier_is_dropped_and_the_set_kept():
    """An odometry glitch no plant explains: the fallback on that tick, the set and what was learned
    kept; with ``falsify_after = 1`` the same glitch latches the model as falsified."""
    for falsify_after, falsified in ((3, False), (1, True)):
        f = CruiseFilter(BASE.replace(v_noise_bound=0.0, p_noise_bound=0.0, falsify_after=falsify_after),
                         mode="adaptive")
        p, v = run(f, 0.1, 1.4, 0.5, 30)
        box = f.parameter_box()
        r = f.step(3.0, p, 1e300, 6.0 + 0.3 * 3.0, 0.3, 0.0)
        assert (r.u, r.status) == (0.0, INVALID_INPUT)
        assert f.model_falsified is falsified and f.sample_rejected is not falsified
        if falsified:
            continue
        assert f.parameter_box() == box and f.rejected_samples == 1
        p, v = zoh_step(p, v, 0.0, 0.1, 0.1, 1.4)
        r = f.step(3.1, p, v, 6.0 + 0.3 * 3.1, 0.3, 0.0)
        assert r.status == OPTIMAL and not f.sample_rejected
        for i in range(32, 60):
            p, v = zoh_step(p, v, r.u, 0.1, 0.1, 1.4)
            r = f.step(0.1 * i, p, v, 6.0 + 0.3 * 0.1 * i, 0.3, 0.0)
            assert r.status != INVALID_INPUT
        tau_lo, tau_hi, k_lo, k_hi = f.parameter_box()
        assert tau_lo <= 0.1 <= tau_hi and k_lo <= 1.4 <= k_hi and not f.model_falsified


def test_plants_inside_the_prior_are_never_flagged():
    rng = np.random.default_rng(8)
    for i in range(100):
        # the prior's own corners are the hardest case for rounding
        tau = rng.choice([0.05, 0.5, rng.uniform(0.05, 0.5)])
        k = rng.choice([0.8, 2.0, rng.uniform(0.8, 2.0)])
        sc = random_scenario(rng, i, braking=i % 2 == 1).replace(tau_hat=tau, k_hat=k)
        tr = simulate(sc, mode="adaptive")
        assert not tr.falsified and not np.any(tr.status == INVALID_INPUT), (tau, k)


def run(f, tau, k, v, n, p=0.0, p_f=6.0, v_f=0.3, applied=None):
    """``n`` ticks of the exact plant (no noise) under ``f``; ``applied(u)`` what the plant gets."""
    for i in range(n):
        r = f.step(0.1 * i, p, v, p_f + v_f * 0.1 * i, v_f, 0.0)
        u = r.u if applied is None else applied(r.u)
        p, v = zoh_step(p, v, u, 0.1, tau, k)
    return p, v


def test_parameter_box_reset_keeps_and_reset_model_forgets():
    f = CruiseFilter(BASE, mode="adaptive")
    assert f.parameter_box() == (0.05, 0.5, 0.8, 2.0)
    assert not f.model_falsified
    f.reset(0.5)
    run(f, 0.1, 1.4, 0.5, 40)
    learned = f.parameter_box()
    assert learned[0] <= 0.1 <= learned[1] and learned[2] <= 1.4 <= learned[3]
    assert learned[1] - learned[0] < 0.3 and learned[3] - learned[2] < 0.05
    tau_est, k_est = f.model_estimate()
    assert learned[0] <= tau_est <= learned[1] and learned[2] <= k_est <= learned[3]
    f.reset(0.2)
    assert f.parameter_box() == learned  # re-arming keeps what was learned
    f.reset_model()
    assert f.parameter_box() == (0.05, 0.5, 0.8, 2.0)
    # the other modes report the box their rows use
    assert CruiseFilter(BASE, mode="robust").parameter_box() == (0.05, 0.5, 0.8, 2.0)
    assert CruiseFilter(BASE, mode="hocbf").parameter_box() == (0.3, 0.3, 1.2, 1.2)
    assert not CruiseFilter(BASE, mode="hocbf").model_falsified


def test_falsified_returns_the_fallback_until_reset_model():
    f = CruiseFilter(BASE.replace(v_noise_bound=0.0, p_noise_bound=0.0), mode="adaptive")
    f.reset(0.5)
    run(f, 0.1, 3.0, 0.5, 10)
    assert f.model_falsified
    r = f.step(1.0, 0.0, 0.5, 4.0, 0.3, 0.0)
    assert (r.u, r.u_nom, r.status, r.c, r.c_dot, r.slack) == (0.0, 0.0, INVALID_INPUT, 0.0, 0.0, 0.0)
    f.reset(0.5)
    assert f.model_falsified  # re-arming does not clear it
    f.reset_model()
    assert not f.model_falsified
    assert f.step(0.0, 0.0, 0.5, 4.0, 0.3, 0.0).status == OPTIMAL


def test_the_command_actually_applied_feeds_the_estimator():
    exact = BASE.replace(v_noise_bound=0.0, p_noise_bound=0.0)
    offset = lambda u: u + 0.05  # noqa: E731 (the robot applies something else)
    ignored = CruiseFilter(exact, mode="adaptive")
    run(ignored, 0.2, 1.1, 0.5, 30, applied=offset)
    assert ignored.model_falsified  # it learned from the wrong command
    told = CruiseFilter(exact, mode="adaptive")
    p, v = 0.0, 0.5
    for i in range(30):
        r = told.step(0.1 * i, p, v, 6.0 + 0.03 * i, 0.3, 0.0)
        told.record_applied(offset(r.u))
        p, v = zoh_step(p, v, offset(r.u), 0.1, 0.2, 1.1)
    assert not told.model_falsified
    tau_lo, tau_hi, k_lo, k_hi = told.parameter_box()
    assert tau_lo <= 0.2 <= tau_hi and k_lo <= 1.1 <= k_hi and k_hi - k_lo < 1e-6


def test_an_invalid_tick_drops_the_sample_in_progress():
    """The hold after an invalid tick does not pair with the speed before it: pairing it would
    falsify a correct model (noise-free data, two holds seen as one)."""
    f = CruiseFilter(BASE.replace(v_noise_bound=0.0, p_noise_bound=0.0), mode="adaptive")
    tau, k = 0.1, 1.4
    p, v = 0.0, 0.5
    for i in range(6):
        nan = i == 3
        r = f.step(0.1 * i, p, math.nan if nan else v, 6.0, 0.3, 0.0)
        assert (r.status == INVALID_INPUT) == nan
        p, v = zoh_step(p, v, r.u, 0.1, tau, k)
    assert not f.model_falsified


def test_osqp_backend_learns_the_same():
    sc = PAPER.replace(params=BASE, v_noise=0.002, p_noise=0.002, seed=3, front=FrontCar(p0=4.0, v0=0.2))
    a = simulate(sc, mode="adaptive")
    b = simulate(sc, mode="adaptive", backend="osqp")
    np.testing.assert_allclose(b.u, a.u, atol=1e-6)
    np.testing.assert_allclose(b.box, a.box, rtol=1e-6)


def test_noise_in_simulate_is_bounded_uniform_and_seeded():
    sc = PAPER.replace(v_noise=0.003, p_noise=0.002, seed=4)
    a, b = simulate(sc), simulate(sc)
    np.testing.assert_array_equal(a.v_meas, b.v_meas)
    n_v, n_p = a.v_meas - a.v, a.p_meas - a.p
    assert np.max(np.abs(n_v)) <= 0.003 and np.max(np.abs(n_p)) <= 0.002
    assert np.max(np.abs(n_v)) > 0.0027 and np.min(n_v) < -0.0027  # spread over the whole interval
    other = simulate(sc.replace(seed=5))
    assert not np.array_equal(other.v_meas, a.v_meas)
    clean = simulate(PAPER)
    np.testing.assert_array_equal(clean.v_meas, clean.v)


def test_bad_values_name_the_field():
    for name, bad in [("v_noise_bound", -0.1), ("p_noise_bound", math.nan), ("sampling", "discrete")]:
        with pytest.raises(ValueError, match=name):
            CruiseParams(**{name: bad})
    for name, bad in [("v_noise", -1.0), ("p_noise", math.inf), ("seed", 1.5)]:
        with pytest.raises(ValueError, match=name):
            Scenario(**{name: bad})
    with pytest.raises(ValueError, match="mode"):
        CruiseFilter(BASE, mode="learning")
