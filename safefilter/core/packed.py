"""Entry points with one packed work array, for callers from Python: each array
passed into a compiled function costs ~50 ns of unboxing, so the outputs and
the work arrays (and, for :func:`project_bound`, the problem itself) live at
fixed offsets of one array. The solve is :func:`safefilter.core.kernels._project`.
"""

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core._tolerances import M_MAX, N_MAX
from safefilter.core.kernels import FWORK_SIZE, IWORK_SIZE, _planar, _project, _size_fallback, _sizes_consistent
from safefilter.names import INVALID_INPUT

# Packed work array of project_packed: the outputs, then the float and the
# integer work (the latter viewed as int64), then the size (n, m) the array
# was made for, all at fixed offsets.
PACKED_U = 0
PACKED_SLACK = PACKED_U + N_MAX
PACKED_DUAL = PACKED_SLACK + M_MAX
PACKED_FWORK = PACKED_DUAL + M_MAX + N_MAX
PACKED_IWORK = PACKED_FWORK + FWORK_SIZE
PACKED_SHAPE = PACKED_IWORK + IWORK_SIZE
PACKED_SIZE = PACKED_SHAPE + 2
# A bound problem (project_bound): u_nom, lb, ub, h, then G (m x n, row-major).
PACKED_U_NOM = PACKED_SIZE
PACKED_LB = PACKED_U_NOM + N_MAX
PACKED_UB = PACKED_LB + N_MAX
PACKED_H = PACKED_UB + N_MAX
PACKED_G = PACKED_H + M_MAX
PACKED_BOUND_SIZE = PACKED_G + M_MAX * N_MAX


def packed_workspace(n, m, bound=False):
    """A fresh work array for :func:`project_packed`, for problems of ``n``
    inputs and ``m`` rows (one per thread); with ``bound``, room for the
    problem too (:func:`project_bound`)."""
    work = np.zeros(PACKED_BOUND_SIZE if bound else PACKED_SIZE)
    work[PACKED_SHAPE] = n
    work[PACKED_SHAPE + 1] = m
    return work


@_kernel
def project_packed(u_nom, lb, ub, G, h, work):
    """See :func:`_project_packed` (cold)."""
    return _project_packed(u_nom, lb, ub, G, h, work, False)


@_kernel
def project_packed_warm(u_nom, lb, ub, G, h, work):
    """:func:`project_packed` trying the previous active set first (:func:`project_warm_into`)."""
    return _project_packed(u_nom, lb, ub, G, h, work, True)


@_kernel
def project_bound(work):
    """:func:`_project_bound`, cold."""
    return _project_bound(work, False)


@_kernel
def project_bound_warm(work):
    """:func:`_project_bound` trying the previous active set first."""
    return _project_bound(work, True)


@_kernel_inline
def _recorded_size(work, needed):
    """``(n, m)`` recorded in ``work`` (:func:`packed_workspace`), or ``(0, 0)`` when ``work`` is
    shorter than ``needed`` or the record is out of range (the caller answers ``INVALID_INPUT``
    without touching memory outside the array)."""
    if work.shape[0] < needed:
        return 0, 0
    n = int(work[PACKED_SHAPE])
    m = int(work[PACKED_SHAPE + 1])
    if n < 1 or n > N_MAX or m < 0 or m > M_MAX:
        return 0, 0
    return n, m


@_kernel
def _project_bound(work, warm_start):
    """:func:`project_packed` on the problem stored in ``work`` itself (from
    :func:`packed_workspace` with ``bound=True``; offsets ``PACKED_U_NOM`` ..
    ``PACKED_G``): one array argument, the least unboxing a call from Python can cost."""
    n, m = _recorded_size(work, PACKED_BOUND_SIZE)
    if n == 0:
        return INVALID_INPUT
    G = work[PACKED_G:PACKED_G + m * n].reshape((m, n))
    return _project_packed(work[PACKED_U_NOM:PACKED_U_NOM + n], work[PACKED_LB:PACKED_LB + n],
                           work[PACKED_UB:PACKED_UB + n], G, work[PACKED_H:PACKED_H + m], work, warm_start)


@_kernel
def _project_packed(u_nom, lb, ub, G, h, work, warm_start):
    """:func:`project_into` with its outputs and work arrays packed into one
    array (six arguments instead of ten: each array passed from Python costs
    ~50 ns of unboxing). The answer is at ``work[PACKED_U:][:n]``, the slack
    at ``work[PACKED_SLACK:][:m]``, the multipliers at ``work[PACKED_DUAL:][:m + n]``.

    ``work`` (from :func:`packed_workspace`) records the size it was made
    for: a problem of another size, or a too short ``work``, is answered
    ``INVALID_INPUT`` (outputs as in :func:`_size_fallback`, at the size of
    ``work``) without touching memory outside the arrays.
    """
    n, m = _recorded_size(work, PACKED_SIZE)
    if n == 0:
        return INVALID_INPUT
    u = work[PACKED_U:PACKED_U + n]
    slack = work[PACKED_SLACK:PACKED_SLACK + m]
    dual = work[PACKED_DUAL:PACKED_DUAL + m + n]
    if u_nom.shape[0] != n or G.shape[0] != m:
        _size_fallback(lb, ub, u, slack, dual)
        return INVALID_INPUT
    fwork = work[PACKED_FWORK:PACKED_IWORK]
    iwork = work[PACKED_IWORK:PACKED_SHAPE].view(np.int64)
    if n == 2 and _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        status = _planar(u_nom, lb, ub, G, h, u, slack, dual, iwork)
        if status >= 0:
            return status
    return _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, warm_start)
