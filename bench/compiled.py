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
from safefilter.core.kernels import project_into, workspace

SIZES = ((1, 4), (2, 4), (6, 8), (16, 64))
INSTANCES = 64


@numba.njit(nogil=True)
def _loop(repeats, U, LB, UB, Gs, Hs, u, slack, dual, fwork, iwork):
    total = 0
    for _ in range(repeats):
        for i in range(U.shape[0]):
            total += project_into(U[i], LB[i], UB[i], Gs[i], Hs[i], u, slack, dual, fwork, iwork)
    return total


def _stacked(n, m):
    problems = [instance(n, m, seed=100 + i) for i in range(INSTANCES)]
    return [np.ascontiguousarray(np.stack([p[j] for p in problems])) for j in range(5)], problems


def core_time(n, m, repeats):
    arrays, _ = _stacked(n, m)
    out = (np.empty(n), np.empty(m), np.empty(m + n), *workspace())
    _loop(1, *arrays, *out)
    inner = max(1, int(2e4 / (n * m + 4)))  # ~ms per sample
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        _loop(inner, *arrays, *out)
        samples.append((time.perf_counter() - start) / (inner * INSTANCES))
    return float(np.median(samples))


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
    text = "\n".join(lines) + "\n"
    open(out, "w").write(text)
    print(text)


if __name__ == "__main__":
    main()
