"""The compiled tick's recurrence for the open-loop PMP law against the exact evaluation."""

import math

import numpy as np
import pytest

from safefilter import PAPER
from safefilter.cruise import tick as ck
from safefilter.cruise.pmp import pmp_wa_planned


def _mem(params):
    mem = ck.make_mem(params, ck.MODE_HOCBF)
    ck.arm(mem, 0.5)
    return mem


def _exact(mem, s):
    return pmp_wa_planned(mem[ck.W0], s, mem[ck.T], mem[ck.OMEGA], *mem[ck.PLAN:ck.PLAN + 4])


@pytest.mark.parametrize("q", [PAPER.params.q, 10.0 * PAPER.params.q])
def test_recurrence_follows_the_exact_law_over_the_horizon(q):
    """s = i*dt over [0, T] (as a tick counter makes it): the recurrence is used (counted)
    and stays within 1e-13 relative of the exact law, to the last tick at s = T."""
    params = PAPER.params.replace(q=q)
    mem = _mem(params)
    ticks = int(round(params.T / params.dt))
    worst = 0.0
    recurrent = 0
    for i in range(ticks + 1):
        s = i * params.dt
        w, a = ck.open_loop(mem, s)
        recurrent += mem[ck.PMP_STEPS] > 0
        w_exact, a_exact = _exact(mem, s)
        worst = max(worst, abs(w - w_exact) / max(abs(w_exact), 1e-300), abs(a - a_exact) / max(abs(a_exact), 1e-300))
    assert recurrent >= ticks - ticks // ck.PMP_RESYNC - 2  # all but the resyncs
    assert worst <= 1e-13, worst


def test_any_other_time_is_evaluated_exactly():
    """Jumps, repeats, steps back, s outside [0, T], and a re-arm: bit for bit the exact law."""
    params = PAPER.params
    mem = _mem(params)
    dt = params.dt
    for s in (0.0, 2 * dt, 2 * dt, 5 * dt, 4 * dt, 3.3, 3.3 + 1.5 * dt, -1.0, params.T + dt, params.T + 2 * dt):
        w, a = ck.open_loop(mem, s)
        assert (w, a) == _exact(mem, s), s
        assert mem[ck.PMP_STEPS] == 0.0
    ck.open_loop(mem, 0.0)
    ck.open_loop(mem, dt)
    assert mem[ck.PMP_STEPS] == 1.0
    ck.arm(mem, 0.3)  # a new plan: the stored exponentials belong to the old s
    assert math.isnan(mem[ck.PMP_S])
    assert ck.open_loop(mem, 2 * dt) == _exact(mem, 2 * dt)


def test_ticks_with_the_recurrence_match_the_exact_law():
    """Whole ticks (run_ticks) on s = i*dt against ticks whose law is always exact (the
    recurrence disabled by taking s in a shuffled order is not the same trajectory, so
    compare with a filter fed the same s with PMP_S cleared before every tick)."""
    params = PAPER.params
    n = 300
    s = np.arange(n) * params.dt
    states = [np.full(n, x) for x in (1.0, 0.4, 3.0, 0.1, 0.0)]
    mem, work = _mem(params), np.zeros((3, 1))
    out_u, out_status = np.zeros(n), np.zeros(n, dtype=np.int64)
    ck.run_ticks(mem, work, s, *states, out_u, out_status)
    ref = _mem(params)
    expected = []
    for i in range(n):
        ref[ck.PMP_S] = math.nan
        expected.append(ck.tick(ref, work, s[i], *(x[i] for x in states))[0])
    np.testing.assert_allclose(out_u, expected, rtol=1e-13, atol=0)
