"""Where a family's first compilation goes: numba's compile events, per function, nested.

    NUMBA_CACHE_DIR=$(mktemp -d) python bench/compile_breakdown.py [mode] [keyword=value ...]
    NUMBA_CACHE_DIR=$(mktemp -d) python bench/compile_breakdown.py preset NAME

e.g. ``adaptive sampling=exact invariant=braking nominal=predictive graded_blocks=1 block=16
horizon_rows=rate horizon_margin=0.0 horizon_caution=1.0 alpha1=30.0``, or ``preset real``. Run it
on an empty cache (a cached function is loaded, not compiled, and shows no time). Prints the total
CPU seconds, then per compiled function (over 0.3 s) its CPU seconds with what it compiles first,
its own part, and the part of that spent holding numba's LLVM lock (optimising and generating
machine code: numba links every callee into its caller's module and runs LLVM over the whole
module again). A predictive family's horizon QP is compiled first, in this process, and shown on a
line of its own.
Not a pytest benchmark; bench/README.md ("First compilation") has a run.
"""

from __future__ import annotations

import ast
import sys
import time

from numba.core import event


class _Compiles(event.Listener):
    def __init__(self):
        self.stack, self.rows = [], []

    def on_start(self, ev):
        self.stack.append([getattr(ev.data.get("dispatcher"), "py_func", None), time.process_time(), 0.0, 0.0])

    def on_end(self, ev):
        function, start, llvm, children = self.stack.pop()
        total = time.process_time() - start
        self.rows.append((len(self.stack), total, total - children, llvm, getattr(function, "__qualname__", "?")))
        if self.stack:
            self.stack[-1][3] += total


class _LlvmLock(event.Listener):
    def __init__(self, compiles):
        self.compiles, self.start = compiles, 0.0

    def on_start(self, ev):
        self.start = time.process_time()

    def on_end(self, ev):
        if self.compiles.stack:
            self.compiles.stack[-1][2] += time.process_time() - self.start


def main(argv):
    mode = argv[0] if argv else "hocbf"
    kw = {}
    for item in argv[1:] if mode != "preset" else ():
        key, value = item.split("=", 1)
        try:
            kw[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            kw[key] = value
    compiles = _Compiles()
    event.register("numba:compile", compiles)
    event.register("numba:llvm_lock", _LlvmLock(compiles))
    start = time.process_time()
    from safefilter import PAPER, CruiseFilter, preset

    if mode == "preset":
        params, mode = preset(argv[1])
    else:
        params = PAPER.params.replace(**{**dict(tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4), **kw})
    horizon = 0.0
    if params.nominal == "predictive":
        # here, not in the second process a first tick would start for it (family._compile)
        from safefilter.cruise.prediction import entry

        before = time.process_time()
        entry.link()
        horizon = time.process_time() - before
    CruiseFilter(params, mode=mode).step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
    print(f"total {time.process_time() - start:.1f} s CPU (imports, compilation, one step)")
    if horizon:
        print(f"{horizon:6.1f}  the horizon QP's C function (entry.link; a cfunc, no compile events)")
    print("   with  own  (LLVM)  function")
    for depth, total, own, llvm, name in compiles.rows:
        if total > 0.3:
            print(f"{total:6.1f} {own:5.1f} ({llvm:5.1f})  {'  ' * depth}{name}")


if __name__ == "__main__":
    main(sys.argv[1:])
