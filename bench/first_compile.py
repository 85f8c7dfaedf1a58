"""The first ``CruiseFilter(...).step`` per configuration family with an empty numba cache, then warm.

    python bench/first_compile.py [index ...]     # all families, or the CONFIGS of these indices

Each configuration runs in a fresh interpreter with its own empty ``NUMBA_CACHE_DIR`` (so it
compiles everything that family needs, the shared kernels included), then once more on that
cache. Prints wall and CPU seconds (on a shared machine the CPU seconds are the better
estimate of an idle one's wall time) and whether the one-line notice was printed.
Not a pytest benchmark: a run takes minutes (the predictive families most of it).
"""

from __future__ import annotations

import os
import resource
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


def main(indices):
    for mode, kw in [CONFIGS[i] for i in indices] if indices else CONFIGS:
        cache = tempfile.mkdtemp(prefix="safefilter-first-")
        build = (BUILD_PRESET if mode == "preset" else BUILD).format(mode=mode, kw=kw)
        for label in ("empty", "warm"):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", SCRIPT.format(build=build)], capture_output=True,
                                  text=True, env=dict(os.environ, NUMBA_CACHE_DIR=cache))
            wall = time.perf_counter() - start
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
            notice = any(line.startswith("safefilter: compiling") for line in done.stderr.splitlines())
            print(f"{mode:9s} {kw[:40]:40s} {label:5s} cache: wall {wall:6.1f} s, cpu {cpu:6.1f} s, "
                  f"{'notice' if notice else 'silent'}; {done.stdout.strip()}", flush=True)
            if done.returncode:
                print(done.stderr[-2000:])


if __name__ == "__main__":
    main([int(i) for i in sys.argv[1:]])
