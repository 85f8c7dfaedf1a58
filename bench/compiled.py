"""The projection inside compiled code vs daqp's C solver, same instances, same run.

    python bench/compiled.py OUT.md [repeats]

For each size (n, m) in 1x4, 2x4, 6x8, 16x64: 64 feasible instances with active rows
(``_common.instance``, seeds 100..163). The core: a numba loop calling
``safefilter.core.kernels.project_into`` on all 64, timed ``repeats`` times; the row is the
median time per solve. The baselines are daqp's own C timer (``info["solve_time"]``, which
excludes Python and set-up) on the same instances: ``daqp.solve`` (cold active set, the work
the core does) and ``daqp.Model`` update + solve with the data unchanged (warm: daqp's best
case, zero or one iteration). Ratios are core / daqp of this run. Written as a markdown table.
"""

from __future__ import annotations

import sys
import time

import daqp
import numba
import numpy as np

from _common import instance
from safefilter.core.kernels import project_into, project_warm_into, workspace

SIZES = ((1, 4), (2, 4), (6, 8), (16, 64))
INSTANCES = 64


# The loops are compiled like the kernels they call (safefilter.core.kernels: no
# reference counting, _nrt=False): with numba's default, taking the views U[i] .. Hs[i]
# costs an atomic incref/decref pair each, ~60-110 ns per call measured here, which is
# the harness and not the projection (a compiled caller such as
# safefilter/cruise/prediction/horizon.py passes its own arrays).
_harness = numba.njit(nogil=True, _nrt=False)


@_harness
def _loop(repeats, U, LB, UB, Gs, Hs, u, slack, dual, fwork, iwork):
    total = 0
    for _ in range(repeats):
        for i in range(U.shape[0]):
            total += project_into(U[i], LB[i], UB[i], Gs[i], Hs[i], u, slack, dual, fwork, iwork)
    return total


@_harness
def _loop_warm(repeats, U, LB, UB, Gs, Hs, u, slack, dual, fwork, iwork):
    total = 0
    for _ in range(repeats):
        for i in range(U.shape[0]):
            total += project_warm_into(U[i], LB[i], UB[i], Gs[i], Hs[i], u, slack, dual, fwork, iwork)
    return total


STEPS = 256


def _sequence(n, m):
    """A slowly varying sequence (a control loop's ticks): one instance whose
    nominal drifts by 1e-3 per step along a fixed direction."""
    u_nom, lb, ub, G, h = instance(n, m, seed=100)
    direction = np.random.default_rng(7).standard_normal(n)
    U = np.ascontiguousarray([u_nom + 1e-3 * t * direction for t in range(STEPS)])
    return [U] + [np.ascontiguousarray(np.repeat(a[None], STEPS, axis=0)) for a in (lb, ub, G, h)]


def sequence_times(n, m, repeats):
    """Per step on the sequence: core cold, core warm, daqp.solve (cold) and
    daqp.Model (warm, f updated each step) C times; and whether warm = cold bit for bit."""
    arrays = _sequence(n, m)
    result = []
    answers = []
    for loop in (_loop, _loop_warm):
        out = (np.empty(n), np.empty(m), np.empty(m + n), *workspace())
        loop(1, *arrays, *out)
        inner = max(1, int(2e4 / (n * m + 4)) // 4)
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            loop(inner, *arrays, *out)
            samples.append((time.perf_counter() - start) / (inner * STEPS))
        result.append(float(np.median(samples)))
        us = []
        for t in range(STEPS):
            loop(1, *(a[t:t + 1] for a in arrays), *out)
            us.append(out[0].copy())
        answers.append(np.array(us))
    identical = bool(np.array_equal(answers[0], answers[1]))
    U, LB, UB, Gs, Hs = arrays
    bu = np.concatenate([UB[0], Hs[0]])
    bl = np.concatenate([LB[0], np.full(m, -1e30)])
    sense = np.zeros(n + m, dtype=np.int32)
    model = daqp.Model()
    model.setup(np.eye(n), -U[0], Gs[0], bu, bl, sense)
    cold, warm = [], []
    for t in range(STEPS):
        cold.append(daqp.solve(np.eye(n), -U[t], Gs[0], bu, bl, sense)[3]["solve_time"])
        model.update(f=-U[t])
        warm.append(model.solve()[3]["solve_time"])
    return (*result, float(np.median(cold)), float(np.median(warm)), identical)


def _stacked(n, m):
    problems = [instance(n, m, seed=100 + i) for i in range(INSTANCES)]
    return [np.ascontiguousarray(np.stack([p[j] for p in problems])) for j in range(5)], problems


def loop_time(loop, arrays, work, n, m, repeats):
    """Median time per solve of ``loop(inner, *arrays, *work)`` over the stacked instances
    (compiled first; ``inner`` sized for ~ms per sample)."""
    loop(1, *arrays, *work)
    inner = max(1, int(2e4 / (n * m + 4)))
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        loop(inner, *arrays, *work)
        samples.append((time.perf_counter() - start) / (inner * INSTANCES))
    return float(np.median(samples))


def core_time(n, m, repeats):
    arrays, _ = _stacked(n, m)
    return loop_time(_loop, arrays, (np.empty(n), np.empty(m), np.empty(m + n), *workspace()), n, m, repeats)


def daqp_times(n, m, repeats):
    _, problems = _stacked(n, m)
    cold, warm = [], []
    for u_nom, lb, ub, G, h in problems:
        bu = np.concatenate([ub, h])
        bl = np.concatenate([lb, np.full(m, -1e30)])
        sense = np.zeros(n + m, dtype=np.int32)
        model = daqp.Model()
        model.setup(np.eye(n), -u_nom, G, bu, bl, sense)
        model.solve()
        for _ in range(repeats):
            info = daqp.solve(np.eye(n), -u_nom, G, bu, bl, sense)[3]
            cold.append(info["solve_time"])
            model.update(f=-u_nom, bupper=bu)
            warm.append(model.solve()[3]["solve_time"])
    return float(np.median(cold)), float(np.median(warm))


def _fmt(seconds):
    return f"{seconds * 1e9:.0f} ns" if seconds < 1e-6 else f"{seconds * 1e6:.2f} us"


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    out = argv[0]
    repeats = int(argv[1]) if len(argv) > 1 else 31
    lines = [
        "### Projection inside compiled code (per solve, median; 64 instances per size)",
        "",
        "| n x m | core project_into | daqp.solve C time (cold) | daqp.Model C time (warm) "
        "| core / daqp cold | core / daqp warm |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for n, m in SIZES:
        core = core_time(n, m, repeats)
        cold, warm = daqp_times(n, m, repeats)
        lines.append(f"| {n} x {m} | {_fmt(core)} | {_fmt(cold)} | {_fmt(warm)} | {core / cold:.2f} | {core / warm:.2f} |")
    lines += [
        "",
        f"### Slowly varying sequence inside compiled code (per step, median; {STEPS} steps, nominal drifting 1e-3 per step)",
        "",
        "| n x m | core cold | core warm_start | warm = cold bit for bit | daqp.solve C (cold) "
        "| daqp.Model C (warm) | core warm / daqp cold | core warm / daqp warm |",
        "|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for n, m in SIZES[1:]:
        core_cold, core_warm, cold, warm, identical = sequence_times(n, m, repeats)
        lines.append(f"| {n} x {m} | {_fmt(core_cold)} | {_fmt(core_warm)} | {'yes' if identical else 'NO'} "
                     f"| {_fmt(cold)} | {_fmt(warm)} | {core_warm / cold:.2f} | {core_warm / warm:.2f} |")
    text = "\n".join(lines) + "\n"
    open(out, "w").write(text)
    print(text)


if __name__ == "__main__":
    main()
