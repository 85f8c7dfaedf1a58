"""Calling daqp's C API from a cached numba kernel: a probe for a horizon QP that compiles none of the core.

    NUMBA_CACHE_DIR=/tmp/probe python research/daqp_from_numba.py    # twice: the second run loads the cache

daqp's wheel exports its C functions (``nm -D`` on the extension lists ``daqp_quadprog``,
``daqp_default_settings`` ...). Loaded into LLVM's symbol table (``load_library_permanently``), a
numba intrinsic calls them by name, so the kernel caches (a ctypes function pointer would be a
dynamic global, which numba does not cache). The probe fills a ``DAQPSettings`` with
``daqp_default_settings`` and prints its first fields (``primal_tol``, ``dual_tol``, ``zero_tol``,
``pivot_tol``, ``progress_tol``) and whether the kernel came from the cache. The struct layouts of
the installed daqp are not checked here: a solver built on this must take them from that version's
headers.
"""

import time

import daqp
import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

llvm.load_library_permanently(daqp.__file__)


@intrinsic
def _default_settings(typingctx, address):
    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        function = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [pointer]),
                                                  "daqp_default_settings")
        builder.call(function, [builder.inttoptr(args[0], pointer)])
        return context.get_dummy_value()

    return types.void(types.intp), codegen


@njit(cache=True)
def fill(buffer):
    _default_settings(buffer.ctypes.data)
    return buffer[0]


if __name__ == "__main__":
    start = time.perf_counter()
    settings = np.zeros(32)
    fill(settings)
    print(f"first fields {settings[:5]}, {time.perf_counter() - start:.2f} s, from the cache: {bool(fill.stats.cache_hits)}")
