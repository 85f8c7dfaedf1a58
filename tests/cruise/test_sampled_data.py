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
from safefilter.core import INVALID_INPUT, OPTIMAL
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
    needs a tighter bound than the four corners (docs/design.md, section 4, Lemma 3).

    A check of the design's algebra only: it evaluates the formula and calls no package code, so
    no bug in the shipped rows can fail it. That the filters write those four corners' rows is
    test_adaptive_and_robust_rows_are_the_four_corners_of_the_box."""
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



def corner_rows(params, box, p, v, p_f, v_f, a_f):
    """The rows ``(g, h)`` of the four corners of ``box``, sorted, written out from docs/design.md
    (exact: sections 4.3-4.4; continuous: section 3; both tightened as in section 5)."""
    tau_lo, tau_hi, k_lo, k_hi = box
    xi, w_v, w_p = params.xi, params.v_noise_bound, params.p_noise_bound
    c = params.delta - xi * (p_f - p)
    rows = []
    for tau in (tau_lo, tau_hi):
        for k in (k_lo, k_hi):
            if params.sampling == "exact":
                gamma_dt = -math.expm1(-params.alpha1 * params.dt) / params.dt
                H_worst = c + xi * w_p + tau * xi * (v + w_v - v_f)
                g = xi * k
                h = xi * (v_f + tau * a_f) + xi * min(a_f, 0.0) * params.dt / 2 - gamma_dt * H_worst
            else:
                k1, k0 = params.k1, params.k0
                g = xi * k / tau
                h = (xi * (v / tau + a_f) - k1 * xi * (v - v_f) - k0 * c
                     - abs(xi / tau - k1 * xi) * w_v - k0 * xi * w_p)
            rows.append((g, h))
    return sorted(rows)


def filter_rows(f):
    """The rows of ``f``'s last tick as a sorted list of ``(g, h)`` (order is not part of the contract)."""
    g, h = f.rows
    return sorted(zip(g.tolist(), h.tolist()))


def assert_rows_close(got, expected):
    assert len(got) == len(expected) == 4
    for (g, h), (g_ref, h_ref) in zip(got, expected):
        assert g == pytest.approx(g_ref, rel=1e-13) and h == pytest.approx(h_ref, rel=1e-12, abs=1e-12), (got, expected)


# adaptive with the continuous rows has no guarantee and CruiseFilter warns about it; its rows are
# still the shipped code, checked here corner by corner like the exact ones
@pytest.mark.filterwarnings("ignore::safefilter.cruise.presets.UnsafeModeWarning")
@pytest.mark.parametrize("sampling", ["exact", "continuous"])
def test_adaptive_and_robust_rows_are_the_four_corners_of_the_box(sampling):
    """The adaptive mode's rows are, corner by corner, the rows of ``robust`` on the same box
    (``parameter_box()``), and both are the four corners' rows of docs/design.md evaluated here:
    on first ticks from random states (the prior box) and along a learning run (a shrunk box)."""
    params = BASE.replace(sampling=sampling, alpha1=0.7, alpha2=1.3, v_noise_bound=0.003, p_noise_bound=0.004,
                          tau_lo=0.1, tau_hi=0.4, k_lo=0.9, k_hi=1.6)
    rng = np.random.default_rng(21 if sampling == "exact" else 22)

    def state():
        return rng.uniform(0, 2), rng.uniform(0, 0.6), rng.uniform(2, 4), rng.uniform(0, 0.4), rng.uniform(-1, 1)

    def check(adaptive, x):
        box = adaptive.parameter_box()
        robust = CruiseFilter(params.replace(tau_lo=box[0], tau_hi=box[1], k_lo=box[2], k_hi=box[3]), mode="robust")
        robust.reset(0.3)
        r = robust.filter_command(0.2, *x)
        assert r.status != INVALID_INPUT
        rows = filter_rows(adaptive)
        assert rows == filter_rows(robust)  # the same expression on the same corners: bit for bit
        assert_rows_close(rows, corner_rows(params, box, *x))
        return box

    # first ticks: the box is the prior (rounded outwards by a few ulps)
    for _ in range(100):
        adaptive = CruiseFilter(params, mode="adaptive")
        adaptive.reset(0.3)
        x = state()
        assert adaptive.filter_command(rng.uniform(0.0, 0.4), *x).status != INVALID_INPUT
        box = check(adaptive, x)
        assert box == pytest.approx((0.1, 0.4, 0.9, 1.6), rel=1e-12)
    # a learning run on the plant (0.25, 1.1) with speed noise within the bound: the box shrinks
    adaptive = CruiseFilter(params, mode="adaptive")
    adaptive.reset(0.2)
    tau, k = 0.25, 1.1
    p_true, v_true = 0.0, 0.2
    for i in range(60):
        v_meas = v_true + rng.uniform(-0.003, 0.003)
        x = (p_true, v_meas, 3.0 + 0.1 * i * params.dt, 0.1, 0.0)
        r = adaptive.filter_command(0.1 + 0.3 * (i % 7) / 6, *x)
        assert r.status != INVALID_INPUT and not adaptive.model_falsified
        box = check(adaptive, x)
        p_true, v_true = zoh_step(p_true, v_true, r.u, params.dt, tau, k)
    assert box[1] - box[0] < 0.5 * (0.4 - 0.1) and box[3] - box[2] < 0.5 * (1.6 - 0.9), box
    assert box[0] <= tau <= box[1] and box[2] <= k <= box[3]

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
