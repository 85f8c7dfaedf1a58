"""The work a cold solve does, and what one step of it costs: the core next to daqp.

    python bench/iterations.py OUT.md [repeats]

Both are dual active-set methods started at the unconstrained minimiser ``u_nom``: every
iteration adds the most violated row (after scanning all ``m + 2n`` rows and bounds at the
current point) or drops one whose multiplier reached zero. On the instances of
``compiled.py`` (``_common.instance``, seeds 100..163) this script counts, per instance:

- the rows active at the answer;
- the core's additions and drops in its lean search (``fast_path._find_active_set``:
  the smallest iteration limit under which it finishes is ``additions + 1``, and
  ``drops = additions - active``);
- daqp's iterations (``info["iterations"]``, additions and drops alike);

and times the cold solve of each (the core: ``project_into`` in a compiled loop; daqp: its C
timer), giving the time per iteration of each, next to a textbook Goldfarb-Idnani without
safeguards in numba (``plain_gi.py``, its answers checked against the core's to 1e-9). Medians
over the 64 instances; a markdown table.
Why it matters: a cold target ``T`` for a size needs ``T / iterations`` per step, and every step
reads at least the ``(m + 2n) x n`` numbers of the scan.
"""

from __future__ import annotations

import sys

import daqp
import numpy as np

from _common import instance
import plain_gi
from compiled import INSTANCES, _fmt, _stacked, core_time, daqp_times, loop_time
from safefilter.core import project
from safefilter.core import fast_path
from safefilter.core.kernels import _IOFF_ACT, _IOFF_FLAG, _IOFF_ROWMAP, _OFF_A, _OFF_J, workspace

SIZES = ((2, 4), (6, 8), (16, 64))


def core_counts(u_nom, lb, ub, G, h):
    """``(additions, drops, active)`` of the core's lean search on one instance."""
    n, m = u_nom.shape[0], G.shape[0]
    fwork, iwork = workspace()
    w = fwork[_OFF_A:_OFF_J]
    act = iwork[_IOFF_ACT:_IOFF_FLAG]
    flag = iwork[_IOFF_FLAG:_IOFF_ROWMAP]
    assert fast_path._setup(G, h, n, m, w)
    for limit in range(1, 4 * (n + m) + 17):
        q = fast_path._find_active_set(u_nom, lb, ub, n, m, w, act, flag, limit)
        if q >= 0:
            additions = limit - 1
            return additions, additions - q, q
    raise RuntimeError("the lean search did not finish")


def daqp_iterations(u_nom, lb, ub, G, h):
    n, m = u_nom.shape[0], G.shape[0]
    bu = np.concatenate([ub, h])
    bl = np.concatenate([lb, np.full(m, -1e30)])
    info = daqp.solve(np.eye(n), -u_nom, G, bu, bl, np.zeros(n + m, dtype=np.int32))[3]
    return info["iterations"]


def plain_time(n, m, repeats):
    """Median time per solve of :mod:`plain_gi` over the 64 instances (its answers checked first)."""
    arrays, problems = _stacked(n, m)
    work = plain_gi.work_arrays(n, m)
    for problem in problems:
        assert plain_gi.solve(*problem, *work) >= 0
        assert np.max(np.abs(work[0] - project(*problem)[0])) < 1e-9
    return loop_time(plain_gi.loop, arrays, work, n, m, repeats)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    out = argv[0]
    repeats = int(argv[1]) if len(argv) > 1 else 31
    lines = [
        "### Work of a cold solve: iterations, and time per iteration (medians over 64 instances)",
        "",
        "| n x m | rows scanned per step | active at the answer | core additions + drops | daqp iterations "
        "| core cold | daqp cold (C) | textbook GI (numba, no safeguards) | core per iteration "
        "| daqp per iteration |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, m in SIZES:
        counts = np.array([core_counts(*instance(n, m, seed=100 + i)) for i in range(INSTANCES)])
        daqp_its = np.array([daqp_iterations(*instance(n, m, seed=100 + i)) for i in range(INSTANCES)])
        core_its = counts[:, 0] + counts[:, 1]
        core = core_time(n, m, repeats)
        cold, _warm = daqp_times(n, m, repeats)
        plain = plain_time(n, m, repeats)
        lines.append(
            f"| {n} x {m} | {m + 2 * n} | {np.median(counts[:, 2]):.0f} "
            f"| {np.median(counts[:, 0]):.0f} + {np.median(counts[:, 1]):.0f} | {np.median(daqp_its):.0f} "
            f"| {_fmt(core)} | {_fmt(cold)} | {_fmt(plain)} | {_fmt(core / np.median(core_its))} "
            f"| {_fmt(cold / np.median(daqp_its))} |")
    text = "\n".join(lines) + "\n"
    open(out, "w").write(text)
    print(text)


if __name__ == "__main__":
    main()
