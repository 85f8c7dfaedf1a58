"""The projection for one input (``n == 1``)::

    minimize (u - u_nom)^2   s.t.   lb <= u <= ub,   g_i u <= h_i  (i < m)

The rows are upper (``g_i > 0``) or lower (``g_i < 0``) ends of an interval;
the answer is ``u_nom`` clamped to it, each end stepped inwards in floating
point until its row holds there (:func:`_row_bound`). An empty interval is
either one thinner than rounding (a point within the contract: ``OPTIMAL``)
or infeasible: then the exact minimiser of the convex piecewise quadratic
``sum_i (g_i u - h_i)_+^2`` on ``[lb, ub]`` (``RELAXED``).
:func:`project_interval` is the general code; :func:`_interval_lean` answers
the common case (valid data, a non-empty interval) in one pass, bit for bit
the same (tests/core/test_core_lean.py).
"""

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core._tolerances import CONTRACT
from safefilter.core.fallback import _nearest_to_zero
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED

@_kernel_inline
def _row_bound(g_i, h_i, quotient):
    """The end ``h_i/g_i`` of the row ``g_i*u <= h_i`` (``quotient``, rounded), stepped inwards
    (down for an upper bound, ``g_i > 0``; up for a lower bound) until the row holds in
    floating point at it: a few ulps at most."""
    bound = quotient
    direction = -np.inf if g_i > 0.0 else np.inf
    for _ in range(4):
        if g_i * bound <= h_i:
            break
        bound = np.nextafter(bound, direction)
    return bound


@_kernel
def _violation_slope(u, g, h, m):
    """Half the derivative of ``sum_i (g_i u - h_i)_+^2``."""
    total = 0.0
    for i in range(m):
        excess = g[i] * u - h[i]
        if excess > 0.0 and g[i] != 0.0 and h[i] != np.inf:
            total += g[i] * excess
    return total


@_kernel
def _interval_within_contract(u, g, h, m):
    """No row ``g_i u <= h_i`` violated beyond ``CONTRACT * max(1, |h_i|, |g_i u|)``."""
    for i in range(m):
        excess = g[i] * u - h[i]
        if excess > 0.0 and excess > CONTRACT * max(1.0, abs(h[i]), abs(g[i] * u)):
            return False
    return True


@_kernel
def project_interval(u_nom, lb, ub, g, h, slack):
    """Projection for one input: ``argmin (u - u_nom)^2`` s.t. ``lb <= u <= ub``,
    ``g[i] * u <= h[i]`` for all rows.

    Rows with ``g_i > 0`` are upper bounds ``h_i/g_i``, rows with ``g_i < 0``
    lower bounds; the feasible set is an interval and the answer is ``u_nom``
    clamped to it. A row with ``g_i == 0`` and ``h_i < 0`` can never hold: it
    is reported in ``slack`` (status ``RELAXED``) and the rest is solved as usual.
    An interval empty by rounding only (rows tight at one point from both
    sides; every row holds within ``CONTRACT`` at a point between the two
    ends) is that point, status ``OPTIMAL``.
    An empty interval otherwise: the unique minimiser on ``[lb, ub]`` of the convex
    piecewise quadratic ``f(u) = sum_i (g_i u - h_i)_+^2`` (found where its
    piecewise linear, nondecreasing slope changes sign), status ``RELAXED``.
    ``h_i = +inf`` disables a row. Returns ``(u, status)``; writes
    ``slack[i] = max(0, g_i u - h_i)``.
    """
    m = g.shape[0]
    for i in range(m):
        slack[i] = 0.0
    if not (np.isfinite(u_nom) and not np.isnan(lb) and not np.isnan(ub)) or lb == np.inf or ub == -np.inf or lb > ub:
        return _nearest_to_zero(lb, ub), INVALID_INPUT
    # The common tick: u_nom clamped to the box already satisfies every row,
    # and then it is the projection (no division needed).
    u = u_nom
    if u < lb:
        u = lb
    if u > ub:
        u = ub
    feasible = True
    for i in range(m):
        if not np.isfinite(g[i]) or np.isnan(h[i]) or h[i] == -np.inf:
            return _nearest_to_zero(lb, ub), INVALID_INPUT
        if g[i] * u > h[i]:
            feasible = False
    if feasible:
        return u, OPTIMAL

    lo = lb
    hi = ub
    status = OPTIMAL
    for i in range(m):
        gi = g[i]
        hi_row = h[i]
        if hi_row == np.inf:
            continue
        if gi > 0.0:
            bound = _row_bound(gi, hi_row, hi_row / gi)
            if bound < hi:
                hi = bound
        elif gi < 0.0:
            bound = _row_bound(gi, hi_row, hi_row / gi)
            if bound > lo:
                lo = bound
        elif hi_row < 0.0:
            status = RELAXED

    if lo > hi:
        # An interval empty by less than rounding (rows tight at one point
        # from both sides): a point of the gap [hi, lo] violates each row by
        # rounding only; if within the contract, the set is that point.
        u = u_nom
        if u < hi:
            u = hi
        if u > lo:
            u = lo
        if u < lb:
            u = lb
        if u > ub:
            u = ub
        if _interval_within_contract(u, g, h, m):
            lo = u
            hi = u
    if lo <= hi:
        u = u_nom
        if u < lo:
            u = lo
        if u > hi:
            u = hi
    else:
        status = RELAXED
        # f is strictly convex where any row is violated, so its minimiser on
        # [lb, ub] is unique: bracket the sign change of the slope between the
        # candidate points {lb, ub, breakpoints h_i/g_i inside}, then solve the
        # linear slope on that piece.
        if _violation_slope(lb, g, h, m) >= 0.0:
            u = lb
        elif _violation_slope(ub, g, h, m) <= 0.0:
            u = ub
        else:
            left = lb
            right = ub
            for i in range(m):
                if g[i] == 0.0 or h[i] == np.inf:
                    continue
                point = h[i] / g[i]
                if point > left and point < right:
                    if _violation_slope(point, g, h, m) <= 0.0:
                        left = point
                    else:
                        right = point
            middle = 0.5 * (left + right)
            if not np.isfinite(middle):
                middle = left if np.isfinite(left) else right
            numerator = 0.0
            denominator = 0.0
            for i in range(m):
                if g[i] == 0.0 or h[i] == np.inf:
                    continue
                if g[i] * middle - h[i] > 0.0:
                    numerator += g[i] * h[i]
                    denominator += g[i] * g[i]
            u = numerator / denominator if denominator > 0.0 else middle
            if u < left:
                u = left
            if u > right:
                u = right

    if status == RELAXED:
        for i in range(m):
            if h[i] != np.inf:
                excess = g[i] * u - h[i]
                slack[i] = excess if excess > 0.0 else 0.0
    return u, status


@_kernel_inline
def _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, m):
    """The common one-input solve of :func:`project_into` in one pass:
    :func:`project_interval` followed by :func:`_interval_duals`, with the
    same answer and multipliers bit for bit, for valid data whose interval
    is not empty. Returns ``OPTIMAL`` with ``u``, ``slack`` (zero) and
    ``dual`` written, or ``-1`` (invalid data, a zero row that cannot hold,
    an empty interval): the caller then runs the general one-input code.

    The tightest row on each side is tracked while the interval is built, by
    the same rule as :func:`_interval_duals` (smallest unrounded quotient
    ``h_i / g_i``, first on ties), so no row is divided twice."""
    x = u_nom[0]
    low = lb[0]
    high = ub[0]
    if not (np.isfinite(x) and not np.isnan(low) and not np.isnan(high)) or low == np.inf or high == -np.inf \
            or low > high:
        return -1
    v = x
    if v < low:
        v = low
    if v > high:
        v = high
    feasible = True
    for i in range(m):
        gi = G[i, 0]
        hi_row = h[i]
        if not np.isfinite(gi) or np.isnan(hi_row) or hi_row == -np.inf:
            return -1
        if gi * v > hi_row:
            feasible = False
    for i in range(m):
        slack[i] = 0.0
        dual[i] = 0.0
    dual[m] = 0.0
    if feasible:
        # u_nom clamped to the box holds every row: it is the answer, and
        # only a bound can carry a multiplier (u_nom moved iff it was clamped)
        u[0] = v
        if x != v:
            dual[m] = x - v
        return OPTIMAL
    lo = low
    hi = high
    upper_row = -1
    upper_quotient = 0.0
    lower_row = -1
    lower_quotient = 0.0
    for i in range(m):
        gi = G[i, 0]
        hi_row = h[i]
        if hi_row == np.inf:
            continue
        if gi > 0.0:
            quotient = hi_row / gi
            if upper_row < 0 or quotient < upper_quotient:
                upper_row = i
                upper_quotient = quotient
            bound = _row_bound(gi, hi_row, quotient)
            if bound < hi:
                hi = bound
        elif gi < 0.0:
            quotient = hi_row / gi
            if lower_row < 0 or quotient > lower_quotient:
                lower_row = i
                lower_quotient = quotient
            bound = _row_bound(gi, hi_row, quotient)
            if bound > lo:
                lo = bound
        elif hi_row < 0.0:
            return -1
    if lo > hi:
        return -1
    v = x
    if v < lo:
        v = lo
    if v > hi:
        v = hi
    u[0] = v
    push = x - v
    if push == 0.0:
        return OPTIMAL
    if (push > 0.0 and v == high) or (push < 0.0 and v == low):
        dual[m] = push
        return OPTIMAL
    row = upper_row if push > 0.0 else lower_row
    if row >= 0:
        dual[row] = push / G[row, 0]
    return OPTIMAL


@_kernel
def _interval_duals(u_nom, u, lb, ub, g, h, m, dual):
    """Multipliers of the one-input projection: the clamping constraint (a
    bound, else the tightest row on that side) carries ``|u_nom - u|``."""
    push = u_nom - u  # = sum_i lam_i g_i + mu at the optimum
    if push == 0.0:
        return
    if (push > 0.0 and u == ub) or (push < 0.0 and u == lb):
        dual[m] = push
        return
    # the tightest row on the side u was clamped from (one division per row)
    best = -1
    best_bound = 0.0
    for i in range(m):
        if h[i] == np.inf or (g[i] <= 0.0 if push > 0.0 else g[i] >= 0.0):
            continue
        bound = h[i] / g[i]
        if best < 0 or (bound < best_bound if push > 0.0 else bound > best_bound):
            best = i
            best_bound = bound
    if best >= 0:
        dual[best] = push / g[best]
