"""The horizon QP compiled once, as a C function that the predictive ticks call through a pointer.

A kernel that calls another links the callee's code into its own, and LLVM optimises and
generates all of it again, once per level of calls. Here :func:`solver.solve` is compiled on its
own, as a numba ``cfunc``, and its address goes into an 8-byte slot that the process's LLVM symbol
table names (registered at import; nothing compiles then). A tick loads the slot and calls through
it, so it caches as before and loading it from the cache needs only the symbol. :func:`link`
compiles the function (or loads it from numba's cache) and fills the slot;
:mod:`safefilter.cruise.family` calls it before a predictive tick is loaded, and on a first
compilation after the tick is compiled, the QP having compiled meanwhile in a second process
(:func:`link_elsewhere`). While the slot is empty :func:`solve` reports ``INVALID_INPUT`` and the
tick uses the PMP law.
docs/architecture.md, "Compiled code and its cache".
"""

import ctypes
import functools
import math
import os
import subprocess
import sys
import threading

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.ccallback import CFunc
from numba.extending import intrinsic

from safefilter._numba import CFUNC_OPTIONS, cache, kernel_inline
from safefilter.core.kernels import INVALID_INPUT
from safefilter.cruise.prediction import solver
from safefilter.cruise.prediction.work import STATUS, WORK_SIZE

_SYMBOL = "safefilter_horizon_solve"
_slot = ctypes.c_void_p(0)
llvm.add_symbol(_SYMBOL, ctypes.addressof(_slot))

_DOUBLE = ir.DoubleType()
#: ``double solve(intptr_t pw, double tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)``
_SIGNATURE = types.float64(types.intp, *([types.float64] * 10))
_FUNCTION = ir.FunctionType(_DOUBLE, [cgutils.intp_t] + [_DOUBLE] * 10)


@intrinsic
def _work_at(typingctx, address):
    """The work array at ``address`` (``WORK_SIZE`` doubles the caller owns; no reference count)."""
    array_type = types.Array(types.float64, 1, "C")

    def codegen(context, builder, signature, args):
        array = context.make_array(array_type)(context, builder)
        itemsize = context.get_constant(types.intp, 8)
        context.populate_array(array, data=builder.inttoptr(args[0], _DOUBLE.as_pointer()),
                               shape=cgutils.pack_array(builder, [context.get_constant(types.intp, WORK_SIZE)]),
                               strides=cgutils.pack_array(builder, [itemsize]), itemsize=itemsize, meminfo=None)
        return array._getvalue()

    return array_type(types.intp), codegen


def _solve_c(pw_address, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread):
    # the status is in pw[STATUS]: a C function returns one value
    u0, _status = solver.solve(_work_at(pw_address), tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)
    return u0


_lock = threading.Lock()
_linked = None  # the compiled CFunc once link() has filled the slot
_call_from_python = None  # and its ctypes function


@functools.cache
def _function() -> CFunc:
    """The (not yet compiled) C function, one per process: :func:`cached` and :func:`link` share it."""
    function = CFunc(_solve_c, (_SIGNATURE.args, _SIGNATURE.return_type), {}, dict(CFUNC_OPTIONS))
    function.enable_caching()
    return function


def cached() -> bool:
    """Whether the compiled horizon QP is linked already or in numba's cache (:func:`link` loads it)."""
    if _linked is not None:
        return True
    function = _function()
    return cache.holds(function._cache, function._sig, function._targetdescr.target_context.codegen())


def linked() -> bool:
    """Whether :func:`link` has filled the slot in this process."""
    return _linked is not None


#: What the second process runs, on this process's ``sys.path`` (so it imports this safefilter): the
#: compilation, written to numba's cache. Its exit code tells nothing: whatever happens there,
#: :func:`link` then loads the function or compiles it itself.
_ELSEWHERE = "import sys; sys.path[:] = {path!r}; from safefilter.cruise.prediction import entry; entry.link()"
#: Seconds :func:`link` waits for that process before it stops it and compiles here (~10 s on 2 cores).
ELSEWHERE_TIMEOUT = 300.0


def cpus() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def link_elsewhere() -> subprocess.Popen | None:
    """Start compiling the horizon QP into numba's cache in a second process, to overlap it with
    a tick's compilation here (a tick needs only the slot's symbol, not the QP); pass the handle to
    :func:`link`, which waits for it and loads the function. ``None`` (nothing started) when the QP
    is linked or cached already, or this process has one CPU to run on."""
    if cached() or cpus() < 2:
        return None
    import numba

    env = dict(os.environ)
    if numba.config.CACHE_DIR:  # the folder this process chose (safefilter._numba.cache), not the child's guess
        env["NUMBA_CACHE_DIR"] = numba.config.CACHE_DIR
    code = _ELSEWHERE.format(path=[os.path.abspath(entry) for entry in sys.path])
    try:
        return subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:  # no interpreter to start (an embedded Python): compiled here instead
        return None


def stop_elsewhere(started: subprocess.Popen | None):
    """Stop a :func:`link_elsewhere` process that is no longer needed (the tick's compilation failed)."""
    if started is not None and started.poll() is None:
        started.kill()
        started.wait()


def link(elsewhere: subprocess.Popen | None = None):
    """Compile the horizon QP (or load it from numba's cache) and put its address in the slot;
    with ``elsewhere`` (:func:`link_elsewhere`'s handle) first wait for that process to compile it."""
    global _linked, _call_from_python
    if elsewhere is not None:
        try:
            elsewhere.wait(ELSEWHERE_TIMEOUT)
        except subprocess.TimeoutExpired:
            pass
        stop_elsewhere(elsewhere)
    with _lock:
        if _linked is None:
            function = _function()
            function.compile()
            _slot.value = function.address
            _call_from_python = function.ctypes
            _linked = function  # keeps its code alive


@intrinsic
def _slot_value(typingctx):
    def codegen(context, builder, signature, args):
        slot = builder.module.globals.get(_SYMBOL)
        if slot is None:
            slot = ir.GlobalVariable(builder.module, cgutils.intp_t, _SYMBOL)
        return builder.load(slot)

    return types.intp(), codegen


@intrinsic
def _call(typingctx, address, pw_address, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread):
    def codegen(context, builder, signature, args):
        return builder.call(builder.inttoptr(args[0], _FUNCTION.as_pointer()), list(args[1:]))

    return types.float64(types.intp, types.intp, *([types.float64] * 10)), codegen


@kernel_inline
def solve(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread):
    """:func:`solver.solve` through the slot: ``(u_0, status)`` as it returns them. ``INVALID_INPUT``
    (and counted as unsolved) when the slot is empty, :func:`link` not called in this process;
    ``pw`` must hold the work array (:func:`safefilter.cruise.prediction.work.work_for`)."""
    if pw.shape[0] < WORK_SIZE:
        return math.nan, INVALID_INPUT
    address = _slot_value()
    if address == 0:
        return solver.unsolved(pw, INVALID_INPUT)
    u0 = _call(address, pw.ctypes.data, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)
    return u0, int(pw[STATUS])


def solve_from_python(pw: np.ndarray, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread) -> tuple[float, int]:
    """:func:`solve` from Python (linked on first use), for :class:`~safefilter.cruise.prediction.HorizonPlanner`."""
    if not (isinstance(pw, np.ndarray) and pw.dtype == np.float64 and pw.ndim == 1 and pw.shape[0] >= WORK_SIZE
            and pw.flags.c_contiguous and pw.flags.writeable):
        raise ValueError(f"pw must be a writable contiguous float64 work array of {WORK_SIZE} values")
    if _call_from_python is None:  # once per process: link() takes a lock
        link()
    u0 = _call_from_python(pw.ctypes.data, *(float(x) for x in (tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)))
    return u0, int(pw[STATUS])
