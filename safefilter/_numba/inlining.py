"""numba's IR inlining without its two throw-away copies of the callee.

For each call of an ``inline="always"`` function numba builds the callee's IR afresh and then
``inline_ir`` deep-copies it twice: once to mutate it, once to return an original that the untyped
inlining pass drops. With the tick's nested stages that was most of a family's first compilation
(16 of the 20 CPU seconds of ``robust`` / exact's two entry points). :func:`skip_fresh_copies`
skips those two copies and nothing else; the compiled code is the same, and on a numba whose
``inline_function`` differs the patch stands down (slower, not wrong). docs/architecture.md,
"Compiled code and its cache".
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
