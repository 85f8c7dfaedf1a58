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
    problem = buffer[0:PROBLEM_WORDS]
    problem_int = problem.view(np.int32)
    problem_address = problem.view(np.int64)
    problem_int[0] = n
    problem_int[1] = m
    problem_int[2] = 0  # simple bounds: none, U is among the rows
    problem_int[3] = 0
    problem_address[2] = 0  # H: the identity of a least-distance problem
    problem_address[3] = 0  # f
    problem_address[4] = G.ctypes.data  # row-major m x n, as daqp reads A
    problem_address[5] = upper.ctypes.data
    problem_address[6] = lower.ctypes.data
    problem_address[7] = 0  # sense: every row an ordinary inequality
    problem_address[8] = 0  # break_points: not hierarchical
    problem_int[18] = 0  # nh
    problem_int[19] = 0  # problem_type: a QP
    settings = buffer[_OFF_SETTINGS:_OFF_RESULT]
    _default_settings(settings.ctypes.data)
    settings_int = settings.view(np.int32)
    settings_int[_SETTINGS_EQ_REDUCTION] = _EQ_REDUCTION_OFF  # no equality rows to eliminate
    settings_int[_SETTINGS_PRESOLVE] = 0  # presolve is for binary rows
    result = buffer[_OFF_RESULT:_OFF_ARRAYS]
    result_address = result.view(np.int64)
    result_address[0] = w.ctypes.data
    result_address[1] = lam.ctypes.data
    result.view(np.int32)[8] = 0
    _quadprog(result.ctypes.data, problem.ctypes.data, settings.ctypes.data)
    exitflag = result.view(np.int32)[8]
    for i in range(n):
        w[i] += w_nom[i]
    return exitflag == _EXIT_OPTIMAL or exitflag == _EXIT_SOFT_OPTIMAL
