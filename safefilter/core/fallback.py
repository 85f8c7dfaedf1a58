"""The answers to bad input: ``INVALID_INPUT`` with a point that is finite and,
where the bounds allow it, admissible (zero, the neutral command of a velocity
interface, clamped into the box)."""

import numpy as np

from safefilter._numba import kernel as _kernel


@_kernel
def _nearest_to_zero(lo, hi):
    """The point of ``[lo, hi]`` nearest zero, ignoring non-finite ends;
    when ``lo > hi`` (no point inside) the end nearest zero."""
    lo_ok = np.isfinite(lo)
    hi_ok = np.isfinite(hi)
    if lo_ok and hi_ok and lo > hi:
        return lo if abs(lo) <= abs(hi) else hi
    x = 0.0
    if lo_ok and x < lo:
        x = lo
    if hi_ok and x > hi:
        x = hi
    return x


@_kernel
def fallback_point(lb, ub, u):
    """The ``INVALID_INPUT`` answer: componentwise, the point of ``[lb_i, ub_i]``
    nearest zero (non-finite or NaN bounds ignored; where ``lb_i > ub_i``, the
    bound nearest zero). Zero is the neutral command of a velocity interface
    (stop), and it is finite and admissible wherever the bounds allow it."""
    for i in range(u.shape[0]):
        u[i] = _nearest_to_zero(lb[i], ub[i])


@_kernel
def _bounds_invalid(lb, ub):
    for i in range(lb.shape[0]):
        lo = lb[i]
        hi = ub[i]
        if np.isnan(lo) or np.isnan(hi) or lo == np.inf or hi == -np.inf or lo > hi:
            return True
    return False


@_kernel
def _size_fallback(lb, ub, u, slack, dual):
    """The answer to arrays of inconsistent sizes: ``INVALID_INPUT``, nothing
    read or written outside the arrays' own lengths. ``u[j]`` is the point of
    ``[lb_j, ub_j]`` nearest zero where both bounds exist, else 0 (stop)."""
    for j in range(u.shape[0]):
        if j < lb.shape[0] and j < ub.shape[0]:
            u[j] = _nearest_to_zero(lb[j], ub[j])
        else:
            u[j] = 0.0
    for i in range(slack.shape[0]):
        slack[i] = 0.0
    for i in range(dual.shape[0]):
        dual[i] = 0.0
