"""A textbook Goldfarb-Idnani for the projection, in numba, without safeguards: a baseline.

    minimize 1/2 ||u - u_nom||^2   s.t.   G u <= h,   lb <= u <= ub

The dual active-set method with the identity Hessian as in Goldfarb & Idnani (1983): start at
``u_nom`` (``J = I``, no active rows), add the most violated row (raw residual, no normalisation),
step along ``z = J2 J2' n_p`` with the dual direction ``r = R^-1 J1' n_p``, drop the row whose
multiplier reaches zero first, keep ``N = J1 R`` by Givens rotations. No scaling, no tolerance
beyond ``1e-12`` on the residual and ``1e-14`` on ``n_p' z``, no check of the answer, no
recomputation of it from the active set, no handling of degenerate or infeasible problems
(returns ``-1``/``-2``). What the core adds to this (normalised rows, the answer recomputed from
the active set and checked, the careful fallback) is the price of an exact answer; this shows
what the method itself costs on the benchmark's instances (``iterations.py``).
"""

import numba
import numpy as np

nj = numba.njit(nogil=True, _nrt=False, error_model="numpy", cache=True)


@nj
def _normal(G, m, n, p, j):
    """Entry ``j`` of the normal of row ``p``: ``G`` rows, then ``+e_j`` (upper), then ``-e_j`` (lower)."""
    if p < m:
        return G[p, j]
    if p < m + n:
        return 1.0 if p - m == j else 0.0
    return -1.0 if p - m - n == j else 0.0


@nj
def _rhs(h, lb, ub, m, n, p):
    if p < m:
        return h[p]
    if p < m + n:
        return ub[p - m]
    return -lb[p - m - n]


@nj
def solve(u_nom, lb, ub, G, h, x, J, R, lam, act, d, z, r, flag):
    """The projection into ``x``; returns the number of active rows (``-1``: infeasible,
    ``-2``: 200 additions)."""
    n = u_nom.shape[0]
    m = G.shape[0]
    for j in range(n):
        x[j] = u_nom[j]
        for l in range(n):
            J[j, l] = 0.0
        J[j, j] = 1.0
    for i in range(m + 2 * n):
        flag[i] = 0
    q = 0
    for _ in range(200):
        p = -1
        worst = 1e-12
        for i in range(m):
            if flag[i]:
                continue
            s = -h[i]
            for j in range(n):
                s += G[i, j] * x[j]
            if s > worst:
                worst = s
                p = i
        for j in range(n):
            if not flag[m + j] and x[j] - ub[j] > worst:
                worst = x[j] - ub[j]
                p = m + j
            if not flag[m + n + j] and lb[j] - x[j] > worst:
                worst = lb[j] - x[j]
                p = m + n + j
        if p < 0:
            return q
        lam_p = 0.0
        while True:
            for l in range(n):
                s = 0.0
                for j in range(n):
                    s += J[j, l] * _normal(G, m, n, p, j)
                d[l] = s
            for j in range(n):
                s = 0.0
                for l in range(q, n):
                    s += J[j, l] * d[l]
                z[j] = s
            for k in range(q - 1, -1, -1):
                s = d[k]
                for l in range(k + 1, q):
                    s -= R[k, l] * r[l]
                r[k] = s / R[k, k]
            curvature = 0.0
            for j in range(n):
                curvature += z[j] * _normal(G, m, n, p, j)
            t_dual = np.inf
            k_drop = -1
            for k in range(q):
                if r[k] > 0.0 and lam[k] / r[k] < t_dual:
                    t_dual = lam[k] / r[k]
                    k_drop = k
            t_primal = np.inf
            if abs(curvature) > 1e-14:
                s = -_rhs(h, lb, ub, m, n, p)
                for j in range(n):
                    s += _normal(G, m, n, p, j) * x[j]
                t_primal = s / curvature
            if t_dual == np.inf and t_primal == np.inf:
                return -1
            t = min(t_dual, t_primal)
            if t_primal < np.inf:
                for j in range(n):
                    x[j] -= t * z[j]
            for k in range(q):
                lam[k] -= t * r[k]
            lam_p += t
            if t == t_primal:
                # add p: rotate d[q:] onto d[q], from the bottom
                for l in range(n - 1, q, -1):
                    a = d[l - 1]
                    b = d[l]
                    if b == 0.0:
                        continue
                    rr = np.sqrt(a * a + b * b)
                    c = a / rr
                    sn = b / rr
                    d[l - 1] = rr
                    d[l] = 0.0
                    for j in range(n):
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
            flag[act[k_drop]] = 0
            for k in range(k_drop, q - 1):
                act[k] = act[k + 1]
                lam[k] = lam[k + 1]
                for l in range(q):
                    R[l, k] = R[l, k + 1]
            q -= 1
            for k in range(k_drop, q):
                a = R[k, k]
                b = R[k + 1, k]
                if b == 0.0:
                    continue
                rr = np.sqrt(a * a + b * b)
                c = a / rr
                sn = b / rr
                for l in range(k, q):
                    a1 = R[k, l]
                    a2 = R[k + 1, l]
                    R[k, l] = c * a1 + sn * a2
                    R[k + 1, l] = -sn * a1 + c * a2
                R[k + 1, k] = 0.0
                for j in range(n):
                    a1 = J[j, k]
                    a2 = J[j, k + 1]
                    J[j, k] = c * a1 + sn * a2
                    J[j, k + 1] = -sn * a1 + c * a2
    return -2

_harness = numba.njit(nogil=True, _nrt=False, cache=True)


@_harness
def loop(repeats, U, LB, UB, Gs, Hs, x, J, R, lam, act, d, z, r, flag):
    """``repeats`` times over the stacked instances; the sum of the returned counts."""
    total = 0
    for _ in range(repeats):
        for i in range(U.shape[0]):
            total += solve(U[i], LB[i], UB[i], Gs[i], Hs[i], x, J, R, lam, act, d, z, r, flag)
    return total


def work_arrays(n, m):
    """``(x, J, R, lam, act, d, z, r, flag)`` for :func:`solve`; the answer is ``x``."""
    return (np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(n + 1, np.int64),
            np.empty(n), np.empty(n), np.empty(n), np.empty(m + 2 * n, np.int64))
