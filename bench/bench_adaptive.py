"""The adaptive mode's tick (set-membership cut + exact rows + projection) against hocbf, same run.

Groups (ratios to the row marked ``baseline``, bench/report.py):

- ``adaptive-py``  : ``CruiseFilter.step`` from Python; baseline ``hocbf`` (continuous rows).
- ``adaptive-loop``: ``run_ticks`` in a compiled loop, per tick; baseline ``hocbf``.

The measurements replay a closed-loop run of the adaptive filter on the paper
plant (0.1, 1.4) with 2 mm/s and 2 mm noise and a front whose speed varies,
so the estimator gets a consistent sample every tick (replaying from the
same initial state reproduces the run's commands exactly, checked below).
A synthetic trajectory would falsify the model at once and time the fallback.
The issue's targets: <= 1.5 us from Python, <= 200 ns in a compiled loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from _common import run
from safefilter import PAPER, CruiseFilter
from safefilter.cruise import tick as ck

TICKS = 200_000
PARAMS = PAPER.params.replace(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0, u_min=0.0, u_max=0.4,
                              v_noise_bound=0.002, p_noise_bound=0.002)
PLANT = (0.1, 1.4)


def closed_loop(n, seed=0):
    """A closed-loop adaptive run: ``(mem0, arrays, u)``, arrays the measurements ``(s, p, v, p_f, v_f, a_f)``."""
    f = CruiseFilter(PARAMS.replace(sampling="exact"), mode="adaptive")
    f.reset(0.5)
    mem0 = f._mem.copy()
    rng = np.random.default_rng(seed)
    tau, k = PLANT
    dt = PARAMS.dt
    a = math.exp(-dt / tau)
    s = (np.arange(n) % 150) * dt
    out = np.empty((6, n))
    u_out = np.empty(n)
    p, v, p_f = 0.0, 0.5, 4.0
    for i in range(n):
        t = i * dt
        v_f = 0.2 + 0.1 * math.sin(0.05 * t)
        a_f = 0.005 * math.cos(0.05 * t)
        row = (s[i], p + rng.uniform(-0.002, 0.002), v + rng.uniform(-0.002, 0.002), p_f, v_f, a_f)
        u = ck.tick(f._mem, f._work, *row)[0]
        out[:, i] = row
        u_out[i] = u
        p, v = p + k * u * dt + tau * (1 - a) * (v - k * u), k * u + a * (v - k * u)
        p_f += v_f * dt + 0.5 * a_f * dt * dt
    assert not f.model_falsified
    return mem0, tuple(np.ascontiguousarray(x) for x in out), u_out


@pytest.fixture(scope="module")
def replay():
    return closed_loop(TICKS)


@pytest.mark.parametrize("mode, sampling", [("hocbf", "continuous"), ("adaptive", "exact")])
def test_adaptive_python(benchmark, replay, mode, sampling):
    mem0, arrays, _u = replay
    f = CruiseFilter(PARAMS.replace(sampling=sampling), mode=mode)
    if mode == "adaptive":
        f._mem[:] = mem0  # the replay's initial state: its commands are the run's
    f.reset(0.5)
    start = f._mem.copy()
    rows = list(zip(*(a.tolist() for a in arrays)))
    step = f.step
    state = {"i": 0}

    def call():
        i = state["i"]
        if i == len(rows):  # wrap: back to the state the replay starts from
            f._mem[:] = start
            i = 0
        state["i"] = i + 1
        return step(*rows[i])

    run(benchmark, call, group="adaptive-py", what=f"CruiseFilter.step ({mode}, {sampling})",
        baseline=mode == "hocbf")


@pytest.mark.parametrize("mode, sampling", [("hocbf", "continuous"), ("adaptive", "exact")])
def test_adaptive_compiled_loop(benchmark, replay, mode, sampling):
    mem0, arrays, u_run = replay
    f = CruiseFilter(PARAMS.replace(sampling=sampling), mode=mode)
    f.reset(0.5)
    start = mem0.copy() if mode == "adaptive" else f._mem.copy()
    mem, work = f._mem, f._work
    out_u, out_status = np.zeros(TICKS), np.zeros(TICKS, dtype=np.int64)
    if mode == "adaptive":
        mem[:] = start
        ck.run_ticks(mem, work, *arrays, out_u, out_status)
        np.testing.assert_array_equal(out_u, u_run)  # the replay is the run
        assert not ck.falsified(mem)

    def call():
        mem[:] = start
        return ck.run_ticks(mem, work, *arrays, out_u, out_status)

    run(benchmark, call, group="adaptive-loop", rounds=20, iterations=1, warmup=2,
        what=f"run_ticks ({mode}, {sampling}), per tick", per=TICKS, baseline=mode == "hocbf")
