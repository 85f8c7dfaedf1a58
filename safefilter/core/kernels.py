"""Compiled kernels of the projection core.

The problem, for ``n <= N_MAX`` inputs and ``m <= M_MAX`` rows::

    minimize    1/2 * ||u - u_nom||^2
    subject to  lb <= u <= ub,   G @ u <= h

It is the Euclidean projection of ``u_nom`` onto a polytope, solved exactly
(to rounding) by a dual active-set method (Goldfarb & Idnani, 1983) with the
identity Hessian: start at the unconstrained minimiser ``u_nom``, add the most
violated row, move along the projection of its normal onto the complement of
the active normals while keeping the active rows tight and the multipliers
nonnegative, drop a row whose multiplier reaches zero. The active normals are
kept as ``N = J[:, :q] @ R`` with ``J`` orthogonal and ``R`` upper triangular,
updated by Givens rotations. Each row added strictly increases the dual
objective, so the method ends in finitely many steps; at the end the point is
recomputed from the active set (``u = u_nom - N @ lambda`` with
``N.T @ u = b_active``), so active rows hold to rounding and no row is left
violated beyond a few ulps of its own terms.

When the first solve finds no common point of the rows and the box:

0. the projection onto the rows loosened by half the contract (relative to
   their terms): a set thinner than rounding (a single point, rows tight at
   one point from both sides) is feasible, and the answer ``OPTIMAL`` if it
   is within the contract (one rule on every path: :func:`_classify`);

otherwise the least-violating admissible point, lexicographically:

1. ``s* = argmin_{u in box} ||(G u - h)_+||^2`` (the violation vector is unique),
   solved as the strictly convex lifted projection over ``(w*u, s)`` of
   ``1/2 ||s||^2 + w^2/2 ||u - u_prev||^2`` s.t. ``G u - s <= h``, box, with
   ``w^2 = 1e-10 * max |G_ij|^2`` (in the units of the violations) and
   ``u_prev = u_nom``, then proximal passes (``u_prev`` the last answer, the
   weight 100x smaller each time) that take the weight's trade-off away;
2. the projection of ``u_nom`` onto ``{u in box : G u <= h + s*}``, where rows
   that stage 1 left violated by a hair are first asked to hold exactly.

For ``n > 1`` a lean pass runs first (:mod:`safefilter.core.fast_path`): the
same method without safeguards on work arrays of the actual size, its answer
recomputed from the active set and checked (multipliers >= 0, every row and
bound within 64 ulps of its terms, which implies the contract); what it does
not accept is solved by everything above, as if it had not been tried.

One input (``n == 1``) takes a fast path: interval intersection, and for the
infeasible case the exact minimiser of the convex piecewise quadratic
``sum_i (g_i u - h_i)_+^2`` on ``[lb, ub]``. Through :func:`project_into` the
common case (valid data, a non-empty interval) is answered in one pass by
:func:`_interval_lean`, bit for bit the general one-input code's answer and
multipliers (tests/test_core_lean.py).

Nothing here allocates per call: the callers pass preallocated work arrays
(:func:`workspace` makes them). Nothing raises: bad input returns
``INVALID_INPUT`` with the documented fallback (:func:`fallback_point`).
"""

import numpy as np

# Every kernel: compiled and cached, the GIL released, no zero-division check, no reference
# counting (why: safefilter/core/_jit.py)
from safefilter.core._jit import kernel as _kernel
from safefilter.core._jit import kernel_inline as _kernel_inline
from safefilter.core.fast_path import fast_project, warm_project
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED

N_MAX = 16
M_MAX = 64

# The contract of an OPTIMAL answer: no row violated by more than this,
# relative to max(1, |h_i|, ||G_i|| ||u||); bounds hold exactly.
CONTRACT = 1e-12
_HALF_CONTRACT = 0.5 * CONTRACT

# The relaxed (lifted) problem has n + m variables and m + 2n rows.
_DIM_MAX = N_MAX + M_MAX
_ROWS_MAX = M_MAX + 2 * N_MAX

# Weight of the distance to u_nom in stage 1 of the relaxed problem: small
# enough not to trade violation for distance beyond ~1e-10, large enough to
# keep the lifted Hessian well conditioned (its condition number is 1/eps).
_RELAX_EPS = 1e-10
# Proximal passes of stage 1 (see project_into), at most, each with the
# weight of the distance multiplied by _PROXIMAL_SHRINK: down to 1e-20, below
# which the lifted problem is too ill-conditioned to gain (measured: at 1e-22
# a 2 x 64 instance came out 5e-11 worse). With these, rows whose coefficients
# differ by up to 1e4 either way end exact (tests/test_core.py); 1e6 apart, 4%
# of random instances leave a satisfiable row violated by ~1e-5 relative.
_PROXIMAL_PASSES = 6
_PROXIMAL_SHRINK = 1e-2
# Stage 1 leaves a row violated by at most this (relative to max(1, |h_i|)):
# stage 2 first asks it to hold.
_NEARLY_HOLDS = 1e-6

_EPS = 2.220446049250313e-16
# A row counts as violated when its residual exceeds this many ulps of the
# numbers y was computed from (see _gi_solve): below that its sign is noise.
_VIOLATION_ULPS = 8.0
# The final check of every row (active ones included) at the answer.
_VERIFY_ULPS = 64.0
# A new (unit) normal whose component orthogonal to the active normals is
# below this is treated as linearly dependent on them.
_DEPENDENCE_TOL = 1e-12
# A multiplier direction r_j counts as positive only above this size (unit rows).
_RATIO_TOL = 1e-13

# Rows whose coefficients are all this small count as zero rows: dividing by
# their norm would overflow, and no finite input moves them.
_TINY_ROW = 1e-290

_GI_OK = 0
_GI_INFEASIBLE = 1
_GI_ITERATION_LIMIT = 2

# Work array layout (float64): A, J, R are row-major blocks of a flat array.
_OFF_A = 0
_OFF_J = _OFF_A + _ROWS_MAX * _DIM_MAX
_OFF_R = _OFF_J + _DIM_MAX * _DIM_MAX
_OFF_B = _OFF_R + _DIM_MAX * _DIM_MAX
_OFF_NORM = _OFF_B + _ROWS_MAX
_OFF_LAM = _OFF_NORM + _ROWS_MAX
_OFF_Y0 = _OFF_LAM + _ROWS_MAX
_OFF_Y = _OFF_Y0 + _DIM_MAX
_OFF_D = _OFF_Y + _DIM_MAX
_OFF_Z = _OFF_D + _DIM_MAX
_OFF_RV = _OFF_Z + _DIM_MAX
_OFF_H2 = _OFF_RV + _DIM_MAX
_OFF_U1 = _OFF_H2 + M_MAX
FWORK_SIZE = _OFF_U1 + 2 * N_MAX  # stage 1's point and a trial point

# Integer work: active set (indices into the rows), row -> is active flag,
# row -> index of the G row it came from (or -1 for bounds).
_IOFF_ACT = 0
_IOFF_FLAG = _IOFF_ACT + _DIM_MAX
_IOFF_ROWMAP = _IOFF_FLAG + _ROWS_MAX
# the active set of the last lean solve (fast_path.py): count (-1: none), rows
_IOFF_WARM = _IOFF_ROWMAP + _ROWS_MAX
IWORK_SIZE = _IOFF_WARM + N_MAX + 1


def workspace():
    """Fresh work arrays ``(fwork, iwork)`` for :func:`project_into`.

    One pair per thread: the kernels release the GIL and write into them.
    """
    return np.zeros(FWORK_SIZE), np.zeros(IWORK_SIZE, dtype=np.int64)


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


# ---------------------------------------------------------------- 1-D path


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


# ---------------------------------------------------------------- n-D path


@_kernel
def _givens(a, b):
    """``(c, s)`` with ``[c s; -s c] @ [a; b] = [r; 0]``."""
    if b == 0.0:
        return 1.0, 0.0
    # the rotated entries are components of unit rows (|a|, |b| <= 1): no
    # overflow, and hypot (a libm call) only where the squares could underflow
    r = np.sqrt(a * a + b * b)
    if r < 1e-150:
        r = np.hypot(a, b)
    return a / r, b / r


@_kernel
def _row_residual(A, b, i, y, dim):
    """``A_i y - b_i``."""
    s = -b[i]
    for j in range(dim):
        s += A[i, j] * y[j]
    return s


@_kernel_inline
def _solve_upper(R, q, rhs, x):
    """``x[:q] = R[:q, :q]^-1 rhs[:q]`` (back substitution; ``x`` may be ``rhs``)."""
    for k in range(q - 1, -1, -1):
        s = rhs[k]
        for l in range(k + 1, q):
            s -= R[k, l] * x[l]
        x[k] = s / R[k, k]


@_kernel_inline
def _solve_transposed_in_place(R, q, x):
    """``x[:q] = R[:q, :q]^-T x[:q]`` (forward substitution with the lower triangular ``R'``)."""
    for k in range(q):
        s = x[k]
        for l in range(k):
            s -= R[l, k] * x[l]
        x[k] = s / R[k, k]


@_kernel
def _refine(A, b, dim, y0, y, J, R, q, act, lam, d):
    """Recompute ``y`` and the multipliers from the active set alone.

    With ``N = J1 R`` (active normals) the projection is
    ``y = J2 J2' y0 + J1 R^-T b_A`` and ``lam = R^-1 (J1' y0 - R^-T b_A)``:
    the part of ``y`` in the span of the active normals comes from ``b_A``
    alone, so a far-away ``y0`` does not leave its rounding on the active rows
    (at a vertex, ``y`` does not depend on ``y0`` at all). One step of
    refinement on the active residuals follows.
    """
    # d[:q] = R^-T b_A
    for k in range(q):
        d[k] = b[act[k]]
    _solve_transposed_in_place(R, q, d)
    # d[q:] = J2' y0, and lam[:q] = J1' y0 - d[:q] for now
    for l in range(dim):
        s = 0.0
        for j in range(dim):
            s += J[j, l] * y0[j]
        if l < q:
            lam[l] = s - d[l]
        else:
            d[l] = s
    for j in range(dim):
        s = 0.0
        for l in range(dim):
            s += J[j, l] * d[l]
        y[j] = s
    # lam = R^-1 (J1' y0 - R^-T b_A)
    _solve_upper(R, q, lam, lam)
    # refinement: y -= J1 R^-T (N' y - b_A)
    for k in range(q):
        d[k] = _row_residual(A, b, act[k], y, dim)
    _solve_transposed_in_place(R, q, d)
    for j in range(dim):
        s = 0.0
        for k in range(q):
            s += J[j, k] * d[k]
        y[j] -= s


@_kernel
def _verified(A, b, norm, nrows, dim, y):
    """``_GI_OK`` if no row (active or not) is violated beyond rounding at
    ``y``, else ``_GI_INFEASIBLE``: an ill-conditioned active set (nearly
    dependent rows, multipliers of 1e30) can end on a point that is not
    feasible, and the caller then falls back to the least-violation solve
    rather than call it optimal."""
    y_scale = 0.0
    for j in range(dim):
        y_scale += abs(y[j])
    for i in range(nrows):
        # 1/norm: the floor of the contract's scale max(1, |h_i|, ||G_i|| ||u||)
        if _row_residual(A, b, i, y, dim) > _VERIFY_ULPS * _EPS * (abs(b[i]) + y_scale + 1.0 / norm[i]):
            return _GI_INFEASIBLE
    return _GI_OK


@_kernel
def _gi_solve(A, b, norm, nrows, dim, y0, y, J, R, lam, d, z, rv, act, flag, max_iter):
    """Dual active-set projection: ``argmin 1/2||y - y0||^2`` s.t. ``A[:nrows] y <= b``,
    the rows of ``A`` of unit norm (so residuals are distances and one set of
    tolerances serves every scale).

    Returns ``(code, q)``: ``_GI_OK`` with the active rows ``act[:q]`` and their
    multipliers ``lam[:q]``, ``_GI_INFEASIBLE`` when a violated row cannot be
    made to hold (its normal lies in the cone of the active normals), or
    ``_GI_ITERATION_LIMIT`` (only reachable through rounding; never seen).
    """
    for j in range(dim):
        y[j] = y0[j]
        for l in range(dim):
            J[j, l] = 0.0
        J[j, j] = 1.0
    for i in range(nrows):
        flag[i] = 0
    q = 0
    refined = False
    strict = False
    # 1-norms: no overflow for any finite data, and >= the 2-norms
    y0_norm = 0.0
    for j in range(dim):
        y0_norm += abs(y0[j])
    for _ in range(max_iter):
        # y is computed from y0 by steps, so while iterating its rounding is a
        # few ulps of ||y0|| + ||y||: a residual below that has no meaningful
        # sign. Once no row is violated beyond it, the point is refined from
        # the active set alone (no y0 rounding left on the active rows) and a
        # strict pass follows that adds rows violated beyond a few ulps of
        # |b_i| + ||y|| only, the scale the answer is judged on.
        y_scale = 0.0
        for j in range(dim):
            y_scale += abs(y[j])
        if not strict:
            y_scale += y0_norm
        # most violated row (rows have unit norm: residuals are distances)
        p = -1
        worst = 0.0
        for i in range(nrows):
            if flag[i] != 0:
                continue
            s = _row_residual(A, b, i, y, dim)
            if s > _VIOLATION_ULPS * _EPS * (abs(b[i]) + y_scale):
                if s > worst:
                    worst = s
                    p = i
        if p < 0:
            if q > 0 and not refined:
                _refine(A, b, dim, y0, y, J, R, q, act, lam, d)
                for k in range(q):
                    if lam[k] < 0.0:
                        lam[k] = 0.0
                refined = True
                continue
            if not strict:
                strict = True
                continue
            return _verified(A, b, norm, nrows, dim, y), q
        refined = False
        lam_p = 0.0
        # steps for row p: partial (dual) steps drop rows until p can be added
        for _inner in range(max_iter):
            # d = J^T a_p
            for l in range(dim):
                s = 0.0
                for j in range(dim):
                    s += J[j, l] * A[p, j]
                d[l] = s
            # z = J2 d2 (primal direction), rv = R^-1 d1 (dual direction)
            z_norm_sq = 0.0
            for l in range(q, dim):
                z_norm_sq += d[l] * d[l]
            for j in range(dim):
                s = 0.0
                for l in range(q, dim):
                    s += J[j, l] * d[l]
                z[j] = s
            _solve_upper(R, q, d, rv)
            dependent = np.sqrt(z_norm_sq) <= _DEPENDENCE_TOL
            t_dual = np.inf
            k_drop = -1
            for k in range(q):
                if rv[k] > _RATIO_TOL:
                    ratio = lam[k] / rv[k]
                    if ratio < t_dual:
                        t_dual = ratio
                        k_drop = k
            if dependent:
                t_primal = np.inf
            else:
                t_primal = _row_residual(A, b, p, y, dim) / z_norm_sq
                if t_primal < 0.0:
                    t_primal = 0.0
            if k_drop < 0 and dependent:
                # p cannot be made to hold with the active rows kept. At a
                # degenerate vertex that may be rounding in y: recompute y
                # from the active set; if p then holds, go on without it.
                # In the strict pass the violation is rounding-sized by
                # construction: keep the point (it is verified below).
                if strict:
                    return _verified(A, b, norm, nrows, dim, y), q
                _refine(A, b, dim, y0, y, J, R, q, act, lam, d)
                for k in range(q):
                    if lam[k] < 0.0:
                        lam[k] = 0.0
                y_scale = y0_norm
                for j in range(dim):
                    y_scale += abs(y[j])
                if _row_residual(A, b, p, y, dim) > _VIOLATION_ULPS * _EPS * (abs(b[p]) + y_scale):
                    return _GI_INFEASIBLE, q
                refined = True
                break
            step = t_primal if t_primal <= t_dual else t_dual
            if not dependent:
                for j in range(dim):
                    y[j] -= step * z[j]
            for k in range(q):
                lam[k] -= step * rv[k]
            lam_p += step
            if not dependent and t_primal <= t_dual:
                # add p: rotate d[q:] into d[q], carrying J's columns along
                for l in range(dim - 1, q, -1):
                    c, sn = _givens(d[l - 1], d[l])
                    if sn == 0.0:
                        continue
                    d[l - 1] = c * d[l - 1] + sn * d[l]
                    d[l] = 0.0
                    for j in range(dim):
                        a1 = J[j, l - 1]
                        a2 = J[j, l]
                        J[j, l - 1] = c * a1 + sn * a2
                        J[j, l] = -sn * a1 + c * a2
                for k in range(q + 1):
                    R[k, q] = d[k]
                act[q] = p
                lam[q] = lam_p
                flag[p] = 1
                q += 1
                break
            # drop k_drop: delete its column of R, re-triangularise
            lam[k_drop] = 0.0
            flag[act[k_drop]] = 0
            for k in range(k_drop, q - 1):
                act[k] = act[k + 1]
                lam[k] = lam[k + 1]
                for l in range(q):
                    R[l, k] = R[l, k + 1]
            q -= 1
            for k in range(k_drop, q):
                c, sn = _givens(R[k, k], R[k + 1, k])
                if sn == 0.0:
                    continue
                for l in range(k, q):
                    a1 = R[k, l]
                    a2 = R[k + 1, l]
                    R[k, l] = c * a1 + sn * a2
                    R[k + 1, l] = -sn * a1 + c * a2
                R[k + 1, k] = 0.0
                for j in range(dim):
                    a1 = J[j, k]
                    a2 = J[j, k + 1]
                    J[j, k] = c * a1 + sn * a2
                    J[j, k + 1] = -sn * a1 + c * a2
    return _GI_ITERATION_LIMIT, q


@_kernel
def _views(fwork, iwork):
    A = fwork[_OFF_A:_OFF_J].reshape((_ROWS_MAX, _DIM_MAX))
    J = fwork[_OFF_J:_OFF_R].reshape((_DIM_MAX, _DIM_MAX))
    R = fwork[_OFF_R:_OFF_B].reshape((_DIM_MAX, _DIM_MAX))
    return (
        A,
        J,
        R,
        fwork[_OFF_B:_OFF_NORM],
        fwork[_OFF_NORM:_OFF_LAM],
        fwork[_OFF_LAM:_OFF_Y0],
        fwork[_OFF_Y0:_OFF_Y],
        fwork[_OFF_Y:_OFF_D],
        fwork[_OFF_D:_OFF_Z],
        fwork[_OFF_Z:_OFF_RV],
        fwork[_OFF_RV:_OFF_H2],
        fwork[_OFF_H2:_OFF_U1],
        fwork[_OFF_U1:FWORK_SIZE],
        iwork[_IOFF_ACT:_IOFF_FLAG],
        iwork[_IOFF_FLAG:_IOFF_ROWMAP],
        iwork[_IOFF_ROWMAP:IWORK_SIZE],
    )


@_kernel
def _build_rows(G, h, h_shift, lb, ub, n, A, b, norm, rowmap, lift_scale):
    """Stack the live rows (``G`` rows with finite ``h`` and a nonzero normal,
    then finite upper and lower bounds) into ``A y <= b``, each row scaled to
    unit norm (``norm`` keeps the factor). With ``lift_scale > 0`` the
    variables are ``y = (lift_scale * u, s)`` and each ``G`` row gets its own
    slack column. Returns ``(nrows, dim)``."""
    m = G.shape[0]
    lift = lift_scale > 0.0
    scale = lift_scale if lift else 1.0
    # columns: u first, then one slack per live G row when lifted
    dim = n
    if lift:
        for i in range(m):
            if h[i] == np.inf:
                continue
            for j in range(n):
                if G[i, j] != 0.0:
                    dim += 1
                    break
    nrows = 0
    slack_col = n
    for i in range(m):
        if h[i] == np.inf:
            continue
        largest = 0.0
        for j in range(n):
            largest = max(largest, abs(G[i, j]))
        if largest <= _TINY_ROW:
            continue
        # the norm, without under- or overflow (scaled only where the squares could)
        row_norm_sq = 0.0
        if 1e-150 < largest < 1e150:
            for j in range(n):
                row_norm_sq += G[i, j] * G[i, j]
            row_norm = np.sqrt(row_norm_sq) / scale
        else:
            for j in range(n):
                row_norm_sq += (G[i, j] / largest) ** 2
            row_norm = largest * np.sqrt(row_norm_sq) / scale
        if lift:
            row_norm = np.hypot(row_norm, 1.0)
            for j in range(n, dim):
                A[nrows, j] = 0.0
        # one division per row: the normalisation is a scaling, its rounding is
        # the same for A and b (residuals stay consistent)
        inverse = 1.0 / (row_norm * scale)
        for j in range(n):
            A[nrows, j] = G[i, j] * inverse
        if lift:
            A[nrows, slack_col] = -1.0 / row_norm
            slack_col += 1
        b[nrows] = (h[i] + h_shift[i]) / row_norm
        if b[nrows] == np.inf:
            continue  # a row this loose holds for every finite input
        if b[nrows] == -np.inf:
            b[nrows] = -np.finfo(np.float64).max  # hopeless; GI reports it infeasible
        norm[nrows] = row_norm
        rowmap[nrows] = i
        nrows += 1
    for sign in (1.0, -1.0):
        for j in range(n):
            bound = ub[j] if sign > 0.0 else lb[j]
            if not np.isfinite(bound):
                continue
            for l in range(dim):
                A[nrows, l] = 0.0
            A[nrows, j] = sign
            b[nrows] = sign * bound * scale
            norm[nrows] = 1.0
            rowmap[nrows] = -1 - j if sign > 0.0 else -1 - n - j
            nrows += 1
    return nrows, dim


@_kernel
def _clip_into(y, lb, ub, u):
    """``u = clip(y[:n], lb, ub)``: an active bound holds to rounding after the
    active-set solve; clipping makes it hold exactly (bounds are cheap to be
    exact about, and actuators saturate on them)."""
    for j in range(u.shape[0]):
        x = y[j]
        if x < lb[j]:
            x = lb[j]
        if x > ub[j]:
            x = ub[j]
        u[j] = x


@_kernel
def _write_slack(G, h, u, slack):
    m = G.shape[0]
    for i in range(m):
        if h[i] == np.inf:
            slack[i] = 0.0
            continue
        s = -h[i]
        for j in range(G.shape[1]):
            s += G[i, j] * u[j]
        slack[i] = s if s > 0.0 else 0.0


@_kernel
def _project_shifted(u_nom, lb, ub, G, h, h_shift, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag, rowmap,
                     max_iter):
    """The projection of ``u_nom`` onto ``{lb <= u <= ub, G u <= h + h_shift}``
    (the answer in ``y``); returns ``(code, q)`` of :func:`_gi_solve`."""
    n = u_nom.shape[0]
    nrows, dim = _build_rows(G, h, h_shift, lb, ub, n, A, b, norm, rowmap, 0.0)
    for j in range(n):
        y0[j] = u_nom[j]
    return _gi_solve(A, b, norm, nrows, dim, y0, y, J, R, lam, d, z, rv, act, flag, max_iter)


@_kernel
def _write_duals(q, act, lam, rowmap, norm, n, m, dual):
    """Multipliers by row of the user's problem: ``dual[:m]`` for ``G``,
    ``dual[m:]`` the bound multipliers signed (upper minus lower), so that
    ``u - u_nom + G.T @ dual[:m] + dual[m:] = 0``. The solver's rows were
    normalised, so a row's multiplier is divided by its norm."""
    for i in range(m + n):
        dual[i] = 0.0
    for k in range(q):
        r = rowmap[act[k]]
        if r >= 0:
            dual[r] = lam[k] / norm[act[k]]
        elif r >= -n:
            dual[m + (-1 - r)] += lam[k]
        else:
            dual[m + (-1 - n - r)] -= lam[k]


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


@_kernel
def _project_bound(work, warm_start):
    """:func:`project_packed` on the problem stored in ``work`` itself (from
    :func:`packed_workspace` with ``bound=True``; offsets ``PACKED_U_NOM`` ..
    ``PACKED_G``): one array argument, the least unboxing a call from Python can cost."""
    if work.shape[0] < PACKED_BOUND_SIZE:
        return INVALID_INPUT
    n = int(work[PACKED_SHAPE])
    m = int(work[PACKED_SHAPE + 1])
    if n < 1 or n > N_MAX or m < 0 or m > M_MAX:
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
    if work.shape[0] < PACKED_SIZE:
        return INVALID_INPUT
    n = int(work[PACKED_SHAPE])
    m = int(work[PACKED_SHAPE + 1])
    if n < 1 or n > N_MAX or m < 0 or m > M_MAX:
        return INVALID_INPUT
    u = work[PACKED_U:PACKED_U + n]
    slack = work[PACKED_SLACK:PACKED_SLACK + m]
    dual = work[PACKED_DUAL:PACKED_DUAL + m + n]
    if u_nom.shape[0] != n or G.shape[0] != m:
        _size_fallback(lb, ub, u, slack, dual)
        return INVALID_INPUT
    return _project(
        u_nom, lb, ub, G, h, u, slack, dual, work[PACKED_FWORK:PACKED_IWORK],
        work[PACKED_IWORK:PACKED_SHAPE].view(np.int64), warm_start,
    )




@_kernel
def _norm2(x, count):
    """The 2-norm of ``x[:count]`` without overflow or underflow."""
    largest = 0.0
    for j in range(count):
        largest = max(largest, abs(x[j]))
    if largest == 0.0:
        return 0.0
    total = 0.0
    if 1e-150 < largest < 1e150:
        for j in range(count):
            total += x[j] * x[j]
        return np.sqrt(total)
    for j in range(count):
        total += (x[j] / largest) ** 2
    return largest * np.sqrt(total)


@_kernel
def _violation_objective(G, h, u):
    """``sum_i (G_i u - h_i)_+^2`` over the rows with finite ``h``."""
    total = 0.0
    for i in range(G.shape[0]):
        if h[i] == np.inf:
            continue
        residual = -h[i]
        for j in range(u.shape[0]):
            residual += G[i, j] * u[j]
        if residual > 0.0:
            total += residual * residual
    return total


@_kernel
def _contract_excess(G, h, u):
    """``max_i (G_i u - h_i) / max(1, |h_i|, ||G_i|| ||u||)`` over the rows
    with finite ``h`` (0 without rows): the answer is within the contract
    iff this is ``<= CONTRACT``. Zero rows count (``0 <= h_i``)."""
    n = u.shape[0]
    u_norm = _norm2(u, n)
    worst = 0.0
    for i in range(G.shape[0]):
        if h[i] == np.inf:
            continue
        residual = -h[i]
        for j in range(n):
            residual += G[i, j] * u[j]
        if residual <= 0.0:
            continue
        scale = max(1.0, abs(h[i]), _norm2(G[i], n) * u_norm)
        worst = max(worst, residual / scale)
    return worst


@_kernel_inline
def _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """The O(1) size checks of :func:`_project` (see its docstring)."""
    n = u_nom.shape[0]
    m = G.shape[0]
    return not (n < 1 or n > N_MAX or m > M_MAX or lb.shape[0] != n or ub.shape[0] != n or G.shape[1] != n
                or h.shape[0] != m or u.shape[0] != n or slack.shape[0] != m or dual.shape[0] != m + n
                or fwork.shape[0] < FWORK_SIZE or iwork.shape[0] < IWORK_SIZE)


@_kernel
def project_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """Solve the projection (cold); see :func:`_project`.

    One input is tried here (:func:`_interval_lean`) before the call into
    :func:`_project`: that call passes the ten arrays again (~70 words),
    measured as a third of a one-input solve. (Doing the same for the lean
    ``n > 1`` solve saves ~20 ns but, inlined in every entry point, tripled
    the first compilation: not done.)"""
    if u_nom.shape[0] == 1 and _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        status = _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, G.shape[0])
        if status >= 0:
            return status
    return _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, False)


@_kernel
def project_warm_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """:func:`project_into` that first tries the active set of the previous
    call with the same ``iwork`` (``fast_path.warm_project``): the same
    answer, bit for bit, whenever the active set is unique."""
    if u_nom.shape[0] == 1 and _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        status = _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, G.shape[0])
        if status >= 0:
            return status
    return _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, True)


@_kernel
def _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, warm_start):
    """Solve the projection; write ``u`` (n,), ``slack`` (m,), ``dual`` (m + n,).

    Returns the status, by one rule on every path:

    - ``OPTIMAL``: the answer violates no row or bound beyond the contract
      (``CONTRACT`` = 1e-12 relative to ``max(1, |h_i|, ||G_i|| ||u||)``;
      bounds hold exactly); ``slack`` is zero and ``dual`` holds the
      multipliers. A feasible set thinner than rounding (a single point,
      rows tight at one point from both sides) is feasible.
    - ``RELAXED``: the least violation exceeds the contract. ``u`` is the
      least-violating admissible point (module docstring), exact: rows that
      can hold, hold within the contract. ``slack = (G u - h)_+``, ``dual`` zero.
    - ``INVALID_INPUT``: NaN/inf in ``u_nom``, ``G``, ``h`` (``h_i = +inf`` is
      allowed and disables row i), NaN bounds, ``lb = +inf``, ``ub = -inf``
      or ``lb > ub``: ``u`` is :func:`fallback_point`. Also arrays of
      inconsistent sizes (``lb``, ``ub``, ``u`` not of length n, ``G`` not
      ``(m, n)``, ``h``/``slack`` not of length m, ``dual`` not ``m + n``,
      ``n`` outside ``1..N_MAX``, ``m > M_MAX``, ``fwork``/``iwork`` shorter
      than ``FWORK_SIZE``/``IWORK_SIZE``): checked first, in O(1), and
      answered by :func:`_size_fallback` without touching memory outside
      the arrays, whatever the caller passes.
    """
    n = u_nom.shape[0]
    m = G.shape[0]
    if not _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        _size_fallback(lb, ub, u, slack, dual)
        return INVALID_INPUT
    if n == 1:
        status1 = _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, m)
        if status1 >= 0:
            return status1
        for i in range(m + n):
            dual[i] = 0.0
        # interval fast path on a contiguous copy of the column of G (the
        # strided view measured slower); project_interval checks the values
        # itself and handles rows that no input can satisfy
        g = fwork[_OFF_D:_OFF_D + m]
        for i in range(m):
            g[i] = G[i, 0]
        u0, status1 = project_interval(u_nom[0], lb[0], ub[0], g, h, slack)
        u[0] = u0
        if status1 == RELAXED and _contract_excess(G, h, u) <= CONTRACT:
            status1 = OPTIMAL
            for i in range(m):
                slack[i] = 0.0
        if status1 == OPTIMAL:
            _interval_duals(u_nom[0], u0, lb[0], ub[0], g, h, m, dual)
        return status1

    for i in range(m + n):
        dual[i] = 0.0
    for i in range(m):
        slack[i] = 0.0
    invalid = _bounds_invalid(lb, ub)
    for j in range(n):
        if not np.isfinite(u_nom[j]):
            invalid = True
    for i in range(m):
        if np.isnan(h[i]) or h[i] == -np.inf:
            invalid = True
        for j in range(n):
            if not np.isfinite(G[i, j]):
                invalid = True
    if invalid:
        fallback_point(lb, ub, u)
        return INVALID_INPUT

    # The lean solve (fast_path.py) answers the well-conditioned cases; what
    # it does not accept is solved below, as if it had not been tried.
    lean = fwork[_OFF_A:_OFF_J]
    active = iwork[_IOFF_ACT:_IOFF_FLAG]
    flags = iwork[_IOFF_FLAG:_IOFF_ROWMAP]
    warm = iwork[_IOFF_WARM:IWORK_SIZE]
    if warm_start:
        if warm_project(u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm):
            return OPTIMAL
    elif fast_project(u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm):
        return OPTIMAL

    A, J, R, b, norm, lam, y0, y, d, z, rv, h2, u1, act, flag, rowmap = _views(fwork, iwork)
    u_try = u1[N_MAX:N_MAX + n]
    u1 = u1[:n]

    # rows that no input can satisfy (zero normal, h < 0) stay violated whatever
    # we do; the rest of the problem is solved as if they were not there.
    zero_row_violated = False
    for i in range(m):
        zero = True
        for j in range(n):
            if abs(G[i, j]) > _TINY_ROW:
                zero = False
        if zero and h[i] < 0.0:
            zero_row_violated = True
        h2[i] = 0.0

    max_iter = 8 * (n + m) + 32
    code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag, rowmap,
                               max_iter)
    if code == _GI_OK:
        _clip_into(y, lb, ub, u)
        if not zero_row_violated:
            # rows hold to a few ulps of their terms (_verified): no slack to report
            _write_duals(q, act, lam, rowmap, norm, n, m, dual)
            return OPTIMAL
        _write_slack(G, h, u, slack)
        return _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m)

    # Infeasible, or a set too thin for the first solve to tell (a single
    # point, rows tight at one point from both sides, where rounding leaves
    # no common float). Stage 0: the projection onto the rows loosened by
    # half the contract, relative to the size of their terms. If that exists
    # it is within the contract of the original rows: OPTIMAL.
    # (Scale-free: the contract's floor of 1 would let rows with small terms
    # move by far more than rounding. _classify judges the answer.)
    u_size = 0.0
    for j in range(n):
        u_size = max(u_size, abs(u_nom[j]))
    for i in range(m):
        g_size = 0.0
        for j in range(n):
            g_size = max(g_size, abs(G[i, j]))
        h2[i] = _HALF_CONTRACT * max(abs(h[i]), g_size * u_size)
    code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag, rowmap,
                               max_iter)
    if code == _GI_OK:
        _clip_into(y, lb, ub, u)
        _write_slack(G, h, u, slack)
        status = _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m)
        if status == OPTIMAL:
            return OPTIMAL

    # Stage 1: the lifted least-violation problem.
    # Weigh the distance by eps * (largest coefficient)^2: in the units of the
    # violations, so the trade-off does not depend on how G, h or u are scaled.
    for i in range(m):
        h2[i] = 0.0
    largest = 0.0
    for i in range(m):
        for j in range(n):
            largest = max(largest, abs(G[i, j]))
    # The weight trades violation for distance by ~eps relative; proximal
    # passes (the distance now measured from the last answer, with a weight
    # smaller each time) take that trade-off away, also for rows whose
    # coefficients are small next to the largest (their curvature is small).
    weight = _RELAX_EPS
    for j in range(n):
        u1[j] = u_nom[j]
    best = np.inf
    for _pass in range(_PROXIMAL_PASSES):
        scale = np.sqrt(weight) * largest
        nrows, dim = _build_rows(G, h, h2, lb, ub, n, A, b, norm, rowmap, scale)
        for j in range(dim):
            y0[j] = scale * u1[j] if j < n else 0.0
        max_iter_lift = 8 * (dim + nrows) + 32
        code, q = _gi_solve(A, b, norm, nrows, dim, y0, y, J, R, lam, d, z, rv, act, flag, max_iter_lift)
        if code != _GI_OK and _pass > 0:
            break
        moved = False
        for j in range(n):
            x = y[j] / scale
            # the lifted solve holds the box to rounding; make it exact
            if x < lb[j]:
                x = lb[j]
            if x > ub[j]:
                x = ub[j]
            if x != u1[j]:
                moved = True
            u_try[j] = x
        # a proximal step never increases the violation in exact arithmetic;
        # one that does by more than rounding (the objective is flat to ~1e-16
        # relative at its minimum, so compare with room) is a lifted problem
        # too ill-conditioned at this weight: keep the last point
        violation = _violation_objective(G, h, u_try)
        if violation > best * (1.0 + 1e-9):
            break
        best = violation
        for j in range(n):
            u1[j] = u_try[j]
        if not moved:
            break
        weight *= _PROXIMAL_SHRINK
    _write_slack(G, h, u1, slack)
    # Stage 2: the closest point to u_nom among those with no more violation.
    # A row the weight left violated by a hair (a row of small coefficients
    # next to large ones gets little weight) is first asked to hold (within
    # half the contract): if that is feasible the violation vector only
    # shrank, so it is the least violation, exact (issue 12, defect 3);
    # if not, the rows keep stage 1's violation.
    nearly = False
    for i in range(m):
        if slack[i] > 0.0 and slack[i] <= _NEARLY_HOLDS * max(1.0, abs(h[i])):
            nearly = True
    code = _GI_INFEASIBLE
    # exactly first; at a degenerate vertex rounding may need half the contract
    for margin in (0.0, _HALF_CONTRACT):
        if not nearly or code == _GI_OK:
            break
        for i in range(m):
            floor = max(1.0, abs(h[i]))
            h2[i] = margin * floor if slack[i] <= _NEARLY_HOLDS * floor else slack[i]
        code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag,
                                   rowmap, max_iter)
    if code != _GI_OK:
        _write_slack(G, h, u1, slack)
        for i in range(m):
            h2[i] = slack[i]
        code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag,
                                   rowmap, max_iter)
    if code == _GI_OK:
        _clip_into(y, lb, ub, u)
    else:
        for j in range(n):
            u[j] = u1[j]
        q = -1
    _write_slack(G, h, u, slack)
    return _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m)


@_kernel
def _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m):
    """The one status rule at a computed answer ``u`` with ``slack`` written:
    ``OPTIMAL`` (slack cleared, multipliers of the last projection written
    when it succeeded, ``q >= 0``) if no row is violated beyond the contract,
    else ``RELAXED``."""
    if _contract_excess(G, h, u) > CONTRACT or q < 0:
        return RELAXED
    for i in range(m):
        slack[i] = 0.0
    _write_duals(q, act, lam, rowmap, norm, n, m, dual)
    return OPTIMAL
