"""Exact sampled-data rows and measurement-noise bounds (docs/design.md, sections 4 and 5).

The claim under test: whenever the rows are feasible (status OPTIMAL), for
every plant of the box, ``c <= 0`` at the next sample *and at every instant of
the hold*, with any gain, for the worst measured state within the noise
bounds, provided the lead-compensated ``H = c + tau*xi*(v - v_f)`` of the
true plant is ``<= 0`` at the tick and the front's acceleration over the hold
is at least the measured ``a_f``.
"""

import math

import numpy as np
import pytest

from safefilter import PAPER, CruiseFilter
from safefilter.core import OPTIMAL
from safefilter.cruise.plant import zoh_step

BOX = (0.05, 0.5, 0.8, 2.0)
BASE = PAPER.params.replace(tau_lo=BOX[0], tau_hi=BOX[1], k_lo=BOX[2], k_hi=BOX[3], u_min=0.0, u_max=0.4,
                            sampling="exact")
DENSE = np.linspace(0.0, 1.0, 201)[1:]  # fractions of the hold, the next sample included


def random_case(rng, params, w_v=0.0, w_p=0.0):
    """A plant of the box, a true state with c <= 0 and H <= 0 near the boundary, and its measurement."""
    tau_lo, tau_hi, k_lo, k_hi = params.tau_lo, params.tau_hi, params.k_lo, params.k_hi
    pick = rng.integers(3)
    tau = [tau_lo, tau_hi, rng.uniform(tau_lo, tau_hi)][pick]
    k = [k_lo, k_hi, rng.uniform(k_lo, k_hi)][rng.integers(3)]
    xi, delta = params.xi, params.delta
    c0 = -rng.uniform(0.0, 0.05) * rng.choice([0.0, 1.0, 10.0])
    v_f = rng.uniform(0.0, 0.4)
    a_f = rng.choice([0.0, rng.uniform(-0.5, 0.5), -rng.uniform(0.5, 5.0)])
    # H = c + tau*xi*(v - v_f) <= 0, often close to 0
    dv_max = -c0 / (tau * xi)
    v = v_f + dv_max - rng.uniform(0.0, 0.3) * rng.choice([0.0, 0.1, 1.0])
    p_f = 3.0
    p = p_f - (delta - c0) / xi
    p_meas = p + rng.uniform(-w_p, w_p)
    v_meas = v + rng.uniform(-w_v, w_v)
    return tau, k, p, v, p_f, v_f, a_f, p_meas, v_meas


def true_c_and_H(params, tau, k, p, v, p_f, v_f, a_f, u, fractions=DENSE):
    sigma = fractions * params.dt
    pos, vel = zoh_step(p, v, u, sigma, tau, k)
    front_p = p_f + v_f * sigma + 0.5 * a_f * sigma ** 2
    front_v = v_f + a_f * sigma
    if a_f < 0.0:  # a braking car stops (its acceleration then rises to 0 >= a_f)
        t_stop = v_f / -a_f
        front_p = np.where(sigma > t_stop, p_f + 0.5 * v_f * t_stop, front_p)
        front_v = np.where(sigma > t_stop, 0.0, front_v)
    c = params.delta - params.xi * (front_p - pos)
    H = c + tau * params.xi * (vel - front_v)
    return c, H


@pytest.mark.parametrize("alpha1", [0.0, 0.3, 3.0, 1e3])
@pytest.mark.parametrize("noise", [(0.0, 0.0), (0.002, 0.002), (0.05, 0.02)])
def test_exact_rows_keep_c_nonpositive_at_and_between_samples(alpha1, noise):
    w_v, w_p = noise
    params = BASE.replace(alpha1=alpha1, v_noise_bound=w_v, p_noise_bound=w_p)
    gamma = -math.expm1(-alpha1 * params.dt)
    rng = np.random.default_rng(int(alpha1 * 7 + 1000 * w_v + 17))
    f = CruiseFilter(params, mode="robust")
    f.reset(0.3)
    feasible = binding = 0
    for _ in range(3000):
        tau, k, p, v, p_f, v_f, a_f, p_m, v_m = random_case(rng, params, w_v, w_p)
        u_cmd = rng.uniform(params.u_min, params.u_max)
        r = f.filter_command(u_cmd, p_m, v_m, p_f, v_f, a_f)
        if r.status != OPTIMAL:
            continue
        feasible += 1
        binding += r.u < u_cmd
        c, H = true_c_and_H(params, tau, k, p, v, p_f, v_f, a_f, r.u)
        c0 = params.delta - params.xi * (p_f - p)
        H0 = c0 + tau * params.xi * (v - v_f)
        scale = 1e-12 * (1.0 + abs(c0) + abs(H0))
        assert np.max(c) <= scale, (tau, k, p, v, v_f, a_f, r.u)
        assert H[-1] <= (1.0 - gamma) * H0 + scale, (tau, k, p, v, v_f, a_f, r.u)
    # the check bites: many cases feasible (braking fronts near the boundary are
    # often not), many of them cut by a row; fronts stopping inside the hold included
    assert feasible > 400 and binding > 300, (feasible, binding)


def test_worst_case_over_the_box_is_at_its_corners():
    """The exact row's residual is affine in (tau, k) for a fixed u: no plant inside the box
    needs a tighter bound than the four corners (docs/design.md, section 4)."""
    rng = np.random.default_rng(5)
    tau_lo, tau_hi, k_lo, k_hi = BOX
    taus = np.linspace(tau_lo, tau_hi, 41)
    ks = np.linspace(k_lo, k_hi, 41)
    T, K = np.meshgrid(taus, ks)
    p = BASE
    gamma_dt = -math.expm1(-p.alpha1 * p.dt) / p.dt
    for _ in range(200):
        u, c, v, v_f, a_f = rng.uniform(0, 0.4), rng.uniform(-1, 0), rng.uniform(0, 1), rng.uniform(0, 0.4), rng.uniform(-1, 1)

        def residual(tau, k):
            bound = p.xi * (v_f + tau * a_f) + p.xi * min(a_f, 0.0) * p.dt / 2 - gamma_dt * (c + tau * p.xi * (v - v_f))
            return p.xi * k * u - bound

        corners = max(residual(t, kk) for t in (tau_lo, tau_hi) for kk in (k_lo, k_hi))
        assert np.max(residual(T, K)) <= corners + 1e-12


def test_rows_are_the_filters_rows():
    """The kernel's exact rows, written out from docs/design.md section 4: u is the
    projection of u_cmd onto the corners' upper bounds."""
    rng = np.random.default_rng(9)
    params = BASE.replace(alpha1=0.7, v_noise_bound=0.003, p_noise_bound=0.004)
    f = CruiseFilter(params, mode="robust")
    f.reset(0.3)
    gamma_dt = -math.expm1(-0.7 * params.dt) / params.dt
    for _ in range(300):
        p, v, p_f, v_f, a_f = rng.uniform(0, 2), rng.uniform(0, 0.6), rng.uniform(2, 4), rng.uniform(0, 0.4), rng.uniform(-1, 1)
        u_cmd = rng.uniform(0.0, 0.4)
        r = f.filter_command(u_cmd, p, v, p_f, v_f, a_f)
        c = params.delta - params.xi * (p_f - p) + params.xi * 0.004
        bounds = []
        for tau in BOX[:2]:
            for k in BOX[2:]:
                H = c + tau * params.xi * (v + 0.003 - v_f)
                h = params.xi * (v_f + tau * a_f) + params.xi * min(a_f, 0.0) * params.dt / 2 - gamma_dt * H
                bounds.append(h / (params.xi * k))
        top = min(bounds)
        if top >= params.u_min:
            assert r.status == OPTIMAL
            assert r.u == pytest.approx(min(u_cmd, min(top, params.u_max)), abs=1e-13)
        else:
            assert r.u == params.u_min and r.slack > 0.0


def test_degenerate_box_is_the_model_row():
    p = BASE.replace(tau_lo=0.3, tau_hi=0.3, k_lo=1.2, k_hi=1.2)
    robust, hocbf = CruiseFilter(p, mode="robust"), CruiseFilter(p, mode="hocbf")
    robust.reset(0.5), hocbf.reset(0.5)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = (rng.uniform(0, 15), rng.uniform(0, 3), rng.uniform(0, 0.6), rng.uniform(2, 4), rng.uniform(0, 0.4),
             rng.uniform(-0.5, 0.5))
        assert robust.step(*x) == hocbf.step(*x)


@pytest.mark.parametrize("mode", ["hocbf", "robust"])
def test_continuous_rows_hold_for_every_state_within_the_noise_bounds(mode):
    """With noise bounds the continuous HOCBF row holds at the *true* state, whatever the
    noise within the bounds (docs/design.md, section 5)."""
    w_v, w_p = 0.01, 0.02
    params = PAPER.params.replace(tau_lo=0.1, tau_hi=0.4, k_lo=1.0, k_hi=1.5, u_min=-1.0, u_max=1.0,
                                  alpha1=1.5, alpha2=4.0, v_noise_bound=w_v, p_noise_bound=w_p)
    f = CruiseFilter(params, mode=mode)
    f.reset(0.3)
    rng = np.random.default_rng(3)
    k1, k0 = params.k1, params.k0
    corners = [(params.tau, params.k)] if mode == "hocbf" else [(t, k) for t in (0.1, 0.4) for k in (1.0, 1.5)]
    bites = 0
    for _ in range(2000):
        p, v, p_f, v_f, a_f = rng.uniform(0, 2), rng.uniform(0, 0.6), rng.uniform(2, 4), rng.uniform(0, 0.4), rng.uniform(-1, 1)
        n_p, n_v = rng.choice([-1.0, 1.0]) * w_p, rng.choice([-1.0, 1.0]) * w_v
        r = f.filter_command(rng.uniform(-1, 1), p + n_p, v + n_v, p_f, v_f, a_f)
        if r.status != OPTIMAL:
            continue
        c = params.delta - params.xi * (p_f - p)
        worst = max(params.xi * ((k * r.u - v) / tau - a_f) + k1 * params.xi * (v - v_f) + k0 * c for tau, k in corners)
        assert worst <= 1e-12
        bites += worst > -1e-3
    assert bites > 50
