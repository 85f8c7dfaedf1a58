"""The first ``CruiseFilter(...).step`` per configuration family with an empty numba cache, then warm.

    python bench/first_compile.py [index ...]     # all families, or the CONFIGS of these indices
    python bench/first_compile.py --trees OLD NEW --rounds 4 [index ...]   # two trees, alternating

Each configuration runs in a fresh interpreter with its own empty ``NUMBA_CACHE_DIR`` (so it
compiles everything that family needs, the shared kernels included), then once more on that
cache. Prints wall and CPU seconds (on a shared machine the CPU seconds are the better
estimate of an idle one's wall time) and whether the one-line notice was printed.
With ``--trees`` each configuration runs on an empty cache only, with ``PYTHONPATH`` on each tree
in turn (e.g. a ``git worktree`` of the commit before), the order reversed every other round, from
a scratch working directory (the current one would come first on ``sys.path``); it prints each
tree's CPU seconds and their median, and the median wall seconds. On a shared machine whose speed
drifts within the hour, only such side-by-side runs compare two versions.
Not a pytest benchmark: a run takes minutes (the predictive families most of it).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

LEARNED = ("sampling='exact', invariant='braking', nominal='predictive', graded_blocks=1, block=16, "
           "horizon_rows='rate', horizon_margin=0.0, horizon_caution=1.0, alpha1=30.0")
CONFIGS = [
    ("paper", ""),
    ("hocbf", ""),
    ("robust", ""),
    ("robust", "sampling='exact', invariant='braking'"),
    ("adaptive", "sampling='exact'"),
    ("hocbf", "nominal='predictive'"),
    ("adaptive", LEARNED),
    ("preset", "learned"),
    ("preset", "real"),
]
SCRIPT = """
import time
t0 = time.perf_counter()
from safefilter import CruiseFilter, PAPER, preset
{build}
r = f.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
print(f"{{time.perf_counter() - t0:.1f}} s from the import to the first step")
"""
BUILD = ("P = PAPER.params.replace(tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4, {kw})\n"
         "f = CruiseFilter(P, mode={mode!r})")
BUILD_PRESET = "f = CruiseFilter(*preset({kw!r}))"  # a preset as the README gives it


def _cpu_of(command, env, cwd=None):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=cwd)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return done, wall, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def _script(mode, kw):
    build = (BUILD_PRESET if mode == "preset" else BUILD).format(mode=mode, kw=kw)
    return SCRIPT.format(build=build)


def side_by_side(trees, rounds, indices):
    """Empty-cache first steps of each configuration on each tree, alternating."""
    cpu, walls = {}, {}
    for r in range(rounds):
        for index in indices or range(len(CONFIGS)):
            mode, kw = CONFIGS[index]
            for tree in trees if r % 2 == 0 else trees[::-1]:
                env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="safefilter-first-"),
                           PYTHONPATH=os.path.abspath(tree))
                done, wall, seconds = _cpu_of([sys.executable, "-c", _script(mode, kw)], env,
                                               cwd=tempfile.mkdtemp(prefix="safefilter-cwd-"))
                if done.returncode:
                    print(done.stderr[-2000:])
                cpu.setdefault((index, tree), []).append(seconds)
                walls.setdefault((index, tree), []).append(wall)
                print(f"round {r + 1}: {mode:9s} {kw[:40]:40s} {tree}: wall {wall:6.1f} s, cpu {seconds:6.1f} s",
                      flush=True)
    for (index, tree), runs in cpu.items():
        mode, kw = CONFIGS[index]
        print(f"{mode:9s} {kw[:40]:40s} {tree}: cpu {', '.join(f'{x:.1f}' for x in runs)}; "
              f"median {statistics.median(runs):.1f} s; wall median {statistics.median(walls[index, tree]):.1f} s")


def main(indices):
    for mode, kw in [CONFIGS[i] for i in indices] if indices else CONFIGS:
        cache = tempfile.mkdtemp(prefix="safefilter-first-")
        for label in ("empty", "warm"):
            done, wall, cpu = _cpu_of([sys.executable, "-c", _script(mode, kw)],
                                      dict(os.environ, NUMBA_CACHE_DIR=cache))
            notice = any(line.startswith("safefilter: compiling") for line in done.stderr.splitlines())
            print(f"{mode:9s} {kw[:40]:40s} {label:5s} cache: wall {wall:6.1f} s, cpu {cpu:6.1f} s, "
                  f"{'notice' if notice else 'silent'}; {done.stdout.strip()}", flush=True)
            if done.returncode:
                print(done.stderr[-2000:])


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("indices", nargs="*", type=int, help="indices of CONFIGS (default: all)")
    parser.add_argument("--trees", nargs="+", help="source trees to compare, side by side")
    parser.add_argument("--rounds", type=int, default=4, help="rounds of --trees (default 4)")
    args = parser.parse_args()
    if args.trees:
        side_by_side(args.trees, args.rounds, args.indices)
    else:
        main(args.indices)
