"""numba's IR inlining without the copies of a freshly built callee (safefilter._numba.inlining).

The golden ticks (tests/cruise, bit for bit) check the package's own code; these check the
patch on small functions: inlined callees at several call sites, nested, with closure constants
and pruned branches; and the typed overload inliner, whose callee IR numba reuses, still copying.
"""

import copy

import numpy as np
from numba import njit
from numba.core import inline_closurecall
from numba.extending import overload

from safefilter._numba import inlining


def test_the_patch_is_installed_on_this_numba():
    # if numba's inline_function changes, the patch stands down: compiling gets ~4x slower
    assert inlining.skip_fresh_copies()
    assert inline_closurecall.InlineWorker.inline_function is inlining._inline_function


@njit(inline="always")
def _leaf(x, sign):
    if sign > 0:
        return x * x + 1.0
    return -x


@njit(inline="always")
def _middle(x, sign):
    a = _leaf(x, sign)
    b = _leaf(a - x, -sign)
    for i in range(3):
        a += _leaf(float(i), sign)
    return a + b


def _family(sign):
    def outer(x, y):
        return _middle(x, sign) * _middle(y, sign) - _middle(x + y, -sign)
    return njit(outer)


def test_nested_inlining_at_several_call_sites_gives_python_s_answers():
    xs = np.linspace(-2.0, 3.0, 11)
    for sign in (1, -1):
        compiled = _family(sign)
        python = compiled.py_func
        for x in xs:
            for y in xs[::3]:
                assert compiled(x, y) == python(x, y), (sign, x, y)


def _twice(x):
    raise NotImplementedError  # only its overload is compiled


@overload(_twice, inline="always")
def _twice_overload(x):
    def impl(x):
        y = x + 1.0
        return 2.0 * y
    return impl


@njit
def _uses_the_overload_three_times(a, b):
    return _twice(a) - _twice(b) + _twice(a * b)


def test_the_typed_overload_inliner_still_copies_the_ir_it_reuses():
    # numba keeps the overload's IR and inlines a copy at each site: without the copy the second
    # site would rename the first one's variables
    for a, b in ((1.0, 2.0), (-3.5, 0.25), (0.0, 7.0)):
        expected = 2.0 * (a + 1.0) - 2.0 * (b + 1.0) + 2.0 * (a * b + 1.0)
        assert _uses_the_overload_three_times(a, b) == expected


def test_deepcopy_is_copy_s_own_outside_the_untyped_inliner():
    shim = inline_closurecall.copy
    assert isinstance(shim, inlining._CopyModule)
    thing = {"a": [1, 2]}
    copied = shim.deepcopy(thing)
    assert copied == thing and copied is not thing and copied["a"] is not thing["a"]
    assert shim.copy is copy.copy
