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


import pytest

from _common import adaptive_closed_loop, replay_loop, replay_step, run
from safefilter import PAPER, CruiseFilter

TICKS = 200_000
PARAMS = PAPER.params.replace(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0, u_min=0.0, u_max=0.4,
                              v_noise_bound=0.002, p_noise_bound=0.002)
PLANT = (0.1, 1.4)


def closed_loop(n, seed=0):
    """A closed-loop adaptive run on ``PLANT`` (:func:`_common.adaptive_closed_loop`)."""
    return adaptive_closed_loop(PARAMS.replace(sampling="exact"), n, PLANT, seed)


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
    call = replay_step(f, arrays)

    run(benchmark, call, group="adaptive-py", what=f"CruiseFilter.step ({mode}, {sampling})",
        baseline=mode == "hocbf")


@pytest.mark.parametrize("mode, sampling", [("hocbf", "continuous"), ("adaptive", "exact")])
def test_adaptive_compiled_loop(benchmark, replay, mode, sampling):
    mem0, arrays, u_run = replay
    f = CruiseFilter(PARAMS.replace(sampling=sampling), mode=mode)
    f.reset(0.5)
    start = mem0.copy() if mode == "adaptive" else f._mem.copy()
    call = replay_loop(f, start, arrays, u_run if mode == "adaptive" else None)

    run(benchmark, call, group="adaptive-loop", rounds=20, iterations=1, warmup=2,
        what=f"run_ticks ({mode}, {sampling}), per tick", per=TICKS, baseline=mode == "hocbf")
