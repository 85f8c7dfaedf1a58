"""The two-input projection (``n = 2``) in one pass, before the general code.

:func:`planar_project` finds the active set (at most two lines) by the dual active-set method
written out for the plane (2x2 algebra, no square root while searching), then computes the answer in
the lean pass's arithmetic (:func:`safefilter.core.fast_path._active_set_point`), so an accepted
answer and its multipliers are the general path's bit for bit. It returns ``-1`` (the general code
runs, as if this had not been tried) on invalid data, extreme scales, nearly parallel lines,
infeasible problems or a check that fails. The steps and the checks: docs/core.md, docs/design.md
section 9.
"""

import numpy as np

from safefilter import _numba as _jit
from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _inline
# the lean pass's values: which rows count as violated while searching, the check of the
# bounds and the square-root floor of Gram-Schmidt
from safefilter.core._tolerances import _DEPENDENCE_TOL, _EPS, _VERIFY_ULPS, _VIOLATION_ULPS
from safefilter.names import OPTIMAL

# the row check, on unnormalised rows: half the lean pass's ulps on a scale no larger
# than its own (max_j |G_ij| <= ||G_i||), so an accepted answer is one it accepts
_ROW_VERIFY_ULPS = 32.0
# two lines are nearly parallel when sin^2 of their angle is below this (sin < 1e-6):
# the vertex is ill-conditioned, the general code decides
_PARALLEL_SIN_SQ = 1e-12
# rows whose squared norm is outside this range go to the general code (no over- or
# underflow in the squares, the cross products or the normalisation)
_TOTAL_MIN = 1e-200
_TOTAL_MAX = 1e200
_U_MAX = 1e100
_H_MIN = -1e150


@_inline
def _line(G, h, lo0, lo1, hi0, hi1, m, k):
    """Line ``k`` as ``(g_0, g_1, c)`` for ``g . u <= c``: the rows ``0..m-1``, then
    the upper bounds (``m + j``), then the lower bounds (``m + 2 + j``), the
    indices of the lean pass."""
    if k < m:
        return G[k, 0], G[k, 1], h[k]
    if k == m:
        return 1.0, 0.0, hi0
    if k == m + 1:
        return 0.0, 1.0, hi1
    if k == m + 2:
        return -1.0, 0.0, -lo0
    return 0.0, -1.0, -lo1


@_inline
def _nearly_parallel(g0, g1, e0, e1):
    """``sin^2`` of the angle between the normals below ``_PARALLEL_SIN_SQ`` (either sense)."""
    cross = g0 * e1 - g1 * e0
    return not cross * cross > _PARALLEL_SIN_SQ * (g0 * g0 + g1 * g1) * (e0 * e0 + e1 * e1)


@_inline
def _most_violated(G, h, lo0, lo1, hi0, hi1, m, y0, y1, floor, skip0, skip1):
    """The line most violated at ``y`` in distance (largest ``s^2 / ||g||^2``, compared
    cross-multiplied), among those violated beyond the lean pass's few ulps
    (``8 eps |c|`` plus ``floor = 8 eps (||u_nom||_1 + ||y||_1)`` times ``|g_0| + |g_1|``);
    ``-1`` if none. Lines ``skip0``, ``skip1`` (the active ones) are not considered."""
    ulps = _VIOLATION_ULPS * _EPS
    best = -1
    best_s = 0.0
    best_nn = 1.0
    for i in range(m):
        g0 = G[i, 0]
        g1 = G[i, 1]
        c = h[i]
        s = g0 * y0 + g1 * y1 - c
        if s > 0.0 and i != skip0 and i != skip1:
            if s > ulps * abs(c) + floor * (abs(g0) + abs(g1)):
                nn = g0 * g0 + g1 * g1
                if best < 0 or s * s * best_nn > best_s * best_s * nn:
                    best = i
                    best_s = s
                    best_nn = nn
    # the bounds: unit normals
    for k in range(m, m + 4):
        if k == skip0 or k == skip1:
            continue
        j = (k - m) & 1
        y = y0 if j == 0 else y1
        if k < m + 2:
            c = hi0 if j == 0 else hi1
            s = y - c
        else:
            c = -(lo0 if j == 0 else lo1)
            s = -y - c
        if s > 0.0 and s > ulps * abs(c) + floor:
            if best < 0 or s * s * best_nn > best_s * best_s:
                best = k
                best_s = s
                best_nn = 1.0
    return best


@_inline
def _find_active_lines(x0, x1, lo0, lo1, hi0, hi1, G, h, m):
    """Step 1 (module docstring): ``(q, a0, a1)``, the active lines (``-1`` for
    none), or ``q = -1`` when the general code must decide."""
    u_scale = abs(x0) + abs(x1)
    ulps = _VIOLATION_ULPS * _EPS
    q = 0
    a0 = -1
    a1 = -1
    y0 = x0
    y1 = x1
    for _ in range(m + 8):
        p = _most_violated(G, h, lo0, lo1, hi0, hi1, m, y0, y1, ulps * (u_scale + abs(y0) + abs(y1)), a0, a1)
        if p < 0:
            return q, a0, a1
        e0, e1, ce = _line(G, h, lo0, lo1, hi0, hi1, m, p)
        if q == 2:
            # g_p = r0 g_a0 + r1 g_a1 and u_nom - y = mu0 g_a0 + mu1 g_a1: drop the line whose
            # multiplier reaches zero first as p's grows (ratio test mu_k / r_k over r_k > 0);
            # the common denominator g_a0 x g_a1 cancels in the ratios, its sign does not
            g0, g1, _cg = _line(G, h, lo0, lo1, hi0, hi1, m, a0)
            f0, f1, _cf = _line(G, h, lo0, lo1, hi0, hi1, m, a1)
            cross = g0 * f1 - g1 * f0
            d0 = x0 - y0
            d1 = x1 - y1
            mu0 = d0 * f1 - d1 * f0
            r0 = e0 * f1 - e1 * f0
            mu1 = g0 * d1 - g1 * d0
            r1 = g0 * e1 - g1 * e0
            drop0 = r0 * cross > 0.0
            drop1 = r1 * cross > 0.0
            if not drop0 and not drop1:
                return -1, -1, -1  # p cannot be made to hold with these: infeasible
            if drop0 and drop1:
                drop0 = mu0 / r0 <= mu1 / r1
            if drop0:
                a0 = a1
            a1 = -1
            q = 1
        if q == 1:
            # a0 active, p added: the vertex, kept if a0's multiplier there is >= 0
            g0, g1, cg = _line(G, h, lo0, lo1, hi0, hi1, m, a0)
            if _nearly_parallel(g0, g1, e0, e1):
                return -1, -1, -1
            cross = g0 * e1 - g1 * e0
            inverse = 1.0 / cross
            v0 = (cg * e1 - ce * g1) * inverse
            v1 = (g0 * ce - e0 * cg) * inverse
            if ((x0 - v0) * e1 - (x1 - v1) * e0) * cross >= 0.0:
                a1 = p
                q = 2
                y0 = v0
                y1 = v1
                continue
        # p alone: the projection of u_nom onto its line
        a0 = p
        a1 = -1
        q = 1
        t = (e0 * x0 + e1 * x1 - ce) / (e0 * e0 + e1 * e1)
        y0 = x0 - t * e0
        y1 = x1 - t * e1
    return -1, -1, -1


@_inline
def _unit_line(G, h, lo0, lo1, hi0, hi1, m, k):
    """Line ``k`` normalised as the lean pass's ``_setup`` does (rows: ``G_i / ||G_i||``,
    ``h_i / ||G_i||`` by one division; bounds as they are): ``(a_0, a_1, b, norm)``."""
    if k < m:
        g0 = G[k, 0]
        g1 = G[k, 1]
        row_norm = np.sqrt((0.0 + g0 * g0) + g1 * g1)
        inverse = 1.0 / row_norm
        return g0 * inverse, g1 * inverse, h[k] * inverse, row_norm
    if k == m:
        return 1.0, 0.0, hi0, 1.0
    if k == m + 1:
        return 0.0, 1.0, hi1, 1.0
    if k == m + 2:
        return -1.0, 0.0, -lo0, 1.0
    return 0.0, -1.0, -lo1, 1.0


@_inline
def _dot(x0, x1, y0, y1):
    """The lean pass's ``_dot`` for two entries, the same operations (so the same bits)."""
    s = 0.0 + x0 * y0
    s = s + x1 * y1
    return (s + 0.0) + 0.0


@_inline
def _unit_residual(a0, a1, b, k, m, lo0, lo1, hi0, hi1, y0, y1):
    """The lean pass's ``_residual`` of line ``k`` at ``y``."""
    if k < m:
        return (-b + a0 * y0) + a1 * y1
    if k == m:
        return y0 - hi0
    if k == m + 1:
        return y1 - hi1
    if k == m + 2:
        return lo0 - y0
    return lo1 - y1


@_kernel
def planar_solve(x0, x1, lo0, lo1, hi0, hi1, G, h, slack, dual, warm):
    """The projection for ``n = 2`` (module docstring), ``u_nom = (x0, x1)``, ``lb = (lo0, lo1)``,
    ``ub = (hi0, hi1)``: ``(OPTIMAL, u_0, u_1)`` with ``slack`` (zero), ``dual``
    (``u - u_nom + G' dual[:m] + dual[m:] = 0``, ``dual[:m] >= 0``, ``dual[m + j]``
    positive at an upper bound, negative at a lower one) and the active set recorded in
    ``warm`` (``warm[0]`` = q, then the lines, as the lean pass records it) written; or
    ``(-1, ...)``, nothing promised about the outputs, and the caller runs the general
    code. ``slack`` must have ``G.shape[0]`` entries, ``dual`` two more, ``warm`` three or
    more (the caller checks). The inputs come as scalars: a call passing seven arrays
    costs ~10 ns more than one passing four."""
    m = G.shape[0]
    # what the general code answers INVALID_INPUT, or solves more carefully
    if not (abs(x0) < _U_MAX and abs(x1) < _U_MAX and lo0 <= hi0 and lo1 <= hi1):
        return -1, 0.0, 0.0
    if lo0 == np.inf or lo1 == np.inf or hi0 == -np.inf or hi1 == -np.inf:
        return -1, 0.0, 0.0
    for i in range(m):
        g0 = G[i, 0]
        g1 = G[i, 1]
        c = h[i]
        if c != np.inf:
            # in range implies finite coefficients; NaN h fails the second test
            if not (_TOTAL_MIN < g0 * g0 + g1 * g1 < _TOTAL_MAX and c >= _H_MIN):
                return -1, 0.0, 0.0
        elif not (np.isfinite(g0) and np.isfinite(g1)):
            return -1, 0.0, 0.0

    q, k0, k1 = _find_active_lines(x0, x1, lo0, lo1, hi0, hi1, G, h, m)
    if q < 0:
        return -1, 0.0, 0.0
    if q == 2 and k1 < k0:
        k0, k1 = k1, k0  # the lean pass takes the active rows in index order

    # Step 2: fast_path._active_set_point for n = 2, operation for operation.
    y0 = x0
    y1 = x1
    lam0 = 0.0
    lam1 = 0.0
    norm0 = 1.0
    norm1 = 1.0
    if q >= 1:
        a00, a01, b0, norm0 = _unit_line(G, h, lo0, lo1, hi0, hi1, m, k0)
        r00 = np.sqrt(_dot(a00, a01, a00, a01))
        if not r00 > _DEPENDENCE_TOL:
            return -1, 0.0, 0.0
        inv0 = 1.0 / r00
        q00 = a00 * inv0
        q01 = a01 * inv0
        c0 = b0
        t0 = _dot(q00, q01, x0, x1)
        if q == 2:
            a10, a11, b1, norm1 = _unit_line(G, h, lo0, lo1, hi0, hi1, m, k1)
            r01 = _dot(q00, q01, a10, a11)
            q10 = a10 - r01 * q00
            q11 = a11 - r01 * q01
            r11 = np.sqrt(_dot(q10, q11, q10, q11))
            if not r11 > _DEPENDENCE_TOL:
                return -1, 0.0, 0.0
            inv1 = 1.0 / r11
            q10 = q10 * inv1
            q11 = q11 * inv1
            c1 = b1
            t1 = _dot(q10, q11, x0, x1)
            # c = R^-T b_S
            c0 = c0 * inv0
            c1 = c1 - r01 * c0
            c1 = c1 * inv1
            delta0 = c0 - t0
            lam0 = -delta0
            y0 = y0 + q00 * delta0
            y1 = y1 + q01 * delta0
            delta1 = c1 - t1
            lam1 = -delta1
            y0 = y0 + q10 * delta1
            y1 = y1 + q11 * delta1
            # one step of refinement on the active residuals
            c0 = _unit_residual(a00, a01, b0, k0, m, lo0, lo1, hi0, hi1, y0, y1)
            c1 = _unit_residual(a10, a11, b1, k1, m, lo0, lo1, hi0, hi1, y0, y1)
            c0 = c0 * inv0
            c1 = c1 - r01 * c0
            c1 = c1 * inv1
            lam0 = lam0 + c0
            y0 = y0 - q00 * c0
            y1 = y1 - q01 * c0
            lam1 = lam1 + c1
            y0 = y0 - q10 * c1
            y1 = y1 - q11 * c1
            lam1 = lam1 * inv1
            if not lam1 >= 0.0:
                return -1, 0.0, 0.0
            lam0 = lam0 - r01 * lam1
        else:
            c0 = c0 * inv0
            delta0 = c0 - t0
            lam0 = -delta0
            y0 = y0 + q00 * delta0
            y1 = y1 + q01 * delta0
            c0 = _unit_residual(a00, a01, b0, k0, m, lo0, lo1, hi0, hi1, y0, y1)
            c0 = c0 * inv0
            lam0 = lam0 + c0
            y0 = y0 - q00 * c0
            y1 = y1 - q01 * c0
        lam0 = lam0 * inv0
        if not lam0 >= 0.0:
            return -1, 0.0, 0.0

    # clip; every bound as the lean pass checks it, every row to 32 ulps of its terms
    v0 = y0
    if v0 < lo0:
        v0 = lo0
    if v0 > hi0:
        v0 = hi0
    v1 = y1
    if v1 < lo1:
        v1 = lo1
    if v1 > hi1:
        v1 = hi1
    u_size = (0.0 + abs(v0)) + abs(v1)
    if not u_size < np.inf:
        return -1, 0.0, 0.0
    verify = _VERIFY_ULPS * _EPS
    if y0 - hi0 > verify * (abs(hi0) + u_size + 1.0) or lo0 - y0 > verify * (abs(lo0) + u_size + 1.0):
        return -1, 0.0, 0.0
    if y1 - hi1 > verify * (abs(hi1) + u_size + 1.0) or lo1 - y1 > verify * (abs(lo1) + u_size + 1.0):
        return -1, 0.0, 0.0
    row_verify = _ROW_VERIFY_ULPS * _EPS
    # the active normals, for the check below (no second active line: a copy of the first)
    n00, n01, _c0 = _line(G, h, lo0, lo1, hi0, hi1, m, k0 if q >= 1 else m)
    n10, n11, _c1 = _line(G, h, lo0, lo1, hi0, hi1, m, k1 if q == 2 else (k0 if q >= 1 else m))
    for i in range(m):
        g0 = G[i, 0]
        g1 = G[i, 1]
        c = h[i]
        residual = g0 * v0 + g1 * v1 - c
        tolerance = row_verify * (abs(c) + max(abs(g0), abs(g1)) * u_size + 1.0)
        if residual > tolerance:
            return -1, 0.0, 0.0
        # another row tight at the answer, nearly parallel to an active line (a near
        # duplicate): which of the two is active is rounding, the general code decides
        if q >= 1 and residual > -tolerance and i != k0 and i != k1:
            if _nearly_parallel(g0, g1, n00, n01) or _nearly_parallel(g0, g1, n10, n11):
                return -1, 0.0, 0.0
    if q >= 1:
        # the same for a bound tight at the answer
        for k in range(m, m + 4):
            if k == k0 or k == k1:
                continue
            j = (k - m) & 1
            end = (hi0 if j == 0 else hi1) if k < m + 2 else (lo0 if j == 0 else lo1)
            if (v0 if j == 0 else v1) == end:
                e0, e1, _ce = _line(G, h, lo0, lo1, hi0, hi1, m, k)
                if _nearly_parallel(e0, e1, n00, n01) or _nearly_parallel(e0, e1, n10, n11):
                    return -1, 0.0, 0.0

    for i in range(m):
        slack[i] = 0.0
        dual[i] = 0.0
    dual[m] = 0.0
    dual[m + 1] = 0.0
    warm[0] = q
    if q >= 1:
        _write_dual(dual, m, k0, lam0, norm0)
        warm[1] = k0
    if q == 2:
        _write_dual(dual, m, k1, lam1, norm1)
        warm[2] = k1
    return OPTIMAL, v0, v1


@_inline
def _write_dual(dual, m, k, lam, row_norm):
    """The multiplier of line ``k`` by row of the user's problem, as the lean pass writes it."""
    if k < m:
        dual[k] = lam / row_norm
    elif k < m + 2:
        dual[k] = 0.0 + lam
    else:
        dual[k - 2] = 0.0 - lam


@_kernel
def planar_project(u_nom, lb, ub, G, h, u, slack, dual, warm):
    """:func:`planar_solve` on arrays, writing ``u``; returns the status (``-1``: declined)."""
    status, v0, v1 = planar_solve(u_nom[0], u_nom[1], lb[0], lb[1], ub[0], ub[1], G, h, slack, dual, warm)
    if status >= 0:
        u[0] = v0
        u[1] = v1
    return status


# The same solve inlined into its caller (numba IR): for project_into alone, the entry
# compiled callers use, where the call measured 10-20 ns of a ~120 ns solve; the other
# entries call the shared function (inlined everywhere, first compilation +20 s).
planar_solve_inlined = _jit.kernel_inline(planar_solve.py_func)
