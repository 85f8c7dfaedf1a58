"""The obstacle filter: scan -> rows -> command, compiled and from Python, against daqp on the same rows.

Groups (bench/report.py: ratios to the ``baseline`` row of each group):

- ``obstacle-reduce-720``: the scan reduction of 720 beams (a room: walls all around, a box ahead),
  per call inside a compiled loop (``reduce-loop``) and from Python.
- ``obstacle-tick-64``: the whole tick (720 beams reduced to ~62 rows, clutter all around, the
  nominal pushing into it): compiled loop, ``ObstacleFilter.filter`` from Python, and daqp.solve
  on the same rows and box (its own call from Python: the baseline).
- ``obstacle-rows-64``: the tick without the reduction (rows from the reduced points + the
  projection), in a compiled loop.
- ``obstacle-relieved-64``: the tick of ``obstacle-tick-64`` with every point moving and short of
  its margin (no command keeps every margin: the relief's bisection), in a compiled loop, without
  the escape (``escape_horizon = 0``, the baseline) and with it (its 15 candidate commands).
- ``obstacle-coming-51``: the ring 0.1 m farther out, every point moving (~51 rows), every margin
  kept, the nominal heading into the ring: without the escape (the baseline) and with it, which
  finds that a point would reach the robot within its horizon and tries its 15 commands, with the
  movers' velocity not known and known (each point's clearance then taken two ways).

    bench/run.sh -k obstacle
"""

from __future__ import annotations

import dataclasses
import math
import time

import daqp
import numba
import numpy as np
import pytest

from _common import run
from safefilter.obstacle import ObstacleFilter, ObstacleParams
from safefilter.core.kernels import project_into
from safefilter.obstacle import layout
from safefilter.obstacle import tick as ot
from safefilter.obstacle.reduction import reduce_scan
from safefilter.obstacle.rows import build_rows

BEAMS = 720
ANGLE_MIN, INCREMENT = -math.pi, 2 * math.pi / BEAMS
PARAMS = ObstacleParams(radius=0.2, sectors=64)


def room_scan():
    """A 3 m x 2 m room around the robot and a box 0.5 m ahead."""
    a = ANGLE_MIN + INCREMENT * np.arange(BEAMS)
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, 1.5 / c, np.where(c < 0, -1.5 / c, np.inf))
        ty = np.where(s > 0, 1.0 / s, np.where(s < 0, -1.0 / s, np.inf))
    ranges = np.minimum(tx, ty)
    ranges[np.abs(a) < 0.3] = 0.5 / np.cos(a[np.abs(a) < 0.3])
    return ranges


def ring_scan(seed=0):
    """Clutter all around: a ring around the look-ahead point whose radius changes every 5 degrees
    (0.42..0.62 m), so (nearly) every sector holds a point within the cutoff: ~64 rows."""
    a = ANGLE_MIN + INCREMENT * np.arange(BEAMS)
    radius = np.repeat(np.random.default_rng(seed).uniform(0.42, 0.62, BEAMS // 10), 10)
    # the ring is centred on the look-ahead point, the sensor at the origin sees it by the law of cosines
    l = PARAMS.look_ahead
    b = l * np.cos(a)
    return b + np.sqrt(b * b - (l * l - radius * radius))


_harness = numba.njit(nogil=True, _nrt=False)


@_harness
def _reduce_loop(count, ranges, beams, motion, config, best, info, extra):
    total = 0
    for _ in range(count):
        total += reduce_scan(ranges, beams, 0.05, 8.0, motion, config, best, info, extra)
    return total


@_harness
def _tick_loop(count, u_nom, velocity, ranges, beams, motion, config, lb, ub, best, G, h, u, slack, dual, fwork,
               iwork, info, extra):
    total = 0
    for _ in range(count):
        total += ot.tick(u_nom, velocity, ranges, beams, 0.05, 8.0, motion, config, lb, ub, best, G, h, u, slack,
                         dual, fwork, iwork, info, extra)
    return total


@_harness
def _rows_loop(count, best, sectors, velocity, config, u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    total = 0
    for _ in range(count):
        rows = build_rows(best, sectors, velocity, config, G, h)
        total += project_into(u_nom, lb, ub, G[:rows], h[:rows], u, slack[:rows], dual[:rows + 2], fwork, iwork)
    return total


def _per_call(loop, count, *args):
    loop(10, *args)
    start = time.perf_counter()
    loop(count, *args)
    return (time.perf_counter() - start) / count


def _setup(ranges, params=PARAMS):
    config = layout.pack_config(params)
    beams = layout.beam_table(ANGLE_MIN, INCREMENT, BEAMS)
    work = layout.Work()
    return config, beams, work


def test_reduce_compiled(benchmark):
    ranges = room_scan()
    config, beams, work = _setup(ranges)
    motion, extra = np.zeros(3), np.zeros(len(ranges))
    per = _per_call(_reduce_loop, 20000, ranges, beams, motion, config, work.best, work.info, extra)
    benchmark.extra_info["per_call_compiled_s"] = per
    run(benchmark, lambda: _reduce_loop(1000, ranges, beams, motion, config, work.best, work.info, extra),
        group="obstacle-reduce-720", rounds=50, iterations=1, warmup=2, what="reduce_scan x1000 in a compiled loop",
        baseline=True)


def test_reduce_python(benchmark):
    ranges = room_scan()
    config, beams, work = _setup(ranges)
    motion, extra = np.zeros(3), np.zeros(len(ranges))
    run(benchmark, lambda: reduce_scan(ranges, beams, 0.05, 8.0, motion, config, work.best, work.info, extra),
        group="obstacle-reduce-720", what="reduce_scan from Python")


def _tick_args(params=PARAMS, extra_margin=0.0, farther=0.0):
    """The tick's arguments on the ring scan (each range ``farther`` out), every beam with ``extra_margin``
    (> 0: every point moving)."""
    ranges = ring_scan() + farther
    config, beams, work = _setup(ranges, params)
    return (np.array([0.5, 0.3]), np.array([0.2, 0.0]), ranges, beams, np.zeros(3), config, np.zeros(2),
            np.zeros(2), work.best, work.G, work.h, work.u, work.slack, work.dual, work.fwork, work.iwork, work.info,
            np.full(len(ranges), extra_margin))


def test_tick_compiled(benchmark):
    args = _tick_args()
    _tick_loop(1, *args)
    assert args[-2][layout.INFO_ROWS] >= 60
    benchmark.extra_info["per_call_compiled_s"] = _per_call(_tick_loop, 5000, *args)
    run(benchmark, lambda: _tick_loop(1000, *args), group="obstacle-tick-64", rounds=30, iterations=1, warmup=2,
        what="tick (reduce 720 beams + 64 rows + projection) x1000 in a compiled loop")


def test_tick_python(benchmark):
    f = ObstacleFilter(PARAMS)
    f.set_scan_geometry(ANGLE_MIN, INCREMENT, BEAMS, 0.05, 8.0)
    ranges = ring_scan()
    assert f.filter((0.5, 0.3), (0.2, 0.0), ranges).rows >= 60
    run(benchmark, lambda: f.filter((0.5, 0.3), (0.2, 0.0), ranges), group="obstacle-tick-64",
        what="ObstacleFilter.filter from Python (tick with 720 beams, 64 rows)")


@pytest.mark.parametrize("what", ["projection only"])
def test_daqp_same_rows(benchmark, what):
    args = _tick_args()
    _tick_loop(1, *args)
    work_G, work_h = args[9], args[10]
    rows = int(args[-2][layout.INFO_ROWS])
    G, h = np.ascontiguousarray(work_G[:rows]), np.ascontiguousarray(work_h[:rows])
    lb, ub = np.array([PARAMS.v_min, -PARAMS.omega_max]), np.array([PARAMS.v_max, PARAMS.omega_max])
    metric = np.diag([1.0, PARAMS.omega_scale ** 2])  # the tick's: (v - v_nom)^2 + (omega_scale*(omega - omega_nom))^2
    problem = (metric, -metric @ np.array([0.5, 0.3]), G, np.concatenate([ub, h]), np.concatenate([lb, np.full(rows, -1e30)]),
               np.zeros(rows + 2, dtype=np.int32))
    x, _, flag, _ = daqp.solve(*problem)
    assert flag == 1 and np.allclose(x, args[11], atol=1e-9)  # the same answer as the tick's
    run(benchmark, lambda: daqp.solve(*problem), group="obstacle-tick-64", what="daqp.solve on the tick's rows",
        baseline=True)


def test_rows_and_projection_compiled(benchmark):
    args = _tick_args()
    _tick_loop(1, *args)
    (u_nom, velocity, _, _, _, config, lb, ub, best, G, h, u, slack, dual, fwork, iwork, info, _) = args
    loop_args = (best, int(config[layout.CONFIG_SECTORS]), velocity, config, u_nom, lb, ub, G, h, u, slack, dual, fwork,
                 iwork)
    benchmark.extra_info["per_call_compiled_s"] = _per_call(_rows_loop, 20000, *loop_args)
    run(benchmark, lambda: _rows_loop(1000, *loop_args), group="obstacle-rows-64", rounds=30, iterations=1, warmup=2,
        what="build_rows + project_into (~62 rows) x1000 in a compiled loop", baseline=True)


@pytest.mark.parametrize("escape_horizon", [0.0, 1.0])
def test_tick_relieved_compiled(benchmark, escape_horizon):
    # every point moving, its margin 0.3 m more than there is room for
    args = _tick_args(dataclasses.replace(PARAMS, obstacle_speed=0.3, escape_horizon=escape_horizon), 0.3)
    _tick_loop(1, *args)
    assert args[-2][layout.INFO_ROWS] >= 60 and args[-2][layout.INFO_MOVERS] >= 1
    benchmark.extra_info["movers_relieved"] = int(args[-2][layout.INFO_MOVERS])
    benchmark.extra_info["per_call_compiled_s"] = _per_call(_tick_loop, 500, *args)
    run(benchmark, lambda: _tick_loop(100, *args), group="obstacle-relieved-64", rounds=20, iterations=1, warmup=1,
        what=f"tick with every point moving and short, escape_horizon {escape_horizon} x100 in a compiled loop",
        baseline=escape_horizon == 0.0)


@pytest.mark.parametrize("escape_horizon, mover", [(0.0, None), (1.0, None), (1.0, (-0.1, 0.0, 0.05))])
def test_tick_coming_compiled(benchmark, escape_horizon, mover):
    args = _tick_args(dataclasses.replace(PARAMS, obstacle_speed=0.1, escape_horizon=escape_horizon), 1e-3, 0.1)
    if mover is not None:  # the movers' velocity known (coming straight on): each point's clearance two ways
        layout.set_mover_velocity(args[5], *mover)
    assert _tick_loop(1, *args) == 0 and args[-2][layout.INFO_ROWS] >= 45  # OPTIMAL: every margin kept
    assert args[-2][layout.INFO_MOVERS] == (3 if escape_horizon else 0)  # with the escape, it chose the command
    benchmark.extra_info["per_call_compiled_s"] = _per_call(_tick_loop, 2000, *args)
    known = "" if mover is None else ", the movers' velocity known"
    run(benchmark, lambda: _tick_loop(100, *args), group="obstacle-coming-51", rounds=30, iterations=1, warmup=1,
        what=f"tick with every point moving, margins kept, escape_horizon {escape_horizon}{known} x100 in a compiled loop",
        baseline=escape_horizon == 0.0)
