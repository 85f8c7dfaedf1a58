"""The lean first attempt at an ``n > 1`` projection, and its warm start.

Goldfarb-Idnani without safeguards on the user's rows and work arrays of the actual size, then the
answer from the active set alone (:func:`_active_set_point`: modified Gram-Schmidt, one refinement)
accepted only if every multiplier is ``>= 0`` and every row and bound holds to 64 ulps of its terms
(which implies the contract); anything else returns ``False`` and the careful solver runs,
unchanged. :func:`warm_project` tries the previous call's active set first: the same bits as cold
whenever the active set is unique. Why and how, with the bound on the check: docs/core.md.
One module past 500 lines on purpose: the search, the answer from the active set and the check
are one algorithm whose helpers are inlined into each other (numba inlines within its IR).
"""

import numpy as np
from numba import njit

from safefilter import _numba as _jit
from safefilter._numba import kernel as _kernel
# the careful solver's values: selection while iterating, final check
from safefilter.core._tolerances import _DEPENDENCE_TOL, _EPS, _RATIO_TOL, _TINY_ROW, _VERIFY_ULPS, _VIOLATION_ULPS

# helpers called per row or per step: inlined in numba's IR (a call with array
# arguments is not inlined by LLVM across numba functions, and costs ~10 ns)
_inline = _jit.kernel_inline
# The search for the active set may reassociate sums (measured ~12% faster at
# 6 x 8): it only picks the rows; the answer is computed from them without.
_search_kernel = njit(**_jit.OPTIONS, fastmath={"reassoc", "contract"})


# Float work layout (offsets in units of n or m, the actual sizes): the
# caller hands a slice of at least fast_work_size(n, m) floats.


@_kernel
def fast_work_size(n, m):
    return m * n + 3 * m + 4 * n * n + 10 * n


@_inline
def _at(index):
    """An index known to be ``>= 0``, typed unsigned: numba wraps negative
    signed indices, and for a composite index (``i * n + j``) LLVM cannot
    prove the wrap dead, so it keeps a select per access and turns
    vectorised row loops into gathers."""
    return np.uint64(index)


@_inline
def _dot(x, x_offset, y, y_offset, count):
    """``sum_j x[x_offset + j] * y[y_offset + j]`` for ``j < count``, in four
    interleaved partial sums: a fixed order (the same bits on every call),
    a quarter of the dependency chain of one running sum."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    j = 0
    while j + 4 <= count:
        s0 += x[_at(x_offset + j)] * y[_at(y_offset + j)]
        s1 += x[_at(x_offset + j + 1)] * y[_at(y_offset + j + 1)]
        s2 += x[_at(x_offset + j + 2)] * y[_at(y_offset + j + 2)]
        s3 += x[_at(x_offset + j + 3)] * y[_at(y_offset + j + 3)]
        j += 4
    while j < count:
        s0 += x[_at(x_offset + j)] * y[_at(y_offset + j)]
        j += 1
    return (s0 + s1) + (s2 + s3)


@_inline
def _row_sum_of_squares(G, i, count):
    """``sum_j G[i, j]^2``, in the order of :func:`_dot`."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    j = 0
    while j + 4 <= count:
        s0 += G[i, j] * G[i, j]
        s1 += G[i, j + 1] * G[i, j + 1]
        s2 += G[i, j + 2] * G[i, j + 2]
        s3 += G[i, j + 3] * G[i, j + 3]
        j += 4
    while j < count:
        s0 += G[i, j] * G[i, j]
        j += 1
    return (s0 + s1) + (s2 + s3)


@_inline
def _forward_solve(R, r_inverse, n, q, x):
    """``x[:q] = R[:q, :q]^-T x[:q]`` (``R`` upper triangular, stride ``n``,
    its diagonal inverted in ``r_inverse``), right-looking."""
    for k in range(q):
        x_k = x[k] * r_inverse[k]
        x[k] = x_k
        for later in range(k + 1, q):
            x[later] -= R[_at(k * n + later)] * x_k


@_inline
def _setup(G, h, n, m, w):
    """Unit-normalised rows ``A`` (m x n, stride n) and ``b`` into ``w``;
    ``False`` if a row needs the careful solver (zero row that cannot hold,
    coefficients whose squares could under- or overflow, ``h / ||G_i||``
    overflowing to ``-inf``)."""
    A = w[:m * n]
    b = w[m * n:m * n + m]
    norm = w[m * n + m:m * n + 2 * m]
    for i in range(m):
        hi = h[i]
        total = _row_sum_of_squares(G, i, n)
        # n * 1e-300 < total < 1e300 implies 1e-150 < max_j |G_ij| < 1e150 (the
        # test below); only rows outside it pay for the largest coefficient
        if hi == np.inf or not n * 1e-300 < total < 1e300:
            largest = 0.0
            for j in range(n):
                largest = max(largest, abs(G[i, j]))
            if hi == np.inf or largest <= _TINY_ROW:
                if hi < 0.0:
                    return False
                # a row that holds for every input: off
                for j in range(n):
                    A[_at(i * n + j)] = 0.0
                b[i] = np.inf
                norm[i] = 0.0
                continue
            if not 1e-150 < largest < 1e150:
                return False
        row_norm = np.sqrt(total)
        inverse = 1.0 / row_norm
        for j in range(n):
            A[_at(i * n + j)] = G[i, j] * inverse
        b[i] = hi * inverse
        if b[i] == -np.inf:
            return False
        norm[i] = row_norm
    return True


@_inline
def _residual(A, b, lb, ub, n, m, p, y):
    """``a_p y - b_p`` for row ``p``: ``G`` rows ``0..m-1``, then upper bounds, then lower bounds."""
    if p < m:
        s = -b[p]
        base = p * n
        for j in range(n):
            s += A[_at(base + j)] * y[j]
        return s
    if p < m + n:
        return y[p - m] - ub[p - m]
    return lb[p - m - n] - y[p - m - n]


@_inline
def _rotation(a, b):
    """``(c, s, r)`` with ``[c s; -s c] @ [a; b] = [r; 0]``: ``sqrt`` (cheaper than ``hypot``)
    unless the squares underflow, and one division."""
    r = np.sqrt(a * a + b * b)
    if r < 1e-150:
        r = np.hypot(a, b)
    inverse = 1.0 / r
    return a * inverse, b * inverse, r


@_search_kernel
def _find_active_set(u_nom, lb, ub, n, m, w, act, flag, max_iter):
    """Goldfarb-Idnani from ``u_nom``; returns ``q`` (rows ``act[:q]``, flags
    set) or ``-1`` when the careful solver is needed.

    ``J`` is kept transposed (``Jt``, row ``l`` = column ``l`` of ``J``), so
    every update and product runs along contiguous rows; a row is added by
    one Householder reflection of ``Jt[q:]`` (one square root and one
    division, where a sequence of Givens rotations chains ``n - q`` of each);
    the diagonal of ``R`` is kept inverted (``r_inverse``) for the dual
    direction. The search only picks the rows: the answer is computed from
    them afterwards (:func:`_active_set_point`)."""
    A = w[:m * n]
    b = w[m * n:m * n + m]
    threshold = w[m * n + 2 * m:m * n + 3 * m]
    off = m * n + 3 * m
    Jt = w[off:off + n * n]
    R = w[off + n * n:off + 2 * n * n]
    off += 4 * n * n
    y = w[off:off + n]
    d = w[off + n:off + 2 * n]
    z = w[off + 2 * n:off + 3 * n]
    rv = w[off + 3 * n:off + 4 * n]
    lam = w[off + 4 * n:off + 5 * n]
    # the Householder vector and its product with Jt, then 1 / R[k, k]
    v = w[off + 5 * n:off + 6 * n]
    wv = w[off + 6 * n:off + 7 * n]
    r_inverse = w[off + 7 * n:off + 8 * n]
    ulps = _VIOLATION_ULPS * _EPS
    y0_norm = 0.0
    for j in range(n):
        y[j] = u_nom[j]
        y0_norm += abs(u_nom[j])
        for l in range(n):
            Jt[_at(j * n + l)] = 0.0
        Jt[_at(j * n + j)] = 1.0
    for i in range(m):
        flag[i] = 0
        threshold[i] = ulps * abs(b[i])
    for i in range(m, m + 2 * n):
        flag[i] = 0
    q = 0
    for _ in range(max_iter):
        y_scale = y0_norm
        for j in range(n):
            y_scale += abs(y[j])
        floor = ulps * y_scale
        p = -1
        worst = 0.0
        for i in range(m):
            if flag[i] != 0:
                continue
            s = -b[i]
            base = i * n
            for j in range(n):
                s += A[_at(base + j)] * y[j]
            if s > worst and s > threshold[i] + floor:
                worst = s
                p = i
        for j in range(n):
            if flag[m + j] == 0:
                s = y[j] - ub[j]
                if s > worst and s > ulps * abs(ub[j]) + floor:
                    worst = s
                    p = m + j
            if flag[m + n + j] == 0:
                s = lb[j] - y[j]
                if s > worst and s > ulps * abs(lb[j]) + floor:
                    worst = s
                    p = m + n + j
        if p < 0:
            return q
        lam_p = 0.0
        for _inner in range(max_iter):
            # d = J' a_p
            if p < m:
                base = p * n
                for l in range(n):
                    s = 0.0
                    row = l * n
                    for j in range(n):
                        s += Jt[_at(row + j)] * A[_at(base + j)]
                    d[l] = s
            elif p < m + n:
                for l in range(n):
                    d[l] = Jt[_at(l * n + p - m)]
            else:
                for l in range(n):
                    d[l] = -Jt[_at(l * n + p - m - n)]
            # z = J2 d2 (primal direction), rv = R^-1 d1 (dual direction)
            z_norm_sq = 0.0
            for j in range(n):
                z[j] = 0.0
            for l in range(q, n):
                dl = d[l]
                z_norm_sq += dl * dl
                row = l * n
                for j in range(n):
                    z[j] += dl * Jt[_at(row + j)]
            for k in range(q - 1, -1, -1):
                s = d[k]
                for l in range(k + 1, q):
                    s -= R[_at(k * n + l)] * rv[l]
                rv[k] = s * r_inverse[k]
            dependent = z_norm_sq <= _DEPENDENCE_TOL * _DEPENDENCE_TOL
            t_dual = np.inf
            k_drop = -1
            for k in range(q):
                if rv[k] > _RATIO_TOL:
                    ratio = lam[k] / rv[k]
                    if ratio < t_dual:
                        t_dual = ratio
                        k_drop = k
            if dependent:
                if k_drop < 0:
                    return -1  # p cannot be made to hold (or rounding): the careful solver decides
                t_primal = np.inf
            else:
                t_primal = _residual(A, b, lb, ub, n, m, p, y) / z_norm_sq
                if t_primal < 0.0:
                    t_primal = 0.0
            step = t_primal if t_primal <= t_dual else t_dual
            if not dependent:
                for j in range(n):
                    y[j] -= step * z[j]
            for k in range(q):
                lam[k] -= step * rv[k]
            lam_p += step
            if not dependent and t_primal <= t_dual:
                # add p: reflect Jt[q:] so that J' a_p has no component past q
                tail = 0.0
                for l in range(q + 1, n):
                    tail += d[l] * d[l]
                if tail > 0.0:
                    sigma = np.sqrt(z_norm_sq)
                    head = d[q]
                    alpha = -sigma if head >= 0.0 else sigma
                    v[q] = head - alpha
                    for l in range(q + 1, n):
                        v[l] = d[l]
                    # H = I - beta v v', v'v = 2 sigma (sigma + |head|)
                    beta = 1.0 / (sigma * (sigma + abs(head)))
                    for j in range(n):
                        wv[j] = 0.0
                    for l in range(q, n):
                        vl = v[l]
                        row = l * n
                        for j in range(n):
                            wv[j] += vl * Jt[_at(row + j)]
                    for l in range(q, n):
                        factor = beta * v[l]
                        row = l * n
                        for j in range(n):
                            Jt[_at(row + j)] -= factor * wv[j]
                    d[q] = alpha
                for k in range(q + 1):
                    R[_at(k * n + q)] = d[k]
                r_inverse[q] = 1.0 / d[q]
                act[q] = p
                lam[q] = lam_p
                flag[p] = 1
                q += 1
                break
            # drop k_drop and re-triangularise
            lam[k_drop] = 0.0
            flag[act[k_drop]] = 0
            for k in range(k_drop, q - 1):
                act[k] = act[k + 1]
                lam[k] = lam[k + 1]
                for l in range(q):
                    R[_at(l * n + k)] = R[_at(l * n + k + 1)]
            q -= 1
            for k in range(k_drop, q):
                if R[_at((k + 1) * n + k)] != 0.0:
                    c, sn, _r = _rotation(R[_at(k * n + k)], R[_at((k + 1) * n + k)])
                    for l in range(k, q):
                        a1 = R[_at(k * n + l)]
                        a2 = R[_at((k + 1) * n + l)]
                        R[_at(k * n + l)] = c * a1 + sn * a2
                        R[_at((k + 1) * n + l)] = -sn * a1 + c * a2
                    R[_at((k + 1) * n + k)] = 0.0
                    row1 = k * n
                    row2 = (k + 1) * n
                    for j in range(n):
                        a1 = Jt[_at(row1 + j)]
                        a2 = Jt[_at(row2 + j)]
                        Jt[_at(row1 + j)] = c * a1 + sn * a2
                        Jt[_at(row2 + j)] = -sn * a1 + c * a2
                r_inverse[k] = 1.0 / R[_at(k * n + k)]
        else:
            return -1
    return -1


@_inline
def _active_set_point(u_nom, lb, ub, n, m, w, act, q, u, dual):
    """The projection onto the rows ``act[:q]`` (in increasing order) held as
    equalities, checked: ``True`` with ``u`` (clipped into the box) and
    ``dual`` written if the normals are independent, every multiplier is
    ``>= 0`` and every row and bound holds to a few ulps at ``u``."""
    A = w[:m * n]
    b = w[m * n:m * n + m]
    norm = w[m * n + m:m * n + 2 * m]
    off = m * n + 3 * m + 2 * n * n
    Q = w[off:off + n * n]  # row k: the k-th orthonormal vector
    R = w[off + n * n:off + 2 * n * n]
    off += 2 * n * n
    y = w[off + 5 * n:off + 6 * n]
    t = w[off + 6 * n:off + 7 * n]
    c = w[off + 7 * n:off + 8 * n]
    lam = w[off + 8 * n:off + 9 * n]
    # 1 / R[k, k]: the three triangular solves below multiply (a division
    # in each step of their dependency chains measured most of their time)
    r_inverse = w[off:off + n]
    if q > n:
        return False
    # A_S' = Q' R by modified Gram-Schmidt, right-looking: the normals (in
    # index order) are copied into the rows of Q and, once row k is
    # normalised, its component is taken out of every later row. The same
    # operations in the same order as column-by-column MGS, but the q - k
    # products of a step are independent of each other instead of chained.
    for k in range(q):
        p = act[k]
        for j in range(n):
            Q[_at(k * n + j)] = 0.0
        if p < m:
            for j in range(n):
                Q[_at(k * n + j)] = A[_at(p * n + j)]
        elif p < m + n:
            Q[_at(k * n + p - m)] = 1.0
        else:
            Q[_at(k * n + p - m - n)] = -1.0
    for k in range(q):
        r = np.sqrt(_dot(Q, k * n, Q, k * n, n))
        if not r > _DEPENDENCE_TOL:
            return False
        R[_at(k * n + k)] = r
        inverse = 1.0 / r
        r_inverse[k] = inverse
        for j in range(n):
            Q[_at(k * n + j)] *= inverse
        for later in range(k + 1, q):
            s = _dot(Q, k * n, Q, later * n, n)
            R[_at(k * n + later)] = s
            for j in range(n):
                Q[_at(later * n + j)] -= s * Q[_at(k * n + j)]
    # c = R^-T b_S, t = Q y0; y = y0 + Q'(c - t); lam = R^-1 (t - c).
    # The triangular solves are right-looking too (each solved entry is
    # taken out of all later right-hand sides at once).
    for k in range(q):
        p = act[k]
        if p < m:
            c[k] = b[p]
        elif p < m + n:
            c[k] = ub[p - m]
        else:
            c[k] = -lb[p - m - n]
        t[k] = _dot(Q, k * n, u_nom, 0, n)
    _forward_solve(R, r_inverse, n, q, c)
    for j in range(n):
        y[j] = u_nom[j]
    for k in range(q):
        delta = c[k] - t[k]
        lam[k] = -delta
        for j in range(n):
            y[j] += Q[_at(k * n + j)] * delta
    # one step of refinement on the active residuals: y -= Q' R^-T r_S
    for k in range(q):
        c[k] = _residual(A, b, lb, ub, n, m, act[k], y)
    _forward_solve(R, r_inverse, n, q, c)
    for k in range(q):
        lam[k] += c[k]
        for j in range(n):
            y[j] -= Q[_at(k * n + j)] * c[k]
    for k in range(q - 1, -1, -1):
        lam_k = lam[k] * r_inverse[k]
        lam[k] = lam_k
        if not lam_k >= 0.0:
            return False
        for earlier in range(k):
            lam[earlier] -= R[_at(earlier * n + k)] * lam_k
    # clip, then every row and bound to a few ulps of its terms
    u_size = 0.0
    for j in range(n):
        x = y[j]
        if x < lb[j]:
            x = lb[j]
        if x > ub[j]:
            x = ub[j]
        u[j] = x
        u_size += abs(x)
    for j in range(n):
        if y[j] - ub[j] > _VERIFY_ULPS * _EPS * (abs(ub[j]) + u_size + 1.0):
            return False
        if lb[j] - y[j] > _VERIFY_ULPS * _EPS * (abs(lb[j]) + u_size + 1.0):
            return False
    for i in range(m):
        if norm[i] == 0.0:
            continue
        s = _dot(A, i * n, u, 0, n) - b[i]
        if s > _VERIFY_ULPS * _EPS * (abs(b[i]) + u_size + 1.0 / norm[i]):
            return False
    for i in range(m + n):
        dual[i] = 0.0
    for k in range(q):
        p = act[k]
        if p < m:
            dual[p] = lam[k] / norm[p]
        elif p < m + n:
            dual[p] += lam[k]
        else:
            dual[p - n] -= lam[k]
    return True


@_inline
def _sorted_active(act, flag, rows):
    """``act[:q]`` = the flagged rows in increasing order; returns ``q``."""
    q = 0
    for i in range(rows):
        if flag[i] != 0:
            act[q] = i
            q += 1
    return q


@_kernel
def fast_project(u_nom, lb, ub, G, h, u, dual, w, act, flag, warm):
    """Cold lean solve (inputs already validated, ``n > 1``): ``True`` with
    ``u``, ``dual`` written and the active set recorded in ``warm``
    (``warm[0]`` = q, ``warm[1:q+1]`` the rows), else ``False`` (``warm[0] = -1``)."""
    n = u_nom.shape[0]
    m = G.shape[0]
    warm[0] = -1
    if not _setup(G, h, n, m, w):
        return False
    q = _find_active_set(u_nom, lb, ub, n, m, w, act, flag, 4 * (n + m) + 16)
    if q < 0:
        return False
    q = _sorted_active(act, flag, m + 2 * n)
    if not _active_set_point(u_nom, lb, ub, n, m, w, act, q, u, dual):
        return False
    warm[0] = q
    for k in range(q):
        warm[1 + k] = act[k]
    return True


@_kernel
def warm_project(u_nom, lb, ub, G, h, u, dual, w, act, flag, warm):
    """:func:`fast_project`, first trying the active set recorded in ``warm``
    by the previous call (accepted only if it passes the same check: it is
    then the KKT point); cold otherwise."""
    n = u_nom.shape[0]
    m = G.shape[0]
    q = warm[0]
    if 0 <= q <= n:
        ok = True
        for k in range(q):
            p = warm[1 + k]
            if p < 0 or p >= m + 2 * n or (k > 0 and p <= warm[k]):
                ok = False
            act[k] = p
        if ok and _setup(G, h, n, m, w):
            if _active_set_point(u_nom, lb, ub, n, m, w, act, q, u, dual):
                return True
    return fast_project(u_nom, lb, ub, G, h, u, dual, w, act, flag, warm)
