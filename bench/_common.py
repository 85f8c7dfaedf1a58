"""Problem instances and the benchmark helper shared by the bench files."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: calls per timed round for sub-10-us functions: the round mean hides the
#: ~60 ns perf_counter overhead, and a stall of one call still shows in p99
#: (diluted by this factor; see bench/README.md).
FAST_ITER = 10


def run(benchmark, fn, *, group, name_extra=None, rounds=3000, iterations=FAST_ITER, warmup=200, **info):
    """``benchmark.pedantic`` with fixed rounds/iterations (so raw data = per-call means of each round)."""
    benchmark.group = group
    benchmark.extra_info.update(info)
    benchmark.extra_info["iterations"] = iterations
    for _ in range(warmup):
        fn()
    return benchmark.pedantic(fn, rounds=rounds, iterations=iterations, warmup_rounds=1)


def instance(n: int, m: int, seed: int = 1):
    """A feasible projection problem with active rows: box [-1, 1], rows through a point of the box,
    ``u_nom`` far outside. Returns ``(u_nom, lb, ub, G, h)`` as C-contiguous float64."""
    rng = np.random.default_rng(seed)
    G = rng.standard_normal((m, n))
    u0 = rng.uniform(-0.5, 0.5, n)
    h = G @ u0 + rng.uniform(0.0, 0.3, m)
    u_nom = 2.0 * rng.standard_normal(n)
    # make sure the nominal violates at least a few rows
    for _ in range(100):
        if np.sum(G @ u_nom > h) >= min(2, m) and np.any(np.abs(u_nom) > 1):
            break
        u_nom = 2.0 * rng.standard_normal(n)
    lb, ub = -np.ones(n), np.ones(n)
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in (u_nom, lb, ub, G, h))


def instance_1d():
    """The cruise tick's shape: one input, one row, the row active (u_nom above the row's limit)."""
    u_nom = np.array([0.35])
    lb, ub = np.array([0.1]), np.array([0.4])
    G = np.array([[4.0]])  # xi*k/tau
    h = np.array([1.0])  # row limit u <= 0.25
    return u_nom, lb, ub, G, h


# --------------------------------------------------------------------------- node processes (the e2e benches)
# the ROS tests' own process helpers: loopback discovery, a domain of its own, SIGINT then kill
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "ros" / "dds"))
from helpers import ros_args, ros_env, stop  # noqa: E402

#: Stop a node of :func:`start_node`: SIGINT (its own shutdown), kill after 10 s; returns the exit code.
stop_node = stop


def start_node(command: list, params: dict, domain: int, log_path):
    """Start ``python command --ros-args -p k:=v ...`` with its output in ``log_path``; stop it with
    :func:`stop_node` (``tests/ros/dds/helpers.py``'s ``start``, for a script as well as a module)."""
    log = open(log_path, "w")
    proc = subprocess.Popen([sys.executable, *command, *ros_args(params)], env=ros_env(domain), stdout=log,
                            stderr=subprocess.STDOUT)
    proc._log_file = log  # closed by stop_node
    return proc


class Participant:
    """The bench's own ROS 2 participant in ``domain`` on loopback: ``node`` and ``ex`` (a
    single-threaded executor) in a context of their own; :meth:`close` cleans up."""

    def __init__(self, domain: int, name: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def close(self):
        import rclpy

        self.node.destroy_node()
        self.ex.shutdown()
        rclpy.shutdown(context=self.ctx)


def spin_until(executor, done, timeout: float) -> bool:
    """Spin ``executor`` until ``done()`` holds (True) or ``timeout`` seconds have passed (False)."""
    end = time.monotonic() + timeout
    while not done():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


# --------------------------------------------------------------------------- the adaptive tick's replay (bench_adaptive, bench_real_rows)
def adaptive_closed_loop(params, n, plant=(0.1, 1.4), seed=0, age=0.0):
    """A closed-loop ``adaptive`` run of ``n`` ticks on the first-order ``plant``, noise 2 mm / 2 mm/s,
    a front with a slow sine speed: ``(mem0, arrays, u)``, ``mem0`` the filter's state after arming,
    ``arrays`` the measurements ``(s, p, v, p_f, v_f, a_f)`` of each tick, ``u`` its commands. ``age``:
    the odometry's age told to the real robot's row (``params.real_rows``)."""
    from safefilter import CruiseFilter
    from safefilter.cruise import tick as ck

    f = CruiseFilter(params, mode="adaptive")
    f.reset(0.5)
    if params.real_rows:
        f._mem[ck.MEASUREMENT_AGE] = age
    mem0 = f._mem.copy()
    rng = np.random.default_rng(seed)
    tau, k = plant
    dt = params.dt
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


def replay_step(f, arrays, *extra):
    """A call of ``f.step`` on the next row of ``arrays`` (and ``extra`` arguments), back to ``f``'s
    state of now after the last row, so that every round replays the same run."""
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
        return step(*rows[i], *extra)

    return call


def replay_loop(f, start, arrays, u_run=None):
    """A call of ``run_ticks`` over all of ``arrays`` from the state ``start``; with ``u_run`` (the
    run's commands) the replay is checked first to be the run, not falsified."""
    from safefilter.cruise import tick as ck

    mem, work = f._mem, f._work
    n = len(arrays[0])
    out_u, out_status = np.zeros(n), np.zeros(n, dtype=np.int64)
    if u_run is not None:
        mem[:] = start
        ck.run_ticks(mem, work, *arrays, out_u, out_status)
        np.testing.assert_array_equal(out_u, u_run)  # the replay is the run
        assert not ck.falsified(mem)

    def call():
        mem[:] = start
        return ck.run_ticks(mem, work, *arrays, out_u, out_status)

    return call
