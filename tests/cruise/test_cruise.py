"""The cruise-control safety filter: rows, modes, infeasibility, backends, bad input."""

import contextlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safefilter import PAPER, CruiseFilter, CruiseParams
from safefilter.core import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.cruise import tick as ck
from safefilter.cruise.filter import StepResult
from safefilter.cruise.presets import UnsafeModeWarning
from safefilter.cruise.pmp import u_receding, u_unconstrained

GAINS = PAPER.params.replace(alpha1=1.0, alpha2=0.5)
BOX = GAINS.replace(tau_lo=0.05, tau_hi=0.4, k_lo=1.0, k_hi=1.6)


def rows(p, tau, k, pos, v, p_f, v_f, a_f):
    """The HOCBF row for one (tau, k), written out from docs/design.md, section 3: g*u <= h."""
    c = p.delta - p.xi * (p_f - pos)
    k1, k0 = p.alpha1 + p.alpha2, p.alpha1 * p.alpha2
    return p.xi * k / tau, p.xi * (v / tau + a_f) - k1 * p.xi * (v - v_f) - k0 * c


def vertices(p, mode):
    if mode == "hocbf":
        return [(p.tau, p.k)]
    return [(t, k) for t in (p.tau_lo, p.tau_hi) for k in (p.k_lo, p.k_hi)]


def clamp(x, lo, hi):
    return min(max(x, lo), hi)


def random_states(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (
            rng.uniform(0.0, 20.0),  # s
            rng.uniform(-1.0, 5.0),  # p
            rng.uniform(-0.2, 1.0),  # v
            rng.uniform(0.0, 6.0),  # p_f
            rng.uniform(0.0, 0.6),  # v_f
            rng.uniform(-0.5, 0.5),  # a_f
        )


def test_zero_gains_on_the_boundary_give_the_paper_constrained_arc():
    p = PAPER.params.replace(u_min=-10.0, u_max=10.0)  # so that U does not cut the row
    f = CruiseFilter(p, mode="hocbf")
    f.reset(0.5)
    for v_f, a_f in [(0.1, 0.0), (0.3, -0.2), (0.25, 0.4)]:
        p_f = 2.0
        pos = p_f - p.delta / p.xi  # c = 0
        r = f.filter_command(10.0, pos, v_f, p_f, v_f, a_f)  # v = v_f: c' = 0
        assert r.c == pytest.approx(0.0, abs=1e-15) and r.c_dot == 0.0
        assert r.status == OPTIMAL
        assert r.u == pytest.approx((v_f + p.tau * a_f) / p.k, rel=1e-14)


@pytest.mark.parametrize("mode, params", [("hocbf", GAINS), ("robust", BOX), ("hocbf", GAINS.replace(nominal="receding"))])
def test_projection_is_exact_and_safe(mode, params):
    f = CruiseFilter(params, mode=mode)
    f.reset(0.5)
    n_relaxed = n_feasible = 0
    for s, pos, v, p_f, v_f, a_f in random_states(400, 1):
        r = f.step(s, pos, v, p_f, v_f, a_f)
        assert isinstance(r, StepResult)
        assert params.u_min <= r.u <= params.u_max
        if params.nominal == "receding":
            expect_nom = clamp(u_receding(s, v, params), params.u_min, params.u_max)
        else:
            expect_nom = clamp(u_unconstrained(s, 0.5, params), params.u_min, params.u_max)
        assert r.u_nom == pytest.approx(expect_nom, rel=1e-12)
        gh = [rows(params, t, k, pos, v, p_f, v_f, a_f) for t, k in vertices(params, mode)]
        upper = min(h / g for g, h in gh)
        if upper >= params.u_min:
            n_feasible += 1
            assert r.status == OPTIMAL and r.slack == 0.0
            for g, h in gh:
                assert g * r.u - h <= 1e-12 * max(1.0, abs(h), abs(g * r.u))
            # the projection onto an interval: u_nom clamped to [u_min, upper]
            assert r.u == pytest.approx(min(r.u_nom, upper), rel=1e-13)
        else:
            n_relaxed += 1
            assert r.status == RELAXED
            # every row is an upper bound on u: the least violation is at u_min
            assert r.u == params.u_min
            assert r.slack == pytest.approx(max(g * params.u_min - h for g, h in gh), rel=1e-12)
    assert n_feasible > 50 and n_relaxed > 50  # both branches exercised


def test_robust_rows_hold_for_every_plant_in_the_box():
    p = BOX
    f = CruiseFilter(p, mode="robust")
    f.reset(0.5)
    rng = np.random.default_rng(7)
    checked = 0
    for s, pos, v, p_f, v_f, a_f in random_states(300, 2):
        r = f.step(s, pos, v, p_f, v_f, a_f)
        if r.status != OPTIMAL:
            continue
        checked += 1
        for tau, k in zip(rng.uniform(p.tau_lo, p.tau_hi, 20), rng.uniform(p.k_lo, p.k_hi, 20)):
            g, h = rows(p, tau, k, pos, v, p_f, v_f, a_f)
            assert g * r.u - h <= 1e-12 * max(1.0, abs(h), abs(g * r.u))
    assert checked > 50
    # the box is wider than the model: robust is never less conservative than hocbf
    fh = CruiseFilter(p, mode="hocbf")
    fh.reset(0.5)
    for state in random_states(200, 3):
        assert f.step(*state).u <= fh.step(*state).u + 1e-15


def test_degenerate_box_is_hocbf():
    fr, fh = CruiseFilter(GAINS, mode="robust"), CruiseFilter(GAINS, mode="hocbf")
    fr.reset(0.5)
    fh.reset(0.5)
    for state in random_states(100, 4):
        assert fr.step(*state) == fh.step(*state)


def test_paper_numbers_at_steady_state_are_relaxed():
    """k_hat*u_min = 0.14 > v_f: at the plant's slowest speed the row cannot hold."""
    p = PAPER.params.replace(alpha1=1.0, alpha2=1.0)
    f = CruiseFilter(p, mode="hocbf")
    f.reset(0.5)
    v = PAPER.k_hat * p.u_min  # the plant's steady state at u_min
    v_f = PAPER.front.v0
    for gap_excess in [0.0, 0.2]:  # on the boundary and 0.2 m inside the unsafe set
        pos, p_f = 10.0 + gap_excess, 10.0 + p.delta / p.xi
        r = f.step(10.0, pos, v, p_f, v_f, 0.0)
        assert r.status == RELAXED and r.u == p.u_min
        c = gap_excess * p.xi
        # independent: c'' + k1 c' + k0 c at u_min under the model
        violation = p.xi * ((p.k * p.u_min - v) / p.tau) + 2.0 * p.xi * (v - v_f) + 1.0 * c
        assert violation > 0
        assert r.slack == pytest.approx(violation, rel=1e-12)
        assert r.c == pytest.approx(c, abs=1e-14)


def test_paper_mode_latch():
    p = PAPER.params
    f = CruiseFilter(p, mode="paper")
    f.reset(0.5)
    # far from the front car: the unconstrained arc, clamped
    for s in [0.0, 1.0, 2.0]:
        r = f.step(s, 0.5 * s, 0.5, 4.0 + 0.1 * s, 0.1, 0.0)
        assert r.u == clamp(u_unconstrained(s, 0.5, p), p.u_min, p.u_max) == r.u_nom
        assert r.status == OPTIMAL and r.slack == 0.0 and not f.latched
    # first tick with c >= 0: the constrained arc (0.1/1.2 < u_min: clamped, RELAXED)
    r = f.step(3.0, 3.0, 0.4, 4.0, 0.1, 0.0)
    assert r.c == pytest.approx(0.0) and f.latched
    arc = (0.1 + p.tau * 0.0) / p.k
    assert arc < p.u_min and r.u == p.u_min and r.status == RELAXED
    assert r.slack == pytest.approx(p.xi * (p.k * p.u_min - 0.1) / p.tau, rel=1e-12)
    # latched: stays on the constrained arc although c < 0 again
    r = f.step(4.0, 1.0, 0.4, 4.0, 0.5, 0.2)
    arc = (0.5 + p.tau * 0.2) / p.k
    assert r.c < 0 and r.u == pytest.approx(clamp(arc, p.u_min, p.u_max), rel=1e-15)
    assert r.status == OPTIMAL  # the arc is inside U: tangency holds
    # latched with a front car accelerating and an arc below U: the slack is the tangency
    # row's violation c'' = xi*((k*u - v_f)/tau - a_f) at u = u_min, a_f counted with its sign
    for a_f in (0.05, -0.05):
        r = f.step(5.0, 1.0, 0.4, 4.0, 0.05, a_f)
        assert (0.05 + p.tau * a_f) / p.k < p.u_min and r.u == p.u_min and r.status == RELAXED
        assert r.slack == pytest.approx(p.xi * ((p.k * p.u_min - 0.05) / p.tau - a_f), rel=1e-12)
    # reset clears the latch
    f.reset(0.5)
    assert not f.latched
    r = f.step(4.0, 1.0, 0.4, 4.0, 0.5, 0.2)
    assert r.u == clamp(u_unconstrained(4.0, 0.5, p), p.u_min, p.u_max)


def test_step_before_reset_arms_with_measured_v():
    a, b = CruiseFilter(GAINS), CruiseFilter(GAINS)
    assert not a.armed
    ra = a.step(2.0, 0.0, 0.3, 4.0, 0.1, 0.0)
    assert a.armed and a.v0 == pytest.approx(0.3)
    b.reset(0.3)
    assert ra == b.step(2.0, 0.0, 0.3, 4.0, 0.1, 0.0)


@pytest.mark.parametrize("mode", ["paper", "hocbf", "robust"])
def test_invalid_measurements_keep_the_state(mode):
    p = BOX
    f, ref = CruiseFilter(p, mode=mode), CruiseFilter(p, mode=mode)
    f.reset(0.45)
    ref.reset(0.45)
    seq = [(1.0, 0.0, 0.45, 4.0, 0.1, 0.0), (2.0, 3.2, 0.4, 4.0, 0.1, 0.0), (3.0, 2.0, 0.4, 4.5, 0.1, 0.0)]
    bad_values = [math.nan, math.inf, -math.inf]
    for i, state in enumerate(seq):
        for j in range(6):
            bad = list(state)
            bad[j] = bad_values[(i + j) % 3]
            r = f.step(*bad)
            assert r.status == INVALID_INPUT
            assert r.u == r.u_nom == p.u_min  # 0 is not in U = [0.1, 0.4]: the slowest command
            assert all(math.isfinite(x) for x in r)
        assert f.step(*state) == ref.step(*state)
    assert f.latched == ref.latched == (mode == "paper")


@pytest.mark.parametrize("backend", ["numba", "osqp"])
def test_non_numbers_are_invalid_input(backend):
    f = CruiseFilter(GAINS, backend=backend)
    f.reset(0.5)
    for bad in (None, "1.0", [1.0]):
        r = f.step(1.0, bad, 0.5, 4.0, 0.1, 0.0)
        assert r.status == INVALID_INPUT and r.u == GAINS.u_min
        assert f.filter_command(bad, 0.0, 0.5, 4.0, 0.1, 0.0).status == INVALID_INPUT
    assert f.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0).status == OPTIMAL


def test_a_type_error_from_numbers_is_a_bug_and_raises(monkeypatch):
    """Only non-numbers are bad input; a TypeError raised on numeric arguments (a bug in the
    compiled code, e.g. a wrong signature) must surface, not pass as INVALID_INPUT."""
    f = CruiseFilter(GAINS)
    f.reset(0.5)

    def broken(*args):
        raise TypeError("No matching definition for argument type(s)")

    monkeypatch.setattr(f, "_tick", broken)
    monkeypatch.setattr(f, "_tick_command", broken)
    with pytest.raises(TypeError):
        f.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
    with pytest.raises(TypeError):
        f.filter_command(np.float64(0.2), 0, 0.5, 4.0, 0.1, 0.0)
    # a non-number is still bad input, not an exception
    assert f.step(1.0, None, 0.5, 4.0, 0.1, 0.0).status == INVALID_INPUT


@pytest.mark.parametrize("mode", ["hocbf", "robust", "paper"])
def test_fallback_is_the_point_of_u_nearest_zero_when_u_lies_below_zero(mode):
    """U = [-0.4, -0.1] (reversing only): the fallback is u_max = -0.1, never 0, which is not in U."""
    f = CruiseFilter(BOX.replace(u_min=-0.4, u_max=-0.1), mode=mode)
    r = f.step(0.0, math.nan, 0.0, 0.0, 0.0, 0.0)
    assert r.status == INVALID_INPUT and r.u == r.u_nom == -0.1


def test_fallback_is_a_stop_when_admissible():
    f = CruiseFilter(GAINS.replace(u_min=-0.2, u_max=0.4))
    r = f.step(0.0, math.nan, 0.0, 0.0, 0.0, 0.0)
    assert r.status == INVALID_INPUT and r.u == 0.0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=6, max_size=6),
       st.sampled_from(["paper", "hocbf", "robust"]))
def test_never_nan_never_raises(values, mode):
    f = CruiseFilter(BOX, mode=mode)
    r = f.step(*values)
    assert all(math.isfinite(x) for x in r)
    assert BOX.u_min <= r.u <= BOX.u_max
    assert r.status in (OPTIMAL, RELAXED, INVALID_INPUT)
    if not all(math.isfinite(x) for x in values):
        assert r.status == INVALID_INPUT


def test_accepts_ints_and_numpy_scalars():
    f = CruiseFilter(GAINS)
    f.reset(0.5)
    r1 = f.step(1, 0, 1, 4, 0, 0)
    r2 = f.step(np.float64(1.0), np.float32(0.0), 1.0, 4.0, 0.0, np.int64(0))
    assert r1 == r2 and isinstance(r1.u, float)


@pytest.mark.parametrize("mode", sorted(ck.MODES))
def test_run_ticks_matches_step(mode):
    states = np.array(list(random_states(200, 5)))
    with pytest.warns(UnsafeModeWarning) if mode == "adaptive" else contextlib.nullcontext():
        f = CruiseFilter(BOX, mode=mode)  # adaptive with the continuous rows: reachable, with a warning
    f.reset(0.5)
    expect = [f.step(*row) for row in states]
    assert len({r.status for r in expect}) >= 2  # the sequence reaches more than one branch
    mem = ck.make_mem(BOX, ck.MODES[mode])
    ck.arm(mem, 0.5)
    work = np.zeros((3, ck.rows_of(ck.MODES[mode])))
    out_u = np.empty(len(states))
    out_status = np.empty(len(states), dtype=np.int64)
    cols = [np.ascontiguousarray(states[:, j]) for j in range(6)]
    worst = ck.run_ticks(mem, work, *cols, out_u, out_status)
    np.testing.assert_array_equal(out_u, [r.u for r in expect])
    np.testing.assert_array_equal(out_status, [r.status for r in expect])
    assert worst == max(r.slack for r in expect)


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="params"):
        CruiseFilter({"tau": 0.3})
    with pytest.raises(ValueError, match="mode"):
        CruiseFilter(PAPER.params, mode="cbf")
    with pytest.raises(ValueError, match="backend"):
        CruiseFilter(PAPER.params, backend="gurobi")
    with pytest.raises(ValueError, match="v0"):
        CruiseFilter(PAPER.params).reset(math.nan)
    with pytest.raises(ValueError, match="tau_lo"):
        CruiseParams(tau_lo=0.5, tau_hi=0.2)


@pytest.mark.parametrize("mode", ["hocbf", "robust"])
def test_osqp_backend_agrees(mode):
    """The OSQP backend against the compiled tick on the same states. Measured differences
    (150 states, both statuses): |du| <= 4.8e-13 and |dslack| <= 1.9e-12 (hocbf),
    5.1e-10 and 2.9e-9 (robust, RELAXED answers from OSQP's first-order stage 1): bounds
    ~10x above those. (``paper`` mode has no QP: both backends run the same compiled
    tick, so comparing them would compare a path with itself.)"""
    fn, fo = CruiseFilter(BOX, mode=mode), CruiseFilter(BOX, mode=mode, backend="osqp")
    fn.reset(0.5)
    fo.reset(0.5)
    tolerance_u, tolerance_slack = (5e-12, 2e-11) if mode == "hocbf" else (5e-9, 3e-8)
    statuses = set()
    for state in random_states(150, 6):
        rn, ro = fn.step(*state), fo.step(*state)
        assert ro.u == pytest.approx(rn.u, abs=tolerance_u)
        assert ro.status == rn.status
        statuses.add(rn.status)
        assert ro.u_nom == rn.u_nom and ro.c == rn.c and ro.c_dot == rn.c_dot
        assert ro.slack == pytest.approx(rn.slack, abs=tolerance_slack)
    assert statuses == {OPTIMAL, RELAXED}
    bad = fo.step(1.0, math.nan, 0.4, 4.0, 0.1, 0.0)
    assert bad.status == INVALID_INPUT and bad.u == BOX.u_min
