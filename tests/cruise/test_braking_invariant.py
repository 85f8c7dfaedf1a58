"""The braking invariant of the exact rows (``CruiseParams.invariant="braking"``, docs/design.md 4.7).

The claims under test:

- the compiled bound (:mod:`safefilter.cruise.braking`) is the Python prototype's
  (``tests/cruise/predictive_oracle.py``, :func:`braking_bound`) to rounding, on the safe side, and
  the excess evaluated at it is below the margin (the step-down that makes it safe against
  its own rounding);
- it covers every plant of the box: for plants on a grid of random boxes and true states
  anywhere within the noise bounds of the measurement, "``u_bar`` for one hold, then ``u_min``"
  keeps ``c <= 0`` (sampled densely over the hold and the tail);
- in closed loop on plants of the random family with noise, with the ego pushing ``u_max`` (the
  row does all the work) and with the predictive plan, the true ``c <= 0`` at the samples and at
  19 points inside every hold, the plant inside the box the rows use, in the three modes;
- where the assumptions fail (a braking front, ``k*u_min >= v_f``, values too large) the tick
  uses the lag rows (the same answer as ``invariant="lag"``) and counts it; bad input gives the
  fallback with ``INVALID_INPUT``, never NaN, never an exception.
"""

import math

import numpy as np
import pytest

from safefilter import CruiseFilter
from safefilter.cruise import braking
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.ros.config import NodeConfig
from safefilter.cruise.params import CruiseParams, FrontCar
from safefilter.cruise.plant import front_state, zoh_step
from safefilter.tools.study import StudyConfig, draw_scenario

from tests.cruise import predictive_oracle as prototype

CONFIG = StudyConfig(plants=40, seed=3, v_noise=0.002, p_noise=0.002, modes=("adaptive",), nominals=("predictive",),
                     params=CruiseParams().replace(**prototype.BEST, invariant="braking"))
PARAMS = CONFIG.controller_params("predictive")  # U = [0, 0.4], the prior box, noise bounds 2 mm, 2 mm/s
HOLD_POINTS = 19


def _random_box(rng):
    tau_lo, tau_hi = np.sort(rng.uniform(0.05, 0.5, 2))
    k_lo, k_hi = np.sort(rng.uniform(0.8, 2.0, 2))
    if rng.random() < 0.2:  # a degenerate box (a known plant), as hocbf passes it
        tau_lo, k_lo = tau_hi, k_hi
    return float(tau_lo), float(tau_hi), float(k_lo), float(k_hi)


def _random_state(rng):
    """A worst measured state: c in [-1, 0] (often near the line), v in [0, 0.8], v_f in [0.05, 0.3]."""
    c = -rng.uniform(0.0, 1.0) * rng.choice([1.0, 0.1, 0.01])
    return float(c), float(rng.uniform(0.0, 0.8)), float(rng.uniform(0.05, 0.3))


def _compiled(c, v, v_f, box, params=PARAMS):
    return braking.bound(c, v, v_f, *box, params.dt, params.xi, params.u_min, params.u_max)


@pytest.mark.parametrize("u_min", [0.0, 0.05])
def test_compiled_bound_is_the_prototypes_on_the_safe_side(u_min):
    params = PARAMS.replace(u_min=u_min)
    rng = np.random.default_rng(11)
    interior = 0
    for _ in range(3000):
        box = _random_box(rng)
        c, v, v_f = _random_state(rng)
        if box[3] * u_min >= v_f:  # no backup below the front's speed: the tick's lag rows (tested below)
            continue
        u_c, code = _compiled(c, v, v_f, box, params)
        u_p = prototype.braking_bound(c, v, v_f, box, params)
        assert code in (braking.BOUND_OK, braking.BOUND_BACKUP)
        # on the safe side of the prototype, within what the margin costs
        assert u_c <= u_p + 1e-15
        if code == braking.BOUND_OK:
            assert u_c >= u_p - 1e-6, (c, v, v_f, box)
            # the prototype's own excess at the compiled bound: safe
            assert prototype.braking_excess(u_c, c, v, v_f, box, params) <= 0.0
            # the step-down: the compiled excess at the returned point is below -margin
            margin = braking.braking_margin(c, v, v_f, box[1], box[3], params.dt, params.xi, params.u_min,
                                            params.u_max)
            assert margin > 0.0
            assert braking.braking_excess(u_c, c, v, v_f, *box, params.dt, params.xi, params.u_min) <= -margin
            if params.u_min < u_c < params.u_max:
                interior += 1
        else:
            # not even u_min is shown in the invariant: the prototype answers u_min, the row asks less
            assert u_p == params.u_min
            assert prototype.braking_excess(params.u_min, c, v, v_f, box, params) > -1e-9
    assert interior > 400  # the comparison covers the bisection, not only the ends of U


def _largest_c_true(u, c, v, v_f, tau, k, params, hold_points=200, tail=20.0, tail_points=4000):
    """The largest true c along "u for one hold, then u_min" of the plant (tau, k), sampled densely."""
    dt, xi, u_b = params.dt, params.xi, params.u_min
    t = np.linspace(0.0, dt, hold_points)
    hold = c + xi * (k * u * t - tau * np.expm1(-t / tau) * (v - k * u) - v_f * t)
    c1 = hold[-1]
    v1 = k * u + (v - k * u) * math.exp(-dt / tau)
    s = np.linspace(0.0, tail, tail_points)
    after = c1 + xi * (k * u_b * s - tau * np.expm1(-s / tau) * (v1 - k * u_b) - v_f * s)
    return max(float(hold.max()), float(after.max()))


@pytest.mark.parametrize("u_min", [0.0, 0.05])
def test_compiled_bound_covers_every_plant_of_the_box_and_the_noise(u_min):
    """u_bar from the worst measured state keeps c <= 0 for every plant of a 5 x 5 grid of the box and
    true states anywhere within the noise bounds of the measurement (corners of the noise box included)."""
    params = PARAMS.replace(u_min=u_min)
    rng = np.random.default_rng(5)
    w_p, w_v, xi = params.p_noise_bound, params.v_noise_bound, params.xi
    checked = tight = 0
    for _ in range(200):
        box = _random_box(rng)
        c_m, v_m, v_f = _random_state(rng)
        if box[3] * u_min >= v_f:
            continue
        u_bar, code = _compiled(c_m + xi * w_p, v_m + w_v, v_f, box, params)
        if code != braking.BOUND_OK:
            continue
        for tau in np.linspace(box[0], box[1], 5):
            for k in np.linspace(box[2], box[3], 5):
                for n_p, n_v in ((1.0, 1.0), (-1.0, -1.0), tuple(rng.uniform(-1.0, 1.0, 2))):
                    c_true = c_m + xi * w_p * n_p
                    v_true = v_m + w_v * n_v
                    largest = _largest_c_true(u_bar, c_true, v_true, v_f, tau, k, params)
                    assert largest <= 1e-12, (box, c_m, v_m, v_f, tau, k, u_bar)
                    checked += 1
                    tight += largest > -0.01
    assert checked > 80 * 25 * 3
    assert tight > 100  # states near the edge of the invariant are among them


def _closed_loop(scenario, params, mode, command=None):
    """One run with true in-hold checks: ``(largest true c, J, statuses, filter, ticks the row changed u)``."""
    dt, n, xi = params.dt, int(round(params.T / params.dt)), params.xi
    tau, k = scenario.tau_hat, scenario.k_hat
    filt = CruiseFilter(params, mode=mode)
    filt.reset(v0=scenario.v0)
    rng = np.random.default_rng(scenario.seed)
    n_p = rng.uniform(-1.0, 1.0, n + 1) * params.p_noise_bound
    n_v = rng.uniform(-1.0, 1.0, n + 1) * params.v_noise_bound
    inside = np.arange(1, HOLD_POINTS + 1) / (HOLD_POINTS + 1) * dt
    p, v, cost, worst, statuses, braked = scenario.p0, scenario.v0, 0.0, -math.inf, [], 0
    for i in range(n):
        p_f, v_f, a_f = front_state(scenario.front, i * dt)
        meas = (p + n_p[i], v + n_v[i], p_f, v_f, a_f)
        r = filt.step(i * dt, *meas) if command is None else filt.filter_command(command, *meas)
        tau_lo, tau_hi, k_lo, k_hi = filt.parameter_box()
        assert tau_lo <= tau <= tau_hi and k_lo <= k <= k_hi  # the plant is in the box the rows used
        assert math.isfinite(r.u) and params.u_min <= r.u <= params.u_max
        statuses.append(r.status)
        braked += r.u < r.u_nom
        u = r.u
        p_in = p + k * u * inside - tau * np.expm1(-inside / tau) * (v - k * u)
        front_in = p_f + v_f * inside + 0.5 * a_f * inside**2
        worst = max(worst, params.delta - xi * (p_f - p), float(np.max(params.delta - xi * (front_in - p_in))))
        cost += prototype.step_cost(v, u, dt, tau, k, params.q, params.r, params.v_ref)
        p, v = zoh_step(p, v, u, dt, tau, k)
    p_f, _, _ = front_state(scenario.front, n * dt)
    worst = max(worst, params.delta - xi * (p_f - p))
    return worst, cost + params.h * (v - params.v_ref) ** 2, statuses, filt, braked


@pytest.mark.parametrize("mode", ["adaptive", "robust", "hocbf"])
@pytest.mark.parametrize("command", [None, "u_max"])
def test_closed_loop_keeps_the_gap_inside_every_hold(mode, command):
    """40 plants of the family, noise 2 mm and 2 mm/s; hocbf on the plant itself (a degenerate box),
    robust on the prior box, adaptive learning it; the plan, or the ego pushing u_max throughout."""
    largest, braked_runs = -math.inf, 0
    for i in range(CONFIG.plants):
        scenario = draw_scenario(CONFIG, i)
        params = PARAMS if mode != "hocbf" else PARAMS.replace(tau=scenario.tau_hat, k=scenario.k_hat,
                                                               tau_lo=None, tau_hi=None, k_lo=None, k_hi=None)
        u_cmd = None if command is None else params.u_max
        worst, _, statuses, filt, braked = _closed_loop(scenario, params, mode, u_cmd)
        assert worst <= 0.0, (mode, command, i, worst)
        assert INVALID_INPUT not in statuses
        assert filt.braking_fallbacks == 0 and filt.braking_row in ("bound", "backup")
        largest = max(largest, worst)
        braked_runs += braked > 0
    if command is not None:
        # pushing u_max the ego rides the edge of the invariant: the row decides, and it is tight
        # (a few fronts are too far and fast to be reached in T)
        assert braked_runs >= 0.75 * CONFIG.plants and largest > -0.01
    else:
        assert largest > -0.05


def test_braking_invariant_costs_less_than_the_lag_rows():
    """The option changes the loop (the test above is not about the lag rows): on 10 plants the
    braking invariant's cost is below the lag rows' in the median, and never far above."""
    ratios = []
    for i in range(10):
        scenario = draw_scenario(CONFIG, i)
        _, J_braking, _, _, _ = _closed_loop(scenario, PARAMS, "adaptive")
        _, J_lag, _, _, _ = _closed_loop(scenario, PARAMS.replace(invariant="lag"), "adaptive")
        ratios.append(J_braking / J_lag)
    assert np.median(ratios) < 0.99
    assert max(ratios) < 1.05


def _same_answer(params, mode, state):
    """One tick filtering ``u_max`` from ``state = (p, v, p_f, v_f, a_f)`` with the braking invariant and
    with the lag rows: ``(braking filter, its result, the lag rows' result)``."""
    braked, lag = CruiseFilter(params, mode=mode), CruiseFilter(params.replace(invariant="lag"), mode=mode)
    for f in (braked, lag):
        f.reset(v0=state[1])
    return braked, braked.filter_command(params.u_max, *state), lag.filter_command(params.u_max, *state)


@pytest.mark.parametrize("mode", ["adaptive", "robust", "hocbf"])
def test_a_braking_front_falls_back_to_the_lag_rows(mode):
    # the ego closing in on a front braking at 0.5 m/s^2, near the line (c = -0.1 m)
    state = (0.0, 0.45, 1.1, 0.2, -0.5)
    filt, got, lag = _same_answer(PARAMS, mode, state)
    assert got == lag
    assert filt.braking_row == "lag" and filt.braking_fallbacks == 1
    # the same state with the front at a constant speed: the braking row, a different answer
    filt, got, lag = _same_answer(PARAMS, mode, state[:4] + (0.0,))
    assert filt.braking_row == "bound" and filt.braking_fallbacks == 0
    assert got.u > lag.u
    # an accelerating front keeps at least its speed: the braking row (a_f dropped, on the safe side)
    filt, got, _ = _same_answer(PARAMS, mode, state[:4] + (0.3,))
    assert filt.braking_row == "bound" and filt.braking_fallbacks == 0


@pytest.mark.parametrize("mode", ["adaptive", "robust", "hocbf"])
def test_no_backup_below_the_front_speed_falls_back_to_the_lag_rows(mode):
    """k*u_min >= v_f for a plant of the box: holding u_min does not stop the ego closing in, the
    invariant is empty; the lag rows (the paper's numbers: u_min = 0.1, k up to 2, v_f = 0.1)."""
    params = PARAMS.replace(u_min=0.1)
    filt, got, lag = _same_answer(params, mode, (0.0, 0.3, 1.5, 0.1, 0.0))
    assert got == lag
    assert filt.braking_row == "lag" and filt.braking_fallbacks == 1
    # a faster front (0.25 > k_hi*u_min = 0.2; hocbf's k is 1.2): the braking row again
    filt, got, lag = _same_answer(params, mode, (0.0, 0.35, 1.05, 0.25, 0.0))
    assert filt.braking_row == "bound" and filt.braking_fallbacks == 0
    assert got.u > lag.u


def test_a_state_outside_the_invariant_gets_the_backup_relaxed():
    """On the line closing in fast, no u keeps c <= 0: u_min (the backup), RELAXED, the excess as slack."""
    filt = CruiseFilter(PARAMS, mode="robust")
    r = filt.step(0.0, 0.0, 0.6, 1.0, 0.1, 0.0)  # c = 0, v - v_f = 0.5
    assert r.status == RELAXED and r.u == PARAMS.u_min
    assert filt.braking_row == "backup"
    excess = braking.braking_excess(PARAMS.u_min, r.c + PARAMS.xi * PARAMS.p_noise_bound,
                                    0.6 + PARAMS.v_noise_bound, 0.1, PARAMS.tau_lo, PARAMS.tau_hi, PARAMS.k_lo,
                                    PARAMS.k_hi, PARAMS.dt, PARAMS.xi, PARAMS.u_min)
    assert excess > 0.0 and r.slack == pytest.approx(excess, rel=1e-12)


@pytest.mark.parametrize("mode", ["adaptive", "robust", "hocbf"])
@pytest.mark.parametrize("bad", [
    (0.0, math.nan, 0.3, 3.0, 0.1, 0.0),
    (0.0, 0.0, math.inf, 3.0, 0.1, 0.0),
    (0.0, 0.0, 0.3, 3.0, math.nan, 0.0),
    (0.0, 0.0, 0.3, 3.0, 0.1, -math.inf),
    (0.0, 0.0, 1e300, 3.0, 0.1, 0.0),  # finite, but the rows overflow
    (0.0, -1e300, 0.3, 3.0, 0.1, 0.0),
    (0.0, 0.0, 0.3, 3.0, 1e300, 0.0),
    (0.0, 0.0, 0.3, 3.0, 0.1, 1e300),
    (0.0, 0.0, 0.3, 3.0, -1e300, 0.0),
])
def test_bad_input_gives_the_fallback_never_nan(mode, bad):
    filt = CruiseFilter(PARAMS, mode=mode)
    filt.reset(v0=0.3)
    r = filt.step(*bad)
    assert all(math.isfinite(x) for x in r)
    assert r.status in (OPTIMAL, RELAXED, INVALID_INPUT)
    if r.status == INVALID_INPUT:
        assert r.u == PARAMS.u_min  # the point of U nearest zero
    else:
        assert PARAMS.u_min <= r.u <= PARAMS.u_max
    # and the next valid tick is the one of a fresh filter (the state survived)
    good = (0.1, 0.0, 0.3, 3.0, 0.1, 0.0)
    fresh = CruiseFilter(PARAMS, mode=mode)
    fresh.reset(v0=0.3)
    if r.status == INVALID_INPUT:
        assert filt.step(*good).u == fresh.step(*good).u


def test_the_option_is_validated_and_reaches_the_node_config():
    with pytest.raises(ValueError, match="invariant"):
        CruiseParams(invariant="braking")  # sampling continuous
    with pytest.raises(ValueError, match="invariant"):
        CruiseParams(sampling="exact", invariant="brake")
    assert CruiseParams().invariant == "lag"
    cfg = NodeConfig.from_values({"sampling": "exact", "invariant": "braking", "mode": "adaptive"})
    assert cfg.params.invariant == "braking"
    with pytest.raises(ValueError, match="invariant"):
        NodeConfig.from_values({"sampling": "continuous", "invariant": "braking"})


def test_study_cli_takes_the_option(tmp_path, capsys):
    import csv

    from safefilter.cli import main

    rc = main(["study", "--plants", "1", "--out", str(tmp_path), "--v-noise", "0.002", "--p-noise", "0.002",
               "--sampling", "exact", "--gains", "30", "30", "--modes", "adaptive", "--nominals", "predictive",
               "--graded-blocks", "1", "--block", "16", "--horizon-rows", "rate", "--horizon-margin", "0",
               "--invariant", "braking"])
    assert rc == 0
    assert "invariant = braking" in capsys.readouterr().out
    with open(tmp_path / "study.csv") as fh:
        row, = list(csv.DictReader(fh))
    assert float(row["max_c"]) <= 0.0 and row["braking_fallbacks"] == "0"
    # the lag rows on the same plant cost more (the option was used)
    rc = main(["study", "--plants", "1", "--out", str(tmp_path / "lag"), "--v-noise", "0.002", "--p-noise", "0.002",
               "--sampling", "exact", "--gains", "30", "30", "--modes", "adaptive", "--nominals", "predictive",
               "--graded-blocks", "1", "--block", "16", "--horizon-rows", "rate", "--horizon-margin", "0"])
    assert rc == 0
    with open(tmp_path / "lag" / "study.csv") as fh:
        lag, = list(csv.DictReader(fh))
    assert float(row["J_act"]) < float(lag["J_act"])
    assert main(["study", "--plants", "1", "--out", str(tmp_path / "bad"), "--invariant", "braking"]) == 2


def test_a_front_braking_mid_run_counts_fallbacks_and_keeps_finite_answers():
    """The family's plant behind a front that brakes at 0.2 m/s^2 from t = 4 s (outside 4.7's assumption:
    the lag rows then, counted): the answers stay finite and in U; the ticks after the stop use the lag rows
    too (v_f = 0: no backup speed below it)."""
    scenario = draw_scenario(CONFIG, 0).replace(front=FrontCar(profile="braking", p0=4.0, v0=0.25, t_brake=4.0,
                                                                decel=0.2))
    _, _, statuses, filt, _ = _closed_loop(scenario, PARAMS, "adaptive")
    assert INVALID_INPUT not in statuses
    braking_ticks = int(round((0.25 / 0.2) / PARAMS.dt))
    stopped_ticks = int(round(PARAMS.T / PARAMS.dt)) - int(round(4.0 / PARAMS.dt)) - braking_ticks
    assert filt.braking_fallbacks >= braking_ticks + stopped_ticks - 2


@pytest.mark.parametrize("plant", [0, 1, 2, 3])
def test_compiled_loop_is_the_prototypes(plant):
    """The shipped filter with ``invariant="braking"`` runs the prototype's closed loop (its bound and
    the plan's rows on the chord lag, tests/cruise/predictive_oracle.py ``run_braking``) to rounding: the
    bisection's margin and resolution move ``u`` by < 1e-6, so the costs agree to 1e-7 relative."""
    config = StudyConfig(plants=4, seed=0, v_noise=0.002, p_noise=0.002, modes=("adaptive",),
                         nominals=("predictive",), params=CruiseParams().replace(**prototype.BEST))
    scenario = draw_scenario(config, plant)
    params = config.controller_params("predictive")
    J_proto, c_proto = prototype.run_braking(scenario, params)
    J_compiled, c_compiled = prototype.run(scenario, params.replace(invariant="braking"))
    J_lag, _ = prototype.run(scenario, params)
    assert J_compiled == pytest.approx(J_proto, rel=1e-7)
    assert c_compiled == pytest.approx(c_proto, abs=1e-8)
    assert c_compiled <= 0.0
    assert abs(J_lag - J_proto) > 1e-4 * J_proto  # the lag rows' loop is another one (not vacuous)


def test_osqp_backend_solves_the_same_braking_row():
    states = [(0.0, 0.45, 1.1, 0.2, 0.0), (0.0, 0.3, 1.05, 0.25, 0.0), (0.0, 0.6, 1.0, 0.1, 0.0),
              (0.0, 0.5, 4.0, 0.1, 0.0)]
    for mode in ("adaptive", "robust", "hocbf"):
        for state in states:
            ours, theirs = CruiseFilter(PARAMS, mode=mode), CruiseFilter(PARAMS, mode=mode, backend="osqp")
            a, b = ours.filter_command(PARAMS.u_max, *state), theirs.filter_command(PARAMS.u_max, *state)
            assert a.status == b.status
            assert b.u == pytest.approx(a.u, abs=1e-7)
            assert ours.braking_row == theirs.braking_row
