"""The careful solver for ``n > 1``: Goldfarb & Idnani's dual active-set method
with the identity Hessian, on rows stacked into ``A y <= b`` (unit-normalised,
bounds as rows ``+-e_j``, optionally lifted with one slack column per row for
the least-violation stage), with refinement and a final check of every row.
The method and the stages that call it are described in
:mod:`safefilter.core.kernels`.
"""

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core._tolerances import _DEPENDENCE_TOL, _EPS, _RATIO_TOL, _TINY_ROW, _VERIFY_ULPS, _VIOLATION_ULPS

_GI_OK = 0
_GI_INFEASIBLE = 1
_GI_ITERATION_LIMIT = 2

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
