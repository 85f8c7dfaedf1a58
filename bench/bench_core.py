"""Core projection from Python vs the solvers a user would otherwise call, and the cruise tick.

Groups (``benchmark.group``; bench/report.py computes ratios inside a group,
to the row marked ``baseline`` in extra_info):

- ``proj-1d``  : 1 input, box + 1 row (the cruise tick's QP)
- ``proj-2x4`` : 2 inputs, box + 4 rows
- ``proj-6x8`` : 6 inputs, box + 8 rows
- ``tick-py``  : the whole cruise tick from Python (``CruiseFilter.step``)
- ``tick-loop``: the whole tick inside a compiled loop (``run_ticks``), per tick
"""

from __future__ import annotations

import daqp
import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from qpsolvers import solve_qp

from _common import instance, instance_1d, run
from safefilter import PAPER, CruiseFilter
from safefilter.core import Projector, project_interval
from safefilter.cruise import tick as ck
from safefilter.qp import OSQP_SETTINGS

SHAPES = {"proj-1d": instance_1d, "proj-2x4": lambda: instance(2, 4, seed=2), "proj-6x8": lambda: instance(6, 8, seed=3)}


# ----------------------------------------------------------------------------- solvers as a user would call them
def daqp_problem(u_nom, lb, ub, G, h):
    """The projection in daqp's form ``(H, f, A, bupper, blower, sense)``: its simple-bounds
    convention puts the box in the first n entries of the bounds."""
    n, m = u_nom.shape[0], h.shape[0]
    bu = np.concatenate([ub, h])
    bl = np.concatenate([lb, np.full(m, -1e30)])
    return np.eye(n), -u_nom, G, bu, bl, np.zeros(n + m, dtype=np.int32)


def daqp_direct(u_nom, lb, ub, G, h):
    """daqp.solve: set-up + solve per call."""
    problem = daqp_problem(u_nom, lb, ub, G, h)

    def call():
        return daqp.solve(*problem)

    return call


def daqp_model(u_nom, lb, ub, G, h):
    """daqp.Model: workspace set up once, update(f, bupper) + solve per call (warm-started active set)."""
    H, f, G, bu, bl, sense = daqp_problem(u_nom, lb, ub, G, h)
    model = daqp.Model()
    model.setup(H, f, G, bu, bl, sense)

    def call():
        model.update(f=f, bupper=bu)
        return model.solve()

    return call


def osqp_workspace(u_nom, lb, ub, G, h, settings):
    """A persistent OSQP workspace: set up once, update(q, l, u) + solve per call (warm-started)."""
    n, m = u_nom.shape[0], G.shape[0]
    A = sp.csc_matrix(np.vstack([G, np.eye(n)]))
    l = np.concatenate([np.full(m, -np.inf), lb])
    u = np.concatenate([h, ub])
    q = -u_nom
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.eye(n)), q=q, A=A, l=l, u=u, **settings)

    def call():
        solver.update(q=q, l=l, u=u)
        return solver.solve()

    return call


OSQP_DEFAULT = dict(verbose=False)


def qpsolvers_osqp(u_nom, lb, ub, G, h):
    n = u_nom.shape[0]
    P = np.eye(n)
    q = -u_nom

    def call():
        return solve_qp(P, q, G, h, lb=lb, ub=ub, solver="osqp")

    return call


# ----------------------------------------------------------------------------- projection groups
@pytest.mark.parametrize("group", list(SHAPES))
@pytest.mark.parametrize("warm_start", [False, True])
def test_core_projector(benchmark, group, warm_start):
    u_nom, lb, ub, G, h = SHAPES[group]()
    pr = Projector(u_nom.shape[0], G.shape[0], warm_start=warm_start)
    solve = pr.solve
    run(benchmark, lambda: solve(u_nom, lb, ub, G, h), group=group,
        what="core Projector.solve" + (" (warm_start)" if warm_start else ""))


@pytest.mark.parametrize("group", list(SHAPES))
@pytest.mark.parametrize("warm_start", [False, True])
def test_core_projector_bound(benchmark, group, warm_start):
    """The problem bound once (Projector.bind), solve() without arrays."""
    problem = SHAPES[group]()
    pr = Projector(problem[0].shape[0], problem[3].shape[0], warm_start=warm_start).bind(*problem)
    reference = Projector(problem[0].shape[0], problem[3].shape[0]).solve(*problem)[0].copy()
    solve = pr.solve
    assert np.array_equal(solve()[0], reference)
    run(benchmark, solve, group=group,
        what="core Projector.bind, solve()" + (" (warm_start)" if warm_start else ""))


def test_core_project_interval(benchmark):
    u_nom, lb, ub, G, h = instance_1d()
    g, hh, slack = G[:, 0].copy(), h.copy(), np.zeros(1)
    un, lo, hi = float(u_nom[0]), float(lb[0]), float(ub[0])
    u, status = project_interval(un, lo, hi, g, hh, slack)
    assert status == 0 and abs(u - 0.25) < 1e-15
    run(benchmark, lambda: project_interval(un, lo, hi, g, hh, slack), group="proj-1d",
        what="core project_interval")


@pytest.mark.parametrize("group", list(SHAPES))
def test_daqp_direct(benchmark, group):
    call = daqp_direct(*SHAPES[group]())
    assert call()[2] == 1
    run(benchmark, call, group=group, what="daqp.solve (direct)", baseline=True)


@pytest.mark.parametrize("group", list(SHAPES))
def test_daqp_model(benchmark, group):
    call = daqp_model(*SHAPES[group]())
    assert call()[2] == 1
    run(benchmark, call, group=group, what="daqp.Model update+solve")


@pytest.mark.parametrize("group", list(SHAPES))
@pytest.mark.parametrize("which", ["default", "tight"])
def test_osqp_workspace(benchmark, group, which):
    settings = OSQP_DEFAULT if which == "default" else OSQP_SETTINGS
    call = osqp_workspace(*SHAPES[group](), settings)
    call()
    run(benchmark, call, group=group, rounds=1000, iterations=1, warmup=50,
        what=f"OSQP workspace update+solve ({which})")


@pytest.mark.parametrize("group", list(SHAPES))
def test_qpsolvers_osqp(benchmark, group):
    call = qpsolvers_osqp(*SHAPES[group]())
    call()
    run(benchmark, call, group=group, rounds=150, iterations=1, warmup=5, what='qpsolvers.solve_qp(solver="osqp")')


# ----------------------------------------------------------------------------- the cruise tick
STATE = (3.0, 1.2, 0.5, 3.9, 0.1, 0.0)  # s, p, v, p_f, v_f, a_f: gap 2.7 m, closing, row active


@pytest.mark.parametrize("mode", ["hocbf", "robust"])
def test_tick_python(benchmark, mode):
    f = CruiseFilter(PAPER.params, mode=mode, backend="numba")
    f.reset(v0=0.5)
    step = f.step
    s, p, v, p_f, v_f, a_f = STATE
    r = step(s, p, v, p_f, v_f, a_f)
    assert r.status in (0, 1)
    run(benchmark, lambda: step(s, p, v, p_f, v_f, a_f), group="tick-py", what=f"CruiseFilter.step ({mode})")


def test_tick_python_raw_kernel(benchmark):
    """The compiled tick called directly (no StepResult): the floor of CruiseFilter.step."""
    f = CruiseFilter(PAPER.params, mode="hocbf", backend="numba")
    f.reset(v0=0.5)
    tick, mem, work = f._tick, f._mem, f._work  # the family's compiled tick (ck.tick finds it from mem)
    s, p, v, p_f, v_f, a_f = STATE
    run(benchmark, lambda: tick(mem, work, s, p, v, p_f, v_f, a_f), group="tick-py",
        what="compiled tick (hocbf, no StepResult)")


def test_tick_python_osqp(benchmark):
    f = CruiseFilter(PAPER.params, mode="hocbf", backend="osqp")
    f.reset(v0=0.5)
    step = f.step
    s, p, v, p_f, v_f, a_f = STATE
    step(s, p, v, p_f, v_f, a_f)
    run(benchmark, lambda: step(s, p, v, p_f, v_f, a_f), group="tick-py", rounds=1000, iterations=1, warmup=50,
        what="CruiseFilter.step (hocbf, backend=osqp)", baseline=True)


TICKS = 200_000


def _trajectory(n):
    dt = PAPER.params.dt
    i = np.arange(n)
    s = (i % 150) * dt
    v = 0.5 + 0.1 * np.sin(0.05 * i)
    p = np.cumsum(v) * dt % 100.0
    p_f = p + 1.5 + np.abs(np.sin(0.01 * i))
    v_f = np.full(n, 0.1)
    a_f = np.zeros(n)
    return s, p, v, p_f, v_f, a_f


@pytest.mark.parametrize("mode", ["hocbf", "robust"])
def test_tick_compiled_loop(benchmark, mode):
    f = CruiseFilter(PAPER.params, mode=mode, backend="numba")
    f.reset(v0=0.5)
    mem, work = f._mem, f._work
    arrays = _trajectory(TICKS)
    out_u, out_status = np.zeros(TICKS), np.zeros(TICKS, dtype=np.int64)
    ck.run_ticks(mem, work, *arrays, out_u, out_status)
    # the loop computes the same as repeated tick() calls
    g = CruiseFilter(PAPER.params, mode=mode, backend="numba")
    g.reset(v0=0.5)
    g._mem[:] = mem
    ck.run_ticks(g._mem, g._work, *(a[:100] for a in arrays), out_u, out_status)
    ref = [ck.tick(mem, work, *(a[i] for a in arrays))[0] for i in range(100)]
    np.testing.assert_array_equal(out_u[:100], ref)
    run(benchmark, lambda: ck.run_ticks(mem, work, *arrays, out_u, out_status), group="tick-loop",
        rounds=30, iterations=1, warmup=2, what=f"run_ticks ({mode}), per tick", per=TICKS)
