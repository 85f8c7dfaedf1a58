"""Set-membership identification: the polygon against linear programs over the same slabs."""

import math

import numpy as np
import pytest
from scipy.optimize import linprog

from safefilter.cruise import estimation as est

DT = 0.1
PRIOR = (0.05, 0.5, 0.8, 2.0)


def ab_of(tau, k, dt=DT):
    a = math.exp(-dt / tau)
    return a, k * (1.0 - a)


def data(rng, tau, k, n, w, worst_case=False, u_range=(0.0, 0.4)):
    """``n`` samples of the exact ZOH map with uniform (or +-w extreme) speed noise."""
    a, b = ab_of(tau, k)
    v = np.empty(n + 1)
    v[0] = rng.uniform(0.0, 0.6)
    u = rng.uniform(*u_range, size=n)
    for i in range(n):
        v[i + 1] = a * v[i] + b * u[i]
    noise = w * (rng.choice([-1.0, 1.0], size=n + 1) if worst_case else rng.uniform(-1.0, 1.0, size=n + 1))
    meas = v + noise
    return meas[:-1], u, meas[1:]


def lp_rows(prior, v, u, v_next, w, dt=DT):
    """``A theta <= d`` for theta = (a, b): the prior quadrilateral and every slab."""
    tau_lo, tau_hi, k_lo, k_hi = prior
    a_lo, a_hi = math.exp(-dt / tau_lo), math.exp(-dt / tau_hi)
    rows = [([-1.0, 0.0], -a_lo), ([1.0, 0.0], a_hi), ([-k_lo, -1.0], -k_lo), ([k_hi, 1.0], k_hi)]
    for vi, ui, yi in zip(v, u, v_next):
        rows.append(([-(vi + w), -ui], w - yi))
        rows.append(([vi - w, ui], yi + w))
    A = np.array([r[0] for r in rows])
    d = np.array([r[1] for r in rows])
    return A, d


def lp_box(prior, v, u, v_next, w, dt=DT):
    """The reference (tau, k) box by linprog; None when the LP is infeasible.

    tau from min/max of a; k = b/(1 - a) by the Charnes-Cooper transform:
    y = t*theta, t = 1/(1 - a) > 0, so max k = max y_b s.t. A y <= d t, t - y_a = 1.
    """
    A, d = lp_rows(prior, v, u, v_next, w, dt)
    bounds = [(None, None)] * 2
    lo = linprog([1.0, 0.0], A_ub=A, b_ub=d, bounds=bounds, method="highs")
    if lo.status == 2:
        return None
    hi = linprog([-1.0, 0.0], A_ub=A, b_ub=d, bounds=bounds, method="highs")
    A_cc = np.column_stack((A, -d))  # [A, -d] [y; t] <= 0
    eq = np.array([[-1.0, 0.0, 1.0]])
    cc_bounds = [(None, None), (None, None), (0.0, None)]
    k_lo = linprog([0.0, 1.0, 0.0], A_ub=A_cc, b_ub=np.zeros(len(d)), A_eq=eq, b_eq=[1.0], bounds=cc_bounds,
                   method="highs")
    k_hi = linprog([0.0, -1.0, 0.0], A_ub=A_cc, b_ub=np.zeros(len(d)), A_eq=eq, b_eq=[1.0], bounds=cc_bounds,
                   method="highs")
    assert lo.status == hi.status == k_lo.status == k_hi.status == 0
    tau = lambda a: -dt / math.log(a)  # noqa: E731
    return tau(lo.x[0]), tau(hi.x[0]), k_lo.fun, -k_hi.fun


def inside(vertices, point, tol=0.0):
    """Point in the convex polygon (counter-clockwise vertices), within ``tol`` of each edge."""
    a, b = point
    n = len(vertices)
    for i in range(n):
        (ai, bi), (aj, bj) = vertices[i], vertices[(i + 1) % n]
        cross = (aj - ai) * (b - bi) - (bj - bi) * (a - ai)
        if cross < -tol * math.hypot(aj - ai, bj - bi):
            return False
    return True


def test_prior_box_maps_to_the_exact_quadrilateral():
    sm = est.SetMembership(DT, *PRIOR)
    tau_lo, tau_hi, k_lo, k_hi = PRIOR
    corners = [ab_of(tau_lo, k_lo), ab_of(tau_hi, k_lo), ab_of(tau_hi, k_hi), ab_of(tau_lo, k_hi)]
    np.testing.assert_allclose(sm.vertices, corners, rtol=0.0, atol=1e-13)  # inflated by 32 ulp
    assert sm.box == PRIOR  # the box of the unrestricted set is the prior, clipped exactly
    assert not sm.falsified and sm.n_samples == 0
    for corner in corners:
        assert inside(sm.vertices, corner)


@pytest.mark.parametrize("seed", range(40))
def test_box_matches_linear_programs_over_the_same_slabs(seed):
    rng = np.random.default_rng(seed)
    tau, k = rng.uniform(PRIOR[0], PRIOR[1]), rng.uniform(PRIOR[2], PRIOR[3])
    w = rng.choice([0.0, 0.002, 0.01])
    n = int(rng.integers(1, 40))
    v, u, v_next = data(rng, tau, k, n, w)
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w)
    assert sm.update_many(v, u, v_next)
    ref = lp_box(PRIOR, v, u, v_next, w)
    assert ref is not None
    ours = sm.box
    # ours is a superset by the rounding margin only; HiGHS solves to ~1e-9
    scale = np.array([1.0, 1.0, 1.0, 1.0]) * 1e-7
    np.testing.assert_allclose(ours, ref, rtol=0.0, atol=1e-7 * max(ref))
    assert ours[0] <= ref[0] + scale[0] and ours[1] >= ref[1] - scale[1]
    assert ours[2] <= ref[2] + scale[2] and ours[3] >= ref[3] - scale[3]
    assert ours[0] <= tau <= ours[1] and ours[2] <= k <= ours[3]


def test_true_plant_is_never_excluded_under_worst_case_noise():
    rng = np.random.default_rng(7)
    for trial in range(300):
        # plants on the prior's edges and corners as well as inside
        tau = rng.choice([PRIOR[0], PRIOR[1], rng.uniform(PRIOR[0], PRIOR[1])])
        k = rng.choice([PRIOR[2], PRIOR[3], rng.uniform(PRIOR[2], PRIOR[3])])
        w = rng.choice([0.0, 1e-6, 0.002])
        sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w)
        v, u, v_next = data(rng, tau, k, 200, w, worst_case=True)
        for i in range(len(v)):
            assert sm.update(v[i], u[i], v_next[i]), (trial, i, tau, k, w)
            assert inside(sm.vertices, ab_of(tau, k)), (trial, i, tau, k, w)
        tau_lo, tau_hi, k_lo, k_hi = sm.box
        assert tau_lo <= tau <= tau_hi and k_lo <= k <= k_hi, (trial, tau, k, sm.box)


def test_noise_free_data_pin_the_plant_and_the_estimate():
    rng = np.random.default_rng(3)
    for _ in range(20):
        tau, k = rng.uniform(PRIOR[0], PRIOR[1]), rng.uniform(PRIOR[2], PRIOR[3])
        sm = est.SetMembership(DT, *PRIOR)
        sm.update_many(*data(rng, tau, k, 30, 0.0))
        tau_lo, tau_hi, k_lo, k_hi = sm.box
        assert tau_hi - tau_lo < 1e-9 * tau and k_hi - k_lo < 1e-9 * k
        assert sm.estimate == pytest.approx((tau, k), rel=1e-9)


def test_estimate_is_least_squares_projected_into_the_set():
    rng = np.random.default_rng(11)
    tau, k, w = 0.1, 1.4, 0.002
    v, u, v_next = data(rng, tau, k, 80, w)
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w)
    sm.update_many(v, u, v_next)
    (a_ls, b_ls), *_ = np.linalg.lstsq(np.column_stack((v, u)), v_next, rcond=None)
    a, b = est.estimate_ab(sm.state)
    verts = sm.vertices
    if inside(verts, (a_ls, b_ls)):
        assert (a, b) == pytest.approx((a_ls, b_ls), rel=1e-9)
    else:  # on the boundary, and no vertex nearer to the LS point than it
        assert inside(verts, (a, b), tol=1e-12)
        assert math.hypot(a - a_ls, b - b_ls) <= np.min(np.hypot(verts[:, 0] - a_ls, verts[:, 1] - b_ls)) + 1e-15
    t_est, k_est = sm.estimate
    tau_lo, tau_hi, k_lo, k_hi = sm.box
    assert tau_lo <= t_est <= tau_hi and k_lo <= k_est <= k_hi
    assert t_est == pytest.approx(-DT / math.log(a)) and k_est == pytest.approx(b / (1.0 - a))


def test_constant_speed_leaves_the_estimate_in_the_set():
    # v = k*u at rest: one direction of theta is never excited, the LS system is singular
    sm = est.SetMembership(DT, *PRIOR)
    for _ in range(10):
        sm.update(0.28, 0.2, 0.28)
    t_est, k_est = sm.estimate
    tau_lo, tau_hi, k_lo, k_hi = sm.box
    assert tau_lo <= t_est <= tau_hi and k_lo <= k_est <= k_hi
    assert k_lo == pytest.approx(1.4, rel=1e-12) and k_hi == pytest.approx(1.4, rel=1e-12)
    assert (tau_lo, tau_hi) == PRIOR[:2]  # tau is not observable at steady state


@pytest.mark.parametrize("plant", [(0.1, 3.0), (2.0, 1.2), (0.02, 1.2), (0.3, 0.5)])
def test_plant_outside_the_prior_is_falsified_and_lp_agrees(plant):
    rng = np.random.default_rng(5)
    w = 0.002
    v, u, v_next = data(rng, *plant, 50, w)
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w)
    first_empty = None
    for i in range(len(v)):
        if not sm.update(v[i], u[i], v_next[i]):
            first_empty = i
            break
    assert first_empty is not None, plant
    assert sm.falsified and all(math.isnan(x) for x in sm.box + sm.estimate)
    assert lp_box(PRIOR, v[:first_empty + 1], u[:first_empty + 1], v_next[:first_empty + 1], w) is None
    if first_empty > 0:  # one sample earlier the set (ours and the LP's) was not empty
        assert lp_box(PRIOR, v[:first_empty], u[:first_empty], v_next[:first_empty], w) is not None
    assert not sm.update(v[0], u[0], v_next[0])  # stays falsified
    sm.reset()
    assert not sm.falsified and sm.box == PRIOR


def test_small_capacity_skips_cuts_but_keeps_the_plant():
    rng = np.random.default_rng(2)
    tau, k, w = 0.2, 1.1, 0.002
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w, capacity=4)
    v, u, v_next = data(rng, tau, k, 100, w, worst_case=True)
    for i in range(len(v)):
        assert sm.update(v[i], u[i], v_next[i])
        assert inside(sm.vertices, ab_of(tau, k))
    assert sm.skipped > 0 and len(sm.vertices) <= 4


def test_degenerate_prior_is_a_point_that_holds_or_is_falsified():
    rng = np.random.default_rng(4)
    sm = est.SetMembership(DT, 0.1, 0.1, 1.4, 1.4, v_noise_bound=0.001)
    assert sm.update_many(*data(rng, 0.1, 1.4, 100, 0.001, worst_case=True))
    assert sm.box == (0.1, 0.1, 1.4, 1.4)
    assert not sm.update_many(*data(rng, 0.1, 1.45, 100, 0.001))


def test_bad_values_change_nothing_and_bad_arguments_raise():
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=0.002)
    before = sm.state.copy()
    for bad in [(math.nan, 0.1, 0.2), (0.1, math.inf, 0.2), (0.1, 0.1, -math.inf)]:
        assert sm.update(*bad)
    assert est.update(sm.state, 0.1, 0.1, 0.2, -1.0)
    np.testing.assert_array_equal(sm.state, before)
    for name, args in [("dt", (0.0, *PRIOR)), ("tau_lo", (DT, -1.0, 0.5, 0.8, 2.0)),
                       ("k_hi", (DT, 0.05, 0.5, 0.8, math.nan)), ("tau_lo", (DT, 0.6, 0.5, 0.8, 2.0)),
                       ("k_lo", (DT, 0.05, 0.5, 2.5, 2.0)), ("tau_hi", (DT, 0.05, True, 0.8, 2.0))]:
        with pytest.raises(ValueError, match=name):
            est.new_state(*args)
    with pytest.raises(ValueError, match="v_noise_bound"):
        est.SetMembership(DT, *PRIOR, v_noise_bound=-0.1)


@pytest.mark.parametrize("outlier", [1e300, 50.0, -3.0, 0.9])
def test_confirm_drops_an_outlier_keeps_the_set_and_the_plant(outlier):
    """With ``confirm = 3`` a speed no plant of the set explains is dropped: the polygon is
    restored bit for bit, the sample counted, and learning goes on (the plant stays inside)."""
    rng = np.random.default_rng(11)
    tau, k, w = 0.2, 1.1, 0.002
    v, u, v_next = data(rng, tau, k, 60, w)
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w, confirm=3)
    for i in range(30):
        assert sm.update(v[i], u[i], v_next[i])
    before = sm.vertices, sm.box, sm.estimate, sm.n_samples
    assert sm.update(v[30], u[30], outlier)  # not falsified
    assert est.last_rejected(sm.state) and sm.rejected == 1 and not sm.falsified
    np.testing.assert_array_equal(sm.vertices, before[0])
    assert (sm.box, sm.estimate, sm.n_samples) == before[1:]
    for i in range(31, 60):
        assert sm.update(v[i], u[i], v_next[i]) and not est.last_rejected(sm.state)
    assert inside(sm.vertices, ab_of(tau, k)) and sm.rejected == 1
    # without the gate (confirm = 1, the default) the same outlier falsifies at once
    strict = est.SetMembership(DT, *PRIOR, v_noise_bound=w)
    strict.update_many(v[:30], u[:30], v_next[:30])
    assert not strict.update(v[30], u[30], outlier) and strict.falsified


def test_confirm_falsifies_on_the_nth_inconsistent_sample_unless_forgotten():
    """``confirm = 3``: three inconsistent samples falsify, wherever they fall, unless
    OUTLIER_MEMORY consistent samples came after the last one (then it is forgotten)."""
    rng = np.random.default_rng(12)
    w = 0.002
    memory = est.set_membership.OUTLIER_MEMORY
    v, u, v_next = data(rng, 0.2, 1.1, 40 + 2 * memory, w)
    sm = est.SetMembership(DT, *PRIOR, v_noise_bound=w, confirm=3)
    sm.update_many(v[:40], u[:40], v_next[:40])
    good = iter(range(40, len(v)))

    def consistent(count):
        for _ in range(count):
            i = next(good)
            assert sm.update(v[i], u[i], v_next[i]) and not est.last_rejected(sm.state)

    assert sm.update(0.3, 0.2, 5.0) and sm.update(0.3, 0.2, 5.0)
    consistent(memory)  # long enough: both forgotten
    assert sm.update(0.3, 0.2, 5.0) and sm.update(0.3, 0.2, 5.0) and sm.rejected == 4
    consistent(memory - 1)  # one short: still remembered
    assert not sm.update(0.3, 0.2, 5.0)
    assert sm.falsified and sm.rejected == 5 and all(math.isnan(x) for x in sm.box)
    sm.reset()
    assert not sm.falsified and sm.rejected == 0 and sm.box == PRIOR
    with pytest.raises(ValueError, match="confirm"):
        est.SetMembership(DT, *PRIOR, confirm=0)
