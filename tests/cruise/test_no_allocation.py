"""The compiled tick allocates nothing per tick, in every mode and nominal law (numba's NRT allocation counters).

The counters are switched on here, in the test's own process (``NUMBA_NRT_STATS=1`` would have
to be set before numba is imported), so the measurement uses the families the run has compiled
anyway; a fresh interpreter would compile every family's tick once more.
"""

import math

import numba
import numpy as np
import pytest
from numba.core.runtime import _nrt_python, rtsys

from safefilter import PAPER, CruiseFilter
from safefilter.cruise import tick as ck
from safefilter.names import MODES, NOMINAL_VARIANTS, SAMPLINGS

PARAMS = PAPER.params.replace(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0, u_min=0.0, v_noise_bound=0.002)
TAU, K, DT = 0.1, 1.4, 0.1
TICKS = 5000


@pytest.fixture(autouse=True, scope="module")
def _counting():
    """numba's allocation counters on for this module (numba's own tests switch them the same way)."""
    was_on = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    yield
    if not was_on:
        _nrt_python.memsys_disable_stats()


@numba.njit
def _allocates(n):
    return np.empty(n).sum()


def _allocations():
    return rtsys.get_allocation_stats().alloc


def _counters_on():
    _allocates(3)
    before = _allocations()
    _allocates(3)
    return _allocations() - before == 1


def _closed_loop(f, seed=0):
    """``TICKS`` ticks of ``f``'s compiled tick on a plant of the box (so that the adaptive mode
    learns every tick; a synthetic trajectory would falsify it and time the fallback); returns
    the rows ``(s, p, v, p_f, v_f, a_f)`` it was given, the statuses and the allocations made."""
    rng = np.random.default_rng(seed)
    a = math.exp(-DT / TAU)
    rows = np.empty((6, TICKS))
    status = np.empty(TICKS, dtype=np.int64)
    p, v, p_f = 0.0, 0.5, 4.0
    before = _allocations()
    for i in range(TICKS):
        v_f = 0.2 + 0.1 * math.sin(0.05 * i * DT)
        rows[:, i] = ((i % 150) * DT, p, v + rng.uniform(-0.002, 0.002), p_f, v_f, 0.0)
        u, _u_nom, status[i], *_ = ck.tick(f._mem, f._work, *rows[:, i])
        p, v = p + K * u * DT + TAU * (1 - a) * (v - K * u), K * u + a * (v - K * u)
        p_f += v_f * DT
    return rows, status, _allocations() - before


def _filters():
    for mode, nominal in [(mode, "open_loop") for mode in MODES] + [("hocbf", n) for n in NOMINAL_VARIANTS[1:]] \
            + [("adaptive", "predictive")]:
        # the exact rows with either invariant (docs/design.md, sections 4.3 and 4.7)
        for sampling, invariant in [(sampling, "lag") for sampling in SAMPLINGS] + [("exact", "braking")]:
            params = PARAMS.replace(sampling=sampling, nominal=nominal, invariant=invariant)
            yield f"{mode}/{sampling}/{invariant}/{nominal}", CruiseFilter(params, mode=mode)


def test_the_counters_count():
    assert _counters_on()


def test_the_tick_never_allocates(recwarn):  # adaptive with continuous rows warns (UnsafeModeWarning)
    assert _counters_on()
    measured = []
    for name, f in _filters():
        f.reset(0.5)
        _rows, status, allocations = _closed_loop(f)
        assert allocations == 0, (name, allocations)
        assert not np.any(status == 2), name  # learning, not falsified
        measured.append(name)
    assert len(measured) == 21 and "adaptive/exact/braking/predictive" in measured


def test_run_ticks_allocates_per_call_never_per_tick():
    assert _counters_on()
    f = CruiseFilter(PARAMS, mode="robust")
    f.reset(0.5)
    mem0 = f._mem.copy()
    rows, _status, _ = _closed_loop(f)
    counts = []
    for m in (10, TICKS):
        arrays = [np.ascontiguousarray(x[:m]) for x in rows]
        out_u, out_status = np.zeros(m), np.zeros(m, dtype=np.int64)
        f._mem[:] = mem0
        ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)  # compiled, warm
        f._mem[:] = mem0
        before = _allocations()
        ck.run_ticks(f._mem, f._work, *arrays, out_u, out_status)
        counts.append(_allocations() - before)
    # only the arguments' boxing per call: the same for 10 ticks as for 5000
    assert counts[0] == counts[1] <= 10, counts
