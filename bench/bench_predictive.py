"""The predictive nominal: its horizon QP next to daqp and OSQP on the same dense QP, and the tick.

Groups (ratios inside a group, to the row marked ``baseline``):

- ``pred-qp``       : the horizon QP of one tick (16 inputs, 17 rows + the box ``U``), from Python.
  Ours is the whole of :func:`safefilter.cruise.prediction.solver.solve`: it *builds* the QP from the
  measurements, factors ``H`` and projects; the solvers get the QP already built (``H, f, G, h``).
- ``pred-tick-py``  : ``CruiseFilter.step`` with ``nominal="predictive"`` (hocbf rows), from Python.
- ``pred-tick-loop``: the same tick inside a compiled loop (``run_ticks``), per tick, over a closed-loop run.

Each group also has the plan measured best on the random family (docs/results.md, "The predictive plan on the random family"):
``graded_blocks=1, block=16, horizon_rows="rate"``, exact rows (gain 30), and in the loop the
``adaptive`` mode with ``horizon_caution=1`` learning the plant.
"""

from __future__ import annotations

import daqp
import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from _common import run
from safefilter import PAPER, CruiseFilter
from safefilter.cruise import tick as ck
from safefilter.cruise.prediction import HorizonPlanner
from safefilter.core import OPTIMAL
from safefilter.cruise.prediction import solver
from safefilter.qp import OSQP_SETTINGS
from safefilter.tools.simulation import simulate

PARAMS = PAPER.params.replace(u_min=0.0, nominal="predictive")
STATE = (0.3, 0.0, 0.5, 3.0, 0.1, 0.0)  # s, p, v, p_f, v_f, a_f: 2 m gap, closing; some rows active
RATE = PARAMS.replace(sampling="exact", alpha1=30.0, alpha2=30.0, graded_blocks=1, block=16, horizon_rows="rate",
                      horizon_margin=0.0, horizon_caution=1.0, tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4)


def _qp():
    planner = HorizonPlanner(PARAMS, PARAMS.horizon, PARAMS.block)
    u0, status = planner.solve(*STATE)
    assert status == OPTIMAL
    H, f, G, h, _ = planner.build(*STATE)
    n = H.shape[0]
    # the plan has active rows (else this would be an unconstrained solve)
    assert np.sum(G @ planner.plan - h > -1e-9) >= 1
    return planner, H, f, G[: n + 1], h[: n + 1], np.full(n, PARAMS.u_min), np.full(n, PARAMS.u_max)


def test_ours(benchmark):
    planner, *_ = _qp()
    solve, work = solver.solve, planner.work
    tau, k = PARAMS.tau, PARAMS.k
    s, p, v, p_f, v_f, a_f = STATE
    run(benchmark, lambda: solve(work, tau, k, s, p, v, p_f, v_f, a_f), group="pred-qp",
        what="prediction.solver.solve (build + factor + core projection)")


def test_ours_rate(benchmark):
    planner = HorizonPlanner(RATE)
    solve, work = solver.solve, planner.work
    tau, k = RATE.tau, RATE.k
    s, p, v, p_f, v_f, a_f = STATE
    assert solve(work, tau, k, s, p, v, p_f, v_f, a_f, tau, 0.0)[1] == OPTIMAL
    run(benchmark, lambda: solve(work, tau, k, s, p, v, p_f, v_f, a_f, tau, 0.0), group="pred-qp",
        what="prediction.solver.solve, graded rate plan (build + factor + core projection)")


def test_daqp_direct(benchmark):
    planner, H, f, G, h, lb, ub = _qp()
    m = h.shape[0]
    bu, bl = np.concatenate([ub, h]), np.concatenate([lb, np.full(m, -1e30)])
    sense = np.zeros(len(bu), dtype=np.int32)
    x = daqp.solve(H, f, G, bu, bl, sense)[0]
    np.testing.assert_allclose(x, planner.plan, atol=1e-6)
    run(benchmark, lambda: daqp.solve(H, f, G, bu, bl, sense), group="pred-qp", what="daqp.solve (direct)",
        baseline=True)


def test_daqp_model(benchmark):
    _, H, f, G, h, lb, ub = _qp()
    m = h.shape[0]
    bu, bl = np.concatenate([ub, h]), np.concatenate([lb, np.full(m, -1e30)])
    model = daqp.Model()
    model.setup(H, f, G, bu, bl, np.zeros(len(bu), dtype=np.int32))

    def call():
        model.update(f=f, bupper=bu)
        return model.solve()

    run(benchmark, call, group="pred-qp", what="daqp.Model update+solve")


def test_osqp_workspace(benchmark):
    _, H, f, G, h, lb, ub = _qp()
    n, m = H.shape[0], h.shape[0]
    A = sp.csc_matrix(np.vstack([G, np.eye(n)]))
    lo, hi = np.concatenate([np.full(m, -np.inf), lb]), np.concatenate([h, ub])
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.triu(H)), q=f, A=A, l=lo, u=hi, **OSQP_SETTINGS)

    def call():
        solver.update(q=f, l=lo, u=hi)
        return solver.solve()

    run(benchmark, call, group="pred-qp", rounds=1000, iterations=1, warmup=50,
        what="OSQP workspace update+solve (project settings)")


@pytest.mark.parametrize("plan", ["uniform", "graded rate"])
def test_tick_python(benchmark, plan):
    params, label = (PARAMS, "hocbf, predictive") if plan == "uniform" else (RATE, "hocbf exact, graded rate plan")
    f = CruiseFilter(params, mode="hocbf")
    f.reset(v0=0.5)
    step = f.step
    r = step(*STATE)
    assert r.status == 0 and f.horizon_fallbacks == 0
    run(benchmark, lambda: step(*STATE), group="pred-tick-py", what=f"CruiseFilter.step ({label})")


def test_tick_python_pmp(benchmark):
    f = CruiseFilter(PARAMS.replace(nominal="open_loop"), mode="hocbf")
    f.reset(v0=0.5)
    step = f.step
    run(benchmark, lambda: step(*STATE), group="pred-tick-py", what="CruiseFilter.step (hocbf, open_loop PMP)",
        baseline=True)


def _closed_loop(runs, params=PARAMS, mode="hocbf"):
    """The measurements of a closed-loop predictive run on the paper plant, repeated ``runs`` times."""
    sc = PAPER.replace(params=params)
    tr = simulate(sc, mode=mode, params=params)
    n = len(tr.u)
    s = np.tile(tr.t[:n], runs)
    return s, np.tile(tr.p[:n], runs), np.tile(tr.v[:n], runs), np.tile(tr.p_f[:n], runs), \
        np.tile(tr.v_f[:n], runs), np.tile(tr.a_f[:n], runs)


def test_tick_compiled_loop(benchmark):
    f = CruiseFilter(PARAMS, mode="hocbf")
    f.reset(v0=0.5)
    arrays = _closed_loop(20)
    ticks = arrays[0].shape[0]
    out_u, out_status = np.zeros(ticks), np.zeros(ticks, dtype=np.int64)
    ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)
    assert np.all(out_status == 0) and f.horizon_fallbacks == 0
    run(benchmark, lambda: ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status), group="pred-tick-loop",
        rounds=20, iterations=1, warmup=1, what="run_ticks (hocbf, predictive), per tick", per=ticks)


def test_tick_compiled_loop_rate(benchmark):
    f = CruiseFilter(RATE, mode="hocbf")
    f.reset(v0=0.5)
    arrays = _closed_loop(20, RATE)
    ticks = arrays[0].shape[0]
    out_u, out_status = np.zeros(ticks), np.zeros(ticks, dtype=np.int64)
    ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)
    assert np.all(out_status == 0) and f.horizon_fallbacks == 0
    run(benchmark, lambda: ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status), group="pred-tick-loop",
        rounds=20, iterations=1, warmup=1, what="run_ticks (hocbf exact, graded rate plan), per tick", per=ticks)


@pytest.mark.parametrize("invariant", ["lag", "braking"])
def test_tick_compiled_loop_adaptive_rate(benchmark, invariant):
    """The adaptive tick (learning from the replayed run, one pass: the set is reset each round),
    with the lag rows and with ``invariant="braking"`` (docs/design.md 4.7: the braking row's
    bisection, up to 35 evaluations (2 ends, u_nom, 32 steps) of up to 5 logarithms, in place of the lag rows, the plan on
    the chord lag)."""
    params = RATE.replace(invariant=invariant)
    arrays = _closed_loop(1, params, mode="adaptive")
    ticks = arrays[0].shape[0]
    out_u, out_status = np.zeros(ticks), np.zeros(ticks, dtype=np.int64)
    f = CruiseFilter(params, mode="adaptive")

    def call():
        f.reset_model()
        f.reset(v0=0.5)
        ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)

    call()
    assert not f.model_falsified and f.horizon_fallbacks == 0 and f.braking_fallbacks == 0
    label = ", braking invariant" if invariant == "braking" else ""
    run(benchmark, call, group="pred-tick-loop", rounds=200, iterations=1, warmup=5,
        what=f"run_ticks (adaptive exact{label}, graded rate plan, caution), per tick", per=ticks)
