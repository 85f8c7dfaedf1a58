"""The real robot's row (``front_decel_max > 0``, safefilter/cruise/real_rows.py) on the adaptive tick.

Groups (ratios to the row marked ``baseline``, bench/report.py):

- ``real-rows-py``  : ``CruiseFilter.step`` from Python; baseline the adaptive exact tick without the row.
- ``real-rows-loop``: ``run_ticks`` in a compiled loop, per tick; baseline the same without the row.

Each filter replays its own closed-loop run on the paper plant (0.1, 1.4) with 2 mm/s and 2 mm of
noise behind a front whose speed varies (the estimator gets a consistent sample every tick; the
replay reproduces the run's commands, checked below). With the row: told a delay of 0-0.1 s, a
second pole up to 0.05 s, odometry 0.03 s old (up to 0.06 s), the front braking at most 1.5 m/s^2.
The issue's target: the adaptive compiled loop <= 300 ns per tick with the row off.
"""

from __future__ import annotations


import pytest

from _common import adaptive_closed_loop, replay_loop, replay_step, run
from safefilter import PAPER, CruiseFilter

TICKS = 200_000
OFF = PAPER.params.replace(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0, u_min=0.0, u_max=0.4, sampling="exact",
                           v_noise_bound=0.002, p_noise_bound=0.002)
ON = OFF.replace(front_decel_max=1.5, input_delay_hi=0.1, tau2_max=0.05, odom_latency_max=0.06)
AGE = 0.03
PLANT = (0.1, 1.4)


def closed_loop(params, n, seed=0):
    """A closed-loop adaptive run on ``PLANT``, the odometry ``AGE`` old (:func:`_common.adaptive_closed_loop`)."""
    return adaptive_closed_loop(params, n, PLANT, seed, AGE)


@pytest.fixture(scope="module", params=["off", "on"])
def replay(request):
    params = ON if request.param == "on" else OFF
    return request.param, params, closed_loop(params, TICKS)


def test_real_rows_python(benchmark, replay):
    which, params, (mem0, arrays, _u) = replay
    f = CruiseFilter(params, mode="adaptive")
    f._mem[:] = mem0
    call = replay_step(f, arrays, AGE if params.real_rows else 0.0)

    run(benchmark, call, group="real-rows-py", what=f"CruiseFilter.step (adaptive, exact, real rows {which})",
        baseline=which == "off")


def test_real_rows_compiled_loop(benchmark, replay):
    which, params, (mem0, arrays, u_run) = replay
    f = CruiseFilter(params, mode="adaptive")
    call = replay_loop(f, mem0, arrays, u_run)

    run(benchmark, call, group="real-rows-loop", rounds=20, iterations=1, warmup=2,
        what=f"run_ticks (adaptive, exact, real rows {which}), per tick", per=TICKS, baseline=which == "off")
