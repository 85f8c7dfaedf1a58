"""The horizon QP's cold solve by daqp (Arnström, Bemporad, Axehill 2022), its C library called from
compiled code.

daqp's wheel exports its C API. Loaded into LLVM's symbol table, a numba intrinsic calls
``daqp_quadprog`` by name, so the kernels that call it cache like any other (a ctypes function
pointer would not). The horizon QP then compiles none of the projection core, and a predictive
family's first compilation takes less than half as long (bench/README.md, "First compilation"). The structs
are laid out as in daqp 0.11's ``csrc/include/types.h`` and ``api.h`` on a 64-bit machine; the
version is pinned in pyproject.toml, and tests/cruise/test_daqp_call.py checks the answers
against daqp's own Python interface.
"""

import daqp
import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from safefilter._numba import kernel_inline

llvm.load_library_permanently(daqp.__file__)

#: ``DAQPProblem``: ``int n, m, ms``; ``double *H, *f, *A, *bupper, *blower``; ``int *sense,
#: *break_points``; ``int nh, problem_type`` (80 bytes, in 8-byte words).
PROBLEM_WORDS = 10
#: ``DAQPSettings``: 5 tolerances, ``int cycle_tol, iter_limit``, 11 doubles, ``int eq_reduction,
#: presolve`` (136 bytes).
SETTINGS_WORDS = 17
#: ``DAQPResult``: ``double *x, *lam``; ``fval, soft_slack``; ``int exitflag, iter, nodes``;
#: ``solve_time, setup_time`` (64 bytes).
RESULT_WORDS = 8
_OFF_SETTINGS = PROBLEM_WORDS
_OFF_RESULT = _OFF_SETTINGS + SETTINGS_WORDS
_OFF_ARRAYS = _OFF_RESULT + RESULT_WORDS
_SETTINGS_EQ_REDUCTION = 32  # the int fields at bytes 128 and 132
_SETTINGS_PRESOLVE = 33
_EQ_REDUCTION_OFF = -1


def buffer_size(m):
    """Words of the buffer :func:`project` needs for ``m`` rows."""
    return _OFF_ARRAYS + 2 * m


#: daqp's exit flags that carry an optimal point (``DAQP_EXIT_OPTIMAL``, ``_SOFT_OPTIMAL``).
_EXIT_OPTIMAL = 1
_EXIT_SOFT_OPTIMAL = 2

_POINTER = ir.IntType(8).as_pointer()


@intrinsic
def _quadprog(typingctx, result, problem, settings):
    def codegen(context, builder, signature, args):
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [_POINTER] * 3), "daqp_quadprog")
        builder.call(function, [builder.inttoptr(a, _POINTER) for a in args])
        return context.get_dummy_value()

    return types.void(types.intp, types.intp, types.intp), codegen


@intrinsic
def _default_settings(typingctx, settings):
    def codegen(context, builder, signature, args):
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [_POINTER]), "daqp_default_settings")
        builder.call(function, [builder.inttoptr(args[0], _POINTER)])
        return context.get_dummy_value()

    return types.void(types.intp), codegen


@intrinsic
def _store(typingctx, address, index, value):
    """``((T *) address)[index] = value``, ``T`` the integer type of ``value``: a field of daqp's
    structs (in place of ``buffer.view(np.int32)``, whose overload took ~0.5 s to compile)."""
    if not isinstance(value, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        pointer = builder.inttoptr(args[0], context.get_value_type(signature.args[2]).as_pointer())
        builder.store(args[2], builder.gep(pointer, [args[1]]))
        return context.get_dummy_value()

    return types.void(types.intp, types.intp, value), codegen


@intrinsic
def _load_int32(typingctx, address, index):
    """``((int32_t *) address)[index]``."""
    def codegen(context, builder, signature, args):
        pointer = builder.inttoptr(args[0], ir.IntType(32).as_pointer())
        return builder.load(builder.gep(pointer, [args[1]]))

    return types.int32(types.intp, types.intp), codegen


@kernel_inline
def project(w_nom, G, h, w, lam, buffer):
    """``w = argmin 1/2 ||w - w_nom||^2  s.t.  G w <= h``, with the rows' multipliers in ``lam[:m]``.

    With ``x = w - w_nom`` it is daqp's least-distance problem ``min 1/2 ||x||^2  s.t.
    G x <= h - G w_nom`` (``H`` and ``f`` NULL: no factorisation), solved by ``daqp_quadprog``.
    True when daqp found the optimum; False otherwise (an empty set, its iteration limit), and then
    ``w`` and ``lam`` mean nothing. ``buffer`` holds :func:`buffer_size` words; every input must be
    finite (the caller checks)."""
    n = w_nom.shape[0]
    m = h.shape[0]
    upper = buffer[_OFF_ARRAYS:_OFF_ARRAYS + m]
    lower = buffer[_OFF_ARRAYS + m:_OFF_ARRAYS + 2 * m]
    for row in range(m):
        x = h[row]
        for i in range(n):
            x -= G[row, i] * w_nom[i]
        upper[row] = x
        lower[row] = -np.inf
    problem = buffer[0:PROBLEM_WORDS].ctypes.data
    _store(problem, 0, np.int32(n))
    _store(problem, 1, np.int32(m))
    _store(problem, 2, np.int32(0))  # ms, simple bounds: none, U is among the rows
    _store(problem, 3, np.int32(0))
    _store(problem, 2, np.int64(0))  # H: the identity of a least-distance problem (words from here)
    _store(problem, 3, np.int64(0))  # f
    _store(problem, 4, np.int64(G.ctypes.data))  # row-major m x n, as daqp reads A
    _store(problem, 5, np.int64(upper.ctypes.data))
    _store(problem, 6, np.int64(lower.ctypes.data))
    _store(problem, 7, np.int64(0))  # sense: every row an ordinary inequality
    _store(problem, 8, np.int64(0))  # break_points: not hierarchical
    _store(problem, 18, np.int32(0))  # nh
    _store(problem, 19, np.int32(0))  # problem_type: a QP
    settings = buffer[_OFF_SETTINGS:_OFF_RESULT].ctypes.data
    _default_settings(settings)
    _store(settings, _SETTINGS_EQ_REDUCTION, np.int32(_EQ_REDUCTION_OFF))  # no equality rows to eliminate
    _store(settings, _SETTINGS_PRESOLVE, np.int32(0))  # presolve is for binary rows
    result = buffer[_OFF_RESULT:_OFF_ARRAYS].ctypes.data
    _store(result, 0, np.int64(w.ctypes.data))
    _store(result, 1, np.int64(lam.ctypes.data))
    _store(result, 8, np.int32(0))  # exitflag
    _quadprog(result, problem, settings)
    exitflag = _load_int32(result, 8)
    for i in range(n):
        w[i] += w_nom[i]
    return exitflag == _EXIT_OPTIMAL or exitflag == _EXIT_SOFT_OPTIMAL
