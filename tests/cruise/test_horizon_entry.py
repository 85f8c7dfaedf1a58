"""The horizon QP as a C function called through a pointer (safefilter/cruise/prediction/entry.py).

The ticks call it through a slot that :func:`entry.link` fills, so three things can go wrong: the
call passes the wrong arguments or reads the wrong status (checked against the kernel called
directly), the slot is empty in a process (the tick must fall back, not crash), and a tick loaded
from numba's cache runs without the slot filled (checked in fresh processes). On a first
compilation the QP compiles in a second process alongside the tick: that process must be waited
for, and one that fails or hangs must cost time only.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from safefilter import PAPER, CruiseFilter
from safefilter._numba import kernel
from safefilter.cruise.prediction import OPTIMAL, HorizonPlanner, daqp_call, entry, solver
from safefilter.cruise.prediction import work as work_layout


@kernel
def _through_the_slot(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread):
    return entry.solve(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)


def _states(count, seed=3):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        gap = rng.uniform(1.0, 12.0)
        v_f = rng.uniform(0.0, 1.2)
        yield (rng.uniform(0.0, 2.0), 0.0, rng.uniform(0.0, 1.2), gap, v_f, rng.uniform(-0.5, 0.3),
               rng.uniform(0.1, 0.4), rng.uniform(0.8, 1.6), rng.uniform(0.1, 0.5), rng.uniform(0.0, 0.5))


def _outside_daqp(pw):
    # daqp's structs hold the addresses of arrays inside pw, which differ between two arrays
    return np.concatenate([pw[:work_layout._OFF_DAQP], pw[work_layout._OFF_DAQP + daqp_call._OFF_ARRAYS:]])


@pytest.mark.parametrize("plan", [{}, {"horizon_rows": "rate", "graded_blocks": 1, "block": 16}], ids=["gap", "graded-rate"])
def test_the_entry_gives_what_the_kernel_gives_bit_for_bit(plan):
    params = PAPER.params.replace(nominal="predictive", **plan)
    entry.link()
    compiled, from_python, direct = HorizonPlanner(params), HorizonPlanner(params), HorizonPlanner(params)
    statuses = set()
    for s, p, v, gap, v_f, a_f, tau, k, tau_extra, k_spread in _states(60):
        args = (tau, k, s, p, v, p + gap, v_f, a_f, tau + tau_extra, k_spread)
        u_direct, status_direct = solver.solve(direct.work, *args)
        for planner, (u, status) in ((compiled, _through_the_slot(compiled.work, *args)),
                                     (from_python, entry.solve_from_python(from_python.work, *args))):
            assert status == status_direct
            assert np.array_equal(u, u_direct, equal_nan=True)
            assert np.array_equal(_outside_daqp(planner.work), _outside_daqp(direct.work), equal_nan=True)
        statuses.add(status_direct)
    assert OPTIMAL in statuses


def test_the_python_entry_refuses_what_is_not_a_work_array():
    for bad in (np.zeros(10), np.zeros(work_layout.WORK_SIZE, dtype=np.float32), [0.0] * work_layout.WORK_SIZE):
        with pytest.raises(ValueError, match="pw"):
            entry.solve_from_python(bad, 0.2, 1.0, 0.0, 0.0, 0.5, 4.0, 0.1, 0.0, 0.2, 0.0)


_EMPTY_SLOT = r"""
import math
import numpy as np
from numba import njit
from safefilter import PAPER
from safefilter._numba import kernel
from safefilter.cruise.prediction import INVALID_INPUT, OPTIMAL, HorizonPlanner, entry
from safefilter.cruise.prediction import work as layout

@njit(_nrt=False, error_model="numpy")
def plan(pw):
    return entry.solve(pw, 0.2, 1.0, 0.0, 0.0, 0.5, 4.0, 0.1, 0.0, 0.2, 0.0)

pw = HorizonPlanner(PAPER.params.replace(nominal="predictive")).work
assert not entry.linked()
u, status = plan(pw)
assert math.isnan(u) and status == INVALID_INPUT, (u, status)
assert pw[layout.STATUS] == INVALID_INPUT and pw[layout.RELAXED_COUNT] == 1.0
entry.link()
u, status = plan(pw)
assert math.isfinite(u) and status == OPTIMAL, (u, status)
print("fell back, then solved")
"""


def test_an_empty_slot_falls_back_instead_of_calling_nowhere():
    done = subprocess.run([sys.executable, "-c", _EMPTY_SLOT], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[0] == "fell back, then solved"


_CACHED_TICK = r"""
from safefilter import PAPER, CruiseFilter
from safefilter.cruise.prediction import entry
f = CruiseFilter(PAPER.params.replace(nominal="predictive"), mode="hocbf")
us = [f.step(0.1 * i, 0.5 * i * 0.1, 0.5, 4.0 + 0.05 * i, 0.4, 0.0).u for i in range(30)]
print(entry.linked(), f.horizon_fallbacks, repr(us))
"""


def test_a_predictive_tick_from_the_cache_calls_the_horizon_qp():
    # the second process surely loads the tick from the cache: the path where nothing compiles
    runs = [subprocess.run([sys.executable, "-c", _CACHED_TICK], capture_output=True, text=True, timeout=900,
                           env=dict(os.environ)) for _ in range(2)]
    for done in runs:
        assert done.returncode == 0, done.stderr
    assert "safefilter: compiling" not in runs[1].stderr
    linked, fallbacks, us = runs[1].stdout.split(" ", 2)
    assert linked == "True" and fallbacks == "0"
    assert us == runs[0].stdout.split(" ", 2)[2]


_FIRST_PREDICTIVE_TICK = r"""
from safefilter import PAPER, CruiseFilter
from safefilter.cruise.prediction import entry
assert not entry.cached()
f = CruiseFilter(PAPER.params.replace(nominal="predictive"), mode="paper")
r = f.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
print(entry._linked.cache_hits, f.horizon_fallbacks, r.status, repr(r.u))
"""


def test_a_first_predictive_tick_compiles_the_horizon_qp_alongside_in_a_second_process(tmp_path):
    # on an empty cache: the second process compiles the QP into the cache while this one compiles the
    # tick, and link() waits for it and loads the QP from there (a cache hit) instead of compiling it again
    done = subprocess.run([sys.executable, "-c", _FIRST_PREDICTIVE_TICK], capture_output=True, text=True,
                          timeout=900, env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path)))
    assert done.returncode == 0, done.stderr
    hits, fallbacks, status, u = done.stdout.split()
    assert hits == ("1" if entry.cpus() > 1 else "0")
    assert (fallbacks, status) == ("0", "0")
    here = CruiseFilter(PAPER.params.replace(nominal="predictive"), mode="paper").step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
    assert u == repr(here.u)


def test_a_second_process_that_fails_or_hangs_only_costs_time(monkeypatch):
    failed = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    entry.link(failed)
    assert failed.returncode == 3 and entry.linked()
    monkeypatch.setattr(entry, "ELSEWHERE_TIMEOUT", 0.2)
    hung = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    entry.link(hung)
    assert hung.returncode is not None and entry.linked()  # stopped, not waited for a minute


def test_a_failed_tick_compilation_stops_the_second_process(monkeypatch):
    from safefilter.cruise import family
    from safefilter.cruise import memory as codes

    started = []

    def link_elsewhere():
        started.append(subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]))
        return started[-1]

    class Failing:
        def compile(self, signature):
            raise KeyboardInterrupt  # e.g. the user gave up waiting

    monkeypatch.setattr(family._horizon_entry, "link_elsewhere", link_elsewhere)
    monkeypatch.setattr(family, "_cached", lambda dispatcher, signature=None: False)
    monkeypatch.setattr(family, "_cache_dir", lambda dispatcher: "memory")
    predictive = family.Family(codes.MODE_HOCBF, codes.SAMPLING_CONTINUOUS, codes.INVARIANT_LAG,
                               codes.NOMINAL_PREDICTIVE)
    with pytest.raises(KeyboardInterrupt):
        predictive._compile("tick", (Failing(),), family.TICK_SIGNATURE)
    assert len(started) == 1 and started[0].returncode is not None
