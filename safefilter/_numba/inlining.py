"""numba's IR inlining without its two throw-away copies of the callee.

Most of a family's first compilation is numba inlining the ``inline="always"`` stages into the
tick (docs/architecture.md, "Compile time"). For each call site numba builds the callee's IR
afresh from its bytecode (``InlineWorker.run_untyped_passes``) and then ``inline_ir`` deep-copies
it twice, block by block: once to mutate it, once to return the unmutated original. The untyped
inlining pass (``InlineInlinables``, the only caller of ``inline_function``) drops the original,
and the IR it mutates was built for this call alone, so both copies are pure cost. The stages
nest (tick -> prepare -> rows -> helpers), so a family copies the same statements many times
over: about two thirds of its compilation.

:func:`skip_fresh_copies` makes ``inline_function`` run ``inline_ir`` with ``copy.deepcopy``
returning its argument. The inlined IR is the same statements in the same order, so the code is
the same (the golden ticks check it bit for bit). Every other deep copy in numba is untouched:
``inline_ir`` called by the typed overload inliner copies IR that numba keeps and reuses, so it
still copies. The patch is applied only to the numba whose ``inline_function`` it was written
against (the version pin in pyproject.toml); on another it does nothing and compiling is slower,
not wrong.
"""

from __future__ import annotations

import copy
import threading

_state = threading.local()


class _CopyModule:
    """The ``copy`` module as ``numba.core.inline_closurecall`` sees it: ``deepcopy`` is the
    identity while :func:`_inline_function` inlines a freshly built callee, else ``copy``'s own."""

    def deepcopy(self, x, memo=None):
        if getattr(_state, "fresh", False):
            return x
        return copy.deepcopy(x, memo)

    def __getattr__(self, name):
        return getattr(copy, name)


def _inline_function(self, caller_ir, block, i, function, arg_typs=None):
    # numba's InlineWorker.inline_function, with the copies of the fresh callee IR skipped
    callee_ir = self.run_untyped_passes(function)
    freevars = function.__code__.co_freevars
    previous = getattr(_state, "fresh", False)
    _state.fresh = True
    try:
        return self.inline_ir(caller_ir, block, i, callee_ir, freevars, arg_typs=arg_typs)
    finally:
        _state.fresh = previous


#: The names numba's own ``inline_function`` uses: the patch replaces only that body.
_EXPECTED_NAMES = ("run_untyped_passes", "__code__", "co_freevars", "inline_ir")


def skip_fresh_copies() -> bool:
    """Install the patch (once). Returns whether it is installed."""
    from numba.core import inline_closurecall

    worker = inline_closurecall.InlineWorker
    if worker.inline_function is _inline_function:
        return True
    original = worker.inline_function
    if (inline_closurecall.copy is not copy or original.__code__.co_names != _EXPECTED_NAMES
            or original.__code__.co_varnames[:6] != _inline_function.__code__.co_varnames[:6]):
        return False
    inline_closurecall.copy = _CopyModule()
    worker.inline_function = _inline_function
    return True
