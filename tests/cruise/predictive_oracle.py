"""What limits the predictive nominal's cost on the random family: bounds by oracles.

Runs the study's family (``safefilter.tools.study``: ``adaptive`` mode, ``sampling="exact"``, noise
2 mm and 2 mm/s, the settings measured best: graded blocks 1, block 16, ``rate`` rows, margin 0,
caution 1, ``alpha1 = 30``) and, on the same plants and noise, closed loops that are told part
of what the controller cannot know:

- ``known from tick m``: ticks ``< m`` are the adaptive filter as shipped; from tick ``m`` on a
  second filter ticks instead, in ``hocbf`` mode with the exact rows and the predictive plan on
  the true plant (its rows are the plant's own, the plan's model and rows' lag the plant's);
  ``m = 0`` is the plant known throughout, ``m = 1`` a controller that knows the plant after one
  sample, large ``m`` the price of what is still unknown near the end of the run;
- ``first input forced``: tick 0 sends a fixed ``u_0`` (then the adaptive filter as shipped), for
  a grid of ``u_0``; the best of the grid per plant is the oracle first move; with
  ``--first-grid-known`` also each forced ``u_0`` followed by the plant known from tick 1, and
  the best ``u_0`` per class of front car (4 x 4 quantile classes of ``(v_f, p_f - p)``, chosen on
  the runs it is scored on: an optimistic bound for a first input chosen without the plant);
- ``--python-tick``: the adaptive tick re-done in Python (the set of
  :mod:`safefilter.cruise.estimation`, the plan of :mod:`safefilter.cruise.prediction`, the exact rows' bound),
  first with the rows on the set's box (it reproduces ``as shipped``), then with the rows' bound
  taken over the polygon's image at 64 points per edge (an experiment, not a valid row:
  docs/design.md, section 6.1), and with a dither of +-0.01 on the plan's input every other tick
  over ticks 10-39 (excitation, to learn ``tau``), and with the plant's ``tau`` in the rows, the
  plan's rows' lag, or both, from tick 130 on;
- ``--first-model``: the first input planned on other prior models and caution weights;
- ``--braking-prototype``: a PROTOTYPE of rows for the braking invariant (docs/design.md,
  section 4.7), in Python, for fronts that do not brake (``a_f = 0``): each tick the largest
  ``u`` such that, for every plant of the set's box, holding ``u`` for one tick and then ``u_min``
  for good keeps ``c <= 0`` (:func:`braking_bound`, by bisection), with the plan's ``rate`` rows on
  the lag ``tau_hi*f(v)/(v - v_f)`` (the chord of the braking overshoot ``f``), plant learnt or known;
- ``--braking``: the shipped filter with ``invariant="braking"`` (the compiled rows of section 4.7,
  :mod:`safefilter.cruise.braking`), next to the prototype's;
- ``--floors``: the optimum of Problem 1 on the plant (no noise) with a condition at the end of
  the horizon, over ``J*`` (which has none and ends on the line still closing in): ``H_N <= 0``
  (``J*_H``: what the exact rows' invariant asks; the interior ``H <= 0`` costs nothing more on this
  family, docs/design.md, section 2.1), or ``c <= 0`` at the samples of 15 s of full braking
  (``u = u_min``) appended to the horizon (``J*_B``: the ego can still stop closing in, the
  largest invariant any filter can keep; at the samples only, so a slight underestimate).

Each configuration prints the median and 90th percentile of ``J_act/J*`` over all runs, the
per-seed ranges, and the largest ``c`` at the samples and at 19 points inside every hold (the
plant's exact in-hold trajectory), so a bound is also checked for violations. The oracles of
``--known-from``, ``--first-grid*`` and ``--first-model`` run the shipped filter
(:class:`safefilter.cruise.CruiseFilter`); ``--python-tick`` and ``--braking-prototype`` are
Python (``tests/cruise/test_predictive_bounds.py`` holds the first to the compiled tick and the
prototype's bound to a grid of plants); ``J*`` is :func:`safefilter.tools.optimum.true_optimum`'s.
About 15 minutes for everything on 10 seeds (one core)::

    python research/predictive_bounds.py --seeds 0 1 2 3 4 5 6 7 8 9 --known-from 0 1 2 130 149 --first-grid \
        --first-grid-known --first-model --python-tick --braking-prototype --floors
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import osqp
import scipy.sparse as sp

from safefilter.cruise.filter import CruiseFilter
from safefilter.cruise.estimation.set_membership import SetMembership
from safefilter.tools.optimum import true_optimum
from safefilter.cruise.prediction import HorizonPlanner
from safefilter.cruise.params import CruiseParams
from safefilter.cruise.plant import front_trajectory, step_cost, step_cost_matrix, zoh_matrices, zoh_step
from safefilter.tools.simulation import front_state, rollout
from safefilter.tools.study import StudyConfig, draw_scenario

BEST = dict(sampling="exact", alpha1=30.0, alpha2=30.0, nominal="predictive", graded_blocks=1, block=16,
            horizon_rows="rate", horizon_margin=0.0, horizon_caution=1.0)
HOLD_POINTS = 19


def run(scenario, params, known_from=None, first_input=None):
    """One closed loop; returns ``(J_act, largest c at samples and inside holds)``."""
    dt, n = params.dt, int(round(params.T / params.dt))
    tau, k = scenario.tau_hat, scenario.k_hat
    adaptive = CruiseFilter(params, mode="adaptive")
    adaptive.reset(v0=scenario.v0)
    known = None
    if known_from is not None:
        known = CruiseFilter(params.replace(tau=tau, k=k), mode="hocbf")
        known.reset(v0=scenario.v0)
    rng = np.random.default_rng(scenario.seed)  # the noise of safefilter.tools.simulation.simulate
    n_p = rng.uniform(-1.0, 1.0, n + 1) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, n + 1) * scenario.v_noise
    inside = np.arange(1, HOLD_POINTS + 1) / (HOLD_POINTS + 1) * dt
    p, v, cost, worst = scenario.p0, scenario.v0, 0.0, -math.inf
    for i in range(n):
        p_f, v_f, a_f = front_state(scenario.front, i * dt)
        meas = (i * dt, p + n_p[i], v + n_v[i], p_f, v_f, a_f)
        if known is not None and i >= known_from:
            u = known.step(*meas).u
        elif i == 0 and first_input is not None:
            u = adaptive.filter_command(first_input, *meas[1:]).u
        else:
            u = adaptive.step(*meas).u
        p_in = p + k * u * inside - tau * np.expm1(-inside / tau) * (v - k * u)
        gap_in = p_f + v_f * inside + 0.5 * a_f * inside**2 - p_in
        worst = max(worst, params.delta - params.xi * (p_f - p), float(np.max(params.delta - params.xi * gap_in)))
        cost += step_cost(v, u, dt, tau, k, params.q, params.r, params.v_ref)
        p, v = zoh_step(p, v, u, dt, tau, k)
    p_f, _, _ = front_state(scenario.front, n * dt)
    worst = max(worst, params.delta - params.xi * (p_f - p))
    return cost + params.h * (v - params.v_ref) ** 2, worst


def _polygon_bound(sm, base, slope, xi, dt, points=64):
    """min over the polygon's image (sampled along its edges) of the exact rows' bound on ``u``."""
    vertices = sm.vertices
    s = np.linspace(0.0, 1.0, points, endpoint=False)[:, None]
    ab = np.concatenate([vertices[i] + s * (vertices[(i + 1) % len(vertices)] - vertices[i])
                         for i in range(len(vertices))])
    tau_lo, tau_hi, k_lo, k_hi = sm.box
    tau = np.clip(-dt / np.log(ab[:, 0]), tau_lo, tau_hi)
    k = np.clip(ab[:, 1] / (1.0 - ab[:, 0]), k_lo, k_hi)
    return float(np.min((base + tau * slope) / (xi * k)))


def first_planned(scenario, params, tau0, k0, caution):
    """The plan's first input at tick 0 on the model ``(tau0, k0)`` with ``horizon_caution = caution``
    (the rows' lag and gain spread of the prior, as the filter passes them)."""
    planner = HorizonPlanner(params.replace(horizon_caution=caution))
    p_f, v_f, a_f = front_state(scenario.front, 0.0)
    rng = np.random.default_rng(scenario.seed)  # tick 0's measurement, as in run()
    n = int(round(params.T / params.dt))
    n_p = rng.uniform(-1.0, 1.0, n + 1) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, n + 1) * scenario.v_noise
    u0, status = planner.solve(0.0, scenario.p0 + n_p[0], scenario.v0 + n_v[0], p_f, v_f, a_f, tau=tau0, k=k0,
                               tau_rows=params.tau_hi, k_spread=params.k_hi - params.k_lo)
    if status != 0:
        raise RuntimeError("horizon problem not solved at tick 0")
    return u0


def run_python(scenario, params, rows="box", dither=0.0, told_from=None, told=()):
    """The adaptive tick (exact rows, predictive plan) in Python, with the rows' bound on the set's box
    (``rows="box"``, the compiled tick's) or over the polygon (``"polygon"``), and a dither of
    ``+-dither`` on the plan's input over ticks 10-39; from tick ``told_from`` on, the plant's ``tau``
    replaces the set's ``tau_hi`` in what ``told`` names: ``"rows"`` (the rows' bound on the plant's
    own row) and ``"tau_r"`` (the plan's rows' lag). Returns ``(J_act, largest c)`` as :func:`run`."""
    dt, n, xi = params.dt, int(round(params.T / params.dt)), params.xi
    tau, k = scenario.tau_hat, scenario.k_hat
    sm = SetMembership(dt, params.tau_lo, params.tau_hi, params.k_lo, params.k_hi, params.v_noise_bound)
    planner = HorizonPlanner(params)
    gamma_dt = -math.expm1(-params.alpha1 * dt) / dt
    rng = np.random.default_rng(scenario.seed)
    n_p = rng.uniform(-1.0, 1.0, n + 1) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, n + 1) * scenario.v_noise
    inside = np.arange(1, HOLD_POINTS + 1) / (HOLD_POINTS + 1) * dt
    p, v, cost, worst, previous = scenario.p0, scenario.v0, 0.0, -math.inf, None
    for i in range(n):
        p_f, v_f, a_f = front_state(scenario.front, i * dt)
        p_m, v_m = p + n_p[i], v + n_v[i]
        if previous is not None and not sm.update(previous[0], previous[1], v_m):
            raise RuntimeError("the plant left the set")
        tau_lo, tau_hi, k_lo, k_hi = sm.box
        tau_e, k_e = sm.estimate
        told_now = told if told_from is not None and i >= told_from else ()
        u_nom, status = planner.solve(i * dt, p_m, v_m, p_f, v_f, a_f, tau=tau_e, k=k_e,
                                      tau_rows=tau if "tau_r" in told_now else tau_hi, k_spread=k_hi - k_lo)
        if status != 0:
            raise RuntimeError("horizon problem not solved")
        if 10 <= i < 40:
            u_nom += dither if i % 2 == 0 else -dither
        u_nom = min(max(u_nom, params.u_min), params.u_max)
        c = params.delta - xi * (p_f - p_m)
        base = xi * v_f + xi * min(a_f, 0.0) * 0.5 * dt - gamma_dt * (c + xi * params.p_noise_bound)
        slope = xi * (a_f - gamma_dt * (v_m + params.v_noise_bound - v_f))
        if "rows" in told_now:
            bound = (base + tau * slope) / (xi * k)
        elif rows == "box":
            bound = min((base + t * slope) / (xi * kk) for t in (tau_lo, tau_hi) for kk in (k_lo, k_hi))
        else:
            bound = _polygon_bound(sm, base, slope, xi, dt)
        u = max(min(u_nom, bound), params.u_min)
        previous = (v_m, u)
        p_in = p + k * u * inside - tau * np.expm1(-inside / tau) * (v - k * u)
        gap_in = p_f + v_f * inside + 0.5 * a_f * inside**2 - p_in
        worst = max(worst, params.delta - xi * (p_f - p), float(np.max(params.delta - xi * gap_in)))
        cost += step_cost(v, u, dt, tau, k, params.q, params.r, params.v_ref)
        p, v = zoh_step(p, v, u, dt, tau, k)
    p_f, _, _ = front_state(scenario.front, n * dt)
    worst = max(worst, params.delta - xi * (p_f - p))
    return cost + params.h * (v - params.v_ref) ** 2, worst


def _overshoot(v, v_f, ku_b):
    """``f`` with ``tau*xi*f`` the rise of ``c`` while the speed falls from ``v > v_f`` towards
    ``ku_b < v_f`` (its largest value, where the speed passes ``v_f``)."""
    return (v - v_f) - (v_f - ku_b) * math.log((v - ku_b) / (v_f - ku_b))


def braking_excess(u, c, v, v_f, box, params):
    """An upper bound, over every plant of ``box = (tau_lo, tau_hi, k_lo, k_hi)``, of the largest ``c``
    along "hold ``u`` for one tick, then ``u_min`` for good" from ``(c, v)`` (the worst measured state),
    the front at a constant ``v_f`` (docs/design.md, section 4.7). Non-decreasing in ``u``."""
    tau_lo, tau_hi, k_lo, k_hi = box
    dt, xi, u_b = params.dt, params.xi, params.u_min
    corners = [(t, k, math.exp(-dt / t)) for t in (tau_lo, tau_hi) for k in (k_lo, k_hi)]
    # the hold's end: c and v, each bilinear in (k, a function of tau monotone in tau): largest at a corner
    c_end = max(c + xi * (k * u * dt + t * (1.0 - e) * (v - k * u) - v_f * dt) for t, k, e in corners)
    v_end = max(k * u + (v - k * u) * e for t, k, e in corners)
    worst = max(c, c_end)  # the hold's ends
    for t, k, e in corners:  # a peak inside the hold, where the speed passes v_f
        if v > v_f > k * u and t * math.log((v - k * u) / (v_f - k * u)) < dt:
            worst = max(worst, c + xi * t * _overshoot(v, v_f, k * u))
    if v_end > v_f:  # then u_min: the overshoot grows with c, v, tau and k (through k*u_min >= 0)
        if k_hi * u_b >= v_f:
            return math.inf
        worst = max(worst, c_end + xi * tau_hi * _overshoot(v_end, v_f, k_hi * u_b))
    return worst


def braking_bound(c, v, v_f, box, params, iterations=60):
    """The largest ``u`` in ``U`` with :func:`braking_excess` ``<= 0`` (``u_min`` when none: the backup
    itself, safe from any state of the invariant)."""
    excess = lambda u: braking_excess(u, c, v, v_f, box, params)  # noqa: E731
    if excess(params.u_max) <= 0.0:
        return params.u_max
    if excess(params.u_min) > 0.0:
        return params.u_min
    lo, hi = params.u_min, params.u_max
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) <= 0.0 else (lo, mid)
    return lo


def run_braking(scenario, params, known=False):
    """The PROTOTYPE braking rows (:func:`braking_bound`) with the predictive plan (``rate`` rows on the
    chord lag), on the learnt set (``known``: the plant's degenerate box); ``(J_act, largest c)``."""
    dt, n, xi = params.dt, int(round(params.T / params.dt)), params.xi
    tau, k = scenario.tau_hat, scenario.k_hat
    sm = SetMembership(dt, params.tau_lo, params.tau_hi, params.k_lo, params.k_hi, params.v_noise_bound)
    planner = HorizonPlanner(params)
    rng = np.random.default_rng(scenario.seed)
    n_p = rng.uniform(-1.0, 1.0, n + 1) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, n + 1) * scenario.v_noise
    inside = np.arange(1, HOLD_POINTS + 1) / (HOLD_POINTS + 1) * dt
    p, v, cost, worst, previous = scenario.p0, scenario.v0, 0.0, -math.inf, None
    for i in range(n):
        p_f, v_f, a_f = front_state(scenario.front, i * dt)
        if a_f != 0.0:
            raise ValueError("the braking prototype is for fronts at a constant speed")
        p_m, v_m = p + n_p[i], v + n_v[i]
        if previous is not None and not sm.update(previous[0], previous[1], v_m):
            raise RuntimeError("the plant left the set")
        box = (tau, tau, k, k) if known else sm.box
        tau_e, k_e = (tau, k) if known else sm.estimate
        v_worst = v_m + params.v_noise_bound
        # the plan's lead: the chord of f from v_f to the worst speed now (f is convex, f(v_f) = 0)
        lag = (box[1] * _overshoot(v_worst, v_f, box[3] * params.u_min) / (v_worst - v_f)
               if v_worst > v_f and box[3] * params.u_min < v_f else 1e-3 * box[1])
        u_nom, status = planner.solve(i * dt, p_m, v_m, p_f, v_f, a_f, tau=tau_e, k=k_e, tau_rows=lag,
                                      k_spread=box[3] - box[2])
        if status != 0:
            raise RuntimeError("horizon problem not solved")
        u_nom = min(max(u_nom, params.u_min), params.u_max)
        c_worst = params.delta - xi * (p_f - p_m) + xi * params.p_noise_bound
        u = max(min(u_nom, braking_bound(c_worst, v_worst, v_f, box, params)), params.u_min)
        previous = (v_m, u)
        p_in = p + k * u * inside - tau * np.expm1(-inside / tau) * (v - k * u)
        worst = max(worst, params.delta - xi * (p_f - p), float(np.max(params.delta - xi * (p_f + v_f * inside - p_in))))
        cost += step_cost(v, u, dt, tau, k, params.q, params.r, params.v_ref)
        p, v = zoh_step(p, v, u, dt, tau, k)
    p_f, _, _ = front_state(scenario.front, n * dt)
    worst = max(worst, params.delta - xi * (p_f - p))
    return cost + params.h * (v - params.v_ref) ** 2, worst


def floor_cost(scenario, params, terminal, braking_ticks=150):
    """The plant's optimum over the run (dense QP in the inputs, OSQP) with ``terminal``: ``None``,
    ``"H"`` (``H_N <= 0``) or ``"brake"`` (``c <= 0`` at the samples of ``braking_ticks`` of ``u_min``
    after the horizon); its exact cost (:func:`safefilter.tools.simulation.rollout`)."""
    n, tau, k, xi = int(round(params.T / params.dt)), scenario.tau_hat, scenario.k_hat, params.xi
    A, B = zoh_matrices(params.dt, tau, k)
    M = step_cost_matrix(params.dt, tau, k, params.q, params.r, params.v_ref)
    total = n + braking_ticks
    p_f, v_f, _ = front_trajectory(scenario.front, np.arange(total + 1) * params.dt)
    free = np.zeros((total + 1, 2))  # x_i = free_i + gain_i @ u
    gain = np.zeros((total + 1, 2, n))
    free[0] = (scenario.p0, scenario.v0)
    for i in range(total):
        free[i + 1] = A @ free[i] + (0.0 if i < n else B * params.u_min)
        gain[i + 1] = A @ gain[i]
        if i < n:
            gain[i + 1][:, i] += B
    P, q = np.zeros((n, n)), np.zeros(n)
    for i in range(n):  # stage cost z'Mz, z = (v_i, u_i, 1)
        Z = np.zeros((3, n))
        Z[0], Z[1, i] = gain[i, 1], 1.0
        z0 = np.array([free[i, 1], 0.0, 1.0])
        P += 2.0 * Z.T @ M @ Z
        q += 2.0 * Z.T @ M @ z0
    P += 2.0 * params.h * np.outer(gain[n, 1], gain[n, 1])
    q += 2.0 * params.h * (free[n, 1] - params.v_ref) * gain[n, 1]
    last = n if terminal != "brake" else total
    rows = [xi * gain[i, 0] for i in range(1, last + 1)]
    upper = [xi * (p_f[i] - free[i, 0]) - params.delta for i in range(1, last + 1)]
    if terminal == "H":
        rows.append(xi * (gain[n, 0] + tau * gain[n, 1]))
        upper.append(xi * (p_f[n] - free[n, 0]) - params.delta - xi * tau * (free[n, 1] - v_f[n]))
    G = np.vstack(rows + [np.eye(n)])
    lower = np.concatenate([np.full(len(rows), -np.inf), np.full(n, params.u_min)])
    upper = np.concatenate([upper, np.full(n, params.u_max)])
    solver = osqp.OSQP()
    solver.setup(sp.triu(sp.csc_matrix(P), format="csc"), q, sp.csc_matrix(G), lower, upper, eps_abs=1e-9,
                 eps_rel=1e-9, polishing=True, max_iter=200_000, verbose=False)
    result = solver.solve(raise_error=False)
    if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
        raise RuntimeError(f"floor QP ({terminal}) not solved: {result.info.status}")
    return rollout(scenario, np.clip(result.x, params.u_min, params.u_max), params)[2]


def summary(label, ratios, worst):
    ratios = {s: np.asarray(r) for s, r in ratios.items()}
    everything = np.concatenate(list(ratios.values()))
    med = [np.median(r) for r in ratios.values()]
    p90 = [np.percentile(r, 90) for r in ratios.values()]
    checked = "" if math.isnan(worst) else f"; largest c {worst:+.4f}"
    print(f"{label}: {np.median(everything):.4f} / {np.percentile(everything, 90):.4f}; per seed median "
          f"{min(med):.3f}-{max(med):.3f}, p90 {min(p90):.3f}-{max(p90):.3f} (<= 1.15 on {sum(x <= 1.15 for x in p90)}"
          f"/{len(p90)}){checked}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--plants", type=int, default=60)
    ap.add_argument("--known-from", type=int, nargs="*", default=[0, 1])
    ap.add_argument("--first-grid", action="store_true", help="forced first inputs 0.16..0.40 and the per-plant best")
    ap.add_argument("--first-grid-known", action="store_true",
                    help="forced first inputs then the plant known from tick 1, and the best per class of front")
    ap.add_argument("--first-model", action="store_true",
                    help="the first input planned on other prior models and caution weights")
    ap.add_argument("--python-tick", action="store_true", help="the tick in Python: box rows, polygon rows, dither")
    ap.add_argument("--braking-prototype", action="store_true",
                    help="PROTOTYPE rows for the braking invariant (Python, constant fronts), learnt and known")
    ap.add_argument("--braking", action="store_true",
                    help="the shipped filter with invariant='braking' (compiled braking rows)")
    ap.add_argument("--floors", action="store_true", help="J*_H/J* and J*_B/J* (plant known, no noise)")
    args = ap.parse_args(argv)
    params = CruiseParams().replace(**BEST)
    cases = [("as shipped", {})] + [(f"known from tick {m}", dict(known_from=m)) for m in args.known_from]
    grid = np.round(np.arange(0.16, 0.401, 0.02), 2) if args.first_grid else []
    cases += [(f"first input forced to {u:.2f}", dict(first_input=float(u))) for u in grid]
    if args.first_grid_known:
        grid_known = np.round(np.arange(0.20, 0.401, 0.02), 2)
        cases += [(f"first input {u:.2f}, then the plant known", dict(first_input=float(u), known_from=1))
                  for u in grid_known]
        cases += [("plan's first input, then the plant known", dict(known_from=1))]
    fronts = {}
    if args.braking_prototype:
        cases += [("PROTOTYPE braking rows, plant learnt", dict(braking=dict(known=False))),
                  ("PROTOTYPE braking rows, plant known", dict(braking=dict(known=True)))]
    if args.braking:
        cases += [("invariant='braking' (compiled), plant learnt", dict(invariant="braking"))]
    if args.python_tick:
        cases += [("python tick, rows on the box", dict(python=dict(rows="box"))),
                  ("python tick, rows over the polygon (sampled)", dict(python=dict(rows="polygon"))),
                  ("python tick, dither +-0.01 over ticks 10-39", dict(python=dict(rows="box", dither=0.01)))]
        cases += [(f"python tick, the plant's tau from tick 130 for {' and '.join(told)}",
                   dict(python=dict(told_from=130, told=told))) for told in (("rows",), ("tau_r",), ("rows", "tau_r"))]
    if args.first_model:
        cases += [(f"first input planned on ({tau0}, {k0}), caution {caution}",
                   dict(first_plan=(tau0, k0, caution)))
                  for tau0, k0, caution in ((0.135, 1.5, 1.0), (0.135, 1.6, 1.0), (0.135, 1.7, 1.0), (0.275, 1.4, 1.0),
                                            (0.275, 1.5, 1.0), (0.135, 1.4, 0.0), (0.135, 1.4, 2.0),
                                            (0.135, 1.4, 4.0), (0.135, 1.4, 8.0))]
    ratios = {label: {} for label, _ in cases}
    floors = {"J*_H (H_N <= 0)": {}, "J*_B (full braking keeps c <= 0)": {}} if args.floors else {}
    worst = {label: -math.inf for label, _ in cases}
    for seed in args.seeds:
        config = StudyConfig(plants=args.plants, seed=seed, v_noise=0.002, p_noise=0.002, modes=("adaptive",),
                             nominals=("predictive",), params=params)
        for i in range(args.plants):
            scenario = draw_scenario(config, i)
            fronts.setdefault(seed, []).append((scenario.front.v0, scenario.front.p0))
            cp = config.controller_params("predictive")
            j_star = true_optimum(scenario).J
            for label, kw in cases:
                if "braking" in kw:
                    J, c = run_braking(scenario, cp, **kw["braking"])
                elif "invariant" in kw:
                    J, c = run(scenario, cp.replace(invariant=kw["invariant"]))
                elif "python" in kw:
                    J, c = run_python(scenario, cp, **kw["python"])
                elif "first_plan" in kw:
                    J, c = run(scenario, cp, first_input=first_planned(scenario, cp, *kw["first_plan"]))
                else:
                    J, c = run(scenario, cp, **kw)
                ratios[label].setdefault(seed, []).append(J / j_star)
                worst[label] = max(worst[label], c)
            for label, terminal in zip(floors, ("H", "brake")):
                floors[label].setdefault(seed, []).append(floor_cost(scenario, cp, terminal) / j_star)
    for label, _ in cases:
        summary(label, ratios[label], worst[label])
    if args.first_grid:
        best = {s: np.minimum.reduce([np.asarray(ratios[label][s]) for label, _ in cases if label.startswith("first")]
                                     + [np.asarray(ratios["as shipped"][s])]) for s in args.seeds}
        summary("oracle first input (best of the grid and the plan's, per plant)", best, math.nan)
    if args.first_grid_known:
        labels = [label for label, _ in cases if label.endswith("then the plant known")]
        table = np.column_stack([np.concatenate([ratios[label][s] for s in args.seeds]) for label in labels])
        v_f, gap = np.array([f for s in args.seeds for f in fronts[s]]).T
        classes = [np.clip(np.searchsorted(np.quantile(x, [0.25, 0.5, 0.75]), x, side="right"), 0, 3)
                   for x in (v_f, gap)]
        chosen = np.empty(len(v_f))
        for a in range(4):
            for b in range(4):
                mine = (classes[0] == a) & (classes[1] == b)
                if not mine.any():
                    continue
                chosen[mine] = table[mine][:, np.median(table[mine], axis=0).argmin()]
        offsets = np.cumsum([0] + [len(fronts[s]) for s in args.seeds])
        summary("best first input per class of front (in-sample), then the plant known",
                {s: chosen[offsets[j]:offsets[j + 1]] for j, s in enumerate(args.seeds)}, math.nan)
    for label, values in floors.items():
        summary(label, values, math.nan)


if __name__ == "__main__":
    main()
