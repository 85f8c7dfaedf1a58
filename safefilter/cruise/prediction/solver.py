"""Solving the horizon QP built in ``pw`` (:func:`safefilter.cruise.prediction.horizon.build`).

``min 1/2 u'Hu + f'u  s.t.  G u <= h`` becomes, with ``H = L L'`` (Cholesky)
and ``w = L'u``, the projection ``min 1/2 ||w - w_nom||^2``, ``w_nom = -L^{-1} f``,
onto the rows ``(L^{-1} g_i)' w <= h_i``. Warm start: the previous
tick's active rows, kept by what they are (a block end, the terminal row, a
bound) and not by index, are tried first as equalities; accepted only when
that is the answer (KKT), otherwise daqp solves it cold
(:mod:`safefilter.cruise.prediction.daqp_call`; where it finds no point the tick uses the PMP
law). The math is in docs/design.md, section 2.1.
"""

import math

from safefilter._numba import kernel_inline
from safefilter.core.kernels import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.cruise.prediction import daqp_call
from safefilter.cruise.prediction.horizon import build
from safefilter.cruise.prediction.work import (
    RELAXED_COUNT,
    ROWS_MAX,
    STATUS,
    WARM_HITS,
    WORK_SIZE,
    _N_ACTIVE,
    _OFF_ACT_END,
    _OFF_ACT_ROW,
    _OFF_ACT_TYPE,
    _OFF_DAQP,
    _OFF_DUAL,
    _OFF_ENDS,
    _OFF_F,
    _OFF_G,
    _OFF_GRAM,
    _OFF_GRAM_L,
    _OFF_GW,
    _OFF_H,
    _OFF_HV,
    _OFF_L,
    _OFF_LAMBDA,
    _OFF_LEN,
    _OFF_LINV,
    _OFF_U,
    _OFF_W,
    _OFF_WNOM,
    _TICK_NOW,
    _U_MAX,
    _U_MIN,
    _WARM,
)


@kernel_inline
def unsolved(pw, status):
    """``(nan, status)`` for a horizon problem not solved (``RELAXED`` or ``INVALID_INPUT``): the
    status in ``pw[STATUS]``, and counted in ``pw[RELAXED_COUNT]`` (the caller uses the PMP law)."""
    pw[STATUS] = status
    pw[RELAXED_COUNT] += 1.0
    return math.nan, status


@kernel_inline
def _cholesky(H, L, n):
    """``H = L L'`` (lower); False if ``H`` is not numerically positive definite."""
    for j in range(n):
        d = H[j, j]
        for a in range(j):
            d -= L[j, a] * L[j, a]
        if not d > 0.0:
            return False
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, n):
            x = H[i, j]
            for a in range(j):
                x -= L[i, a] * L[j, a]
            L[i, j] = x / ljj
        for i in range(j):
            L[i, j] = 0.0
    return True


@kernel_inline
def _lower_inverse(L, Linv, n):
    """``Linv = L^{-1}`` by forward substitution, column by column."""
    for col in range(n):
        for i in range(n):
            if i < col:
                Linv[i, col] = 0.0
                continue
            x = 1.0 if i == col else 0.0
            for a in range(col, i):
                x -= L[i, a] * Linv[a, col]
            Linv[i, col] = x / L[i, i]


@kernel_inline
def _block_ends(pw, n):
    """Writes the absolute end tick of every block at ``pw[_OFF_ENDS:]`` (no view returned:
    the tick's kernels run without reference counting, which cannot return a new view)."""
    total = pw[_TICK_NOW]
    for j in range(n):
        total += pw[_OFF_LEN + j]
        pw[_OFF_ENDS + j] = total


@kernel_inline
def _remember(pw, n, m, dual):
    """Keep the active rows (positive multipliers) by what they are, not by index: a block
    keeps its absolute end tick from one tick to the next while indices shift."""
    _block_ends(pw, n)
    ends = pw[_OFF_ENDS:_OFF_ENDS + n]
    nt = m - 2 * n  # n (lead and rate rows) or n + 1 (gap rows and the terminal row)
    count = 0
    for row in range(m):
        if dual[row] > 0.0:
            if row < n:
                kind, blk = 0, row
            elif row < nt:
                kind, blk = 1, n - 1
            elif row < nt + n:
                kind, blk = 2, row - nt
            else:
                kind, blk = 3, row - nt - n
            pw[_OFF_ACT_TYPE + count] = kind
            pw[_OFF_ACT_END + count] = ends[blk]
            count += 1
    pw[_N_ACTIVE] = count


@kernel_inline
def _warm_solve(pw, n, m, Gw, hv, w_nom, w, dual):
    """Try the previous tick's active set: the projection of ``w_nom`` onto its rows held
    as equalities. Accepted only when it is the answer (KKT): every multiplier positive and
    every row met within 1e-12 relative; otherwise False and daqp solves it cold."""
    count = int(pw[_N_ACTIVE])
    if count < 0:
        return False
    _block_ends(pw, n)
    ends = pw[_OFF_ENDS:_OFF_ENDS + n]
    nt = m - 2 * n
    rows = pw[_OFF_ACT_ROW:_OFF_ACT_ROW + ROWS_MAX]
    k = 0
    for i in range(count):
        kind = int(pw[_OFF_ACT_TYPE + i])
        if kind == 1:
            if nt > n:
                rows[k] = n
                k += 1
            continue
        end = pw[_OFF_ACT_END + i]
        for j in range(n):
            if ends[j] == end:
                rows[k] = j if kind == 0 else (nt + j if kind == 2 else nt + n + j)
                k += 1
                break
    if k > n:
        return False
    gram = pw[_OFF_GRAM:_OFF_GRAM + k * k].reshape((k, k))
    gram_l = pw[_OFF_GRAM_L:_OFF_GRAM_L + k * k].reshape((k, k))
    lam = pw[_OFF_LAMBDA:_OFF_LAMBDA + k]
    for a in range(k):
        ra = int(rows[a])
        x = -hv[ra]
        for i in range(n):
            x += Gw[ra, i] * w_nom[i]
        lam[a] = x
        for b in range(a + 1):
            rb = int(rows[b])
            y = 0.0
            for i in range(n):
                y += Gw[ra, i] * Gw[rb, i]
            gram[a, b] = y
            gram[b, a] = y
    if k > 0:
        if not _cholesky(gram, gram_l, k):
            return False
        # lam = gram^{-1} (G_A w_nom - h_A): forward then backward substitution
        for a in range(k):
            x = lam[a]
            for b in range(a):
                x -= gram_l[a, b] * lam[b]
            lam[a] = x / gram_l[a, a]
        for a in range(k - 1, -1, -1):
            x = lam[a]
            for b in range(a + 1, k):
                x -= gram_l[b, a] * lam[b]
            lam[a] = x / gram_l[a, a]
    for i in range(n):
        w[i] = w_nom[i]
    for a in range(k):
        if not lam[a] > 0.0:
            return False
        ra = int(rows[a])
        for i in range(n):
            w[i] -= lam[a] * Gw[ra, i]
    w_norm = 0.0
    for i in range(n):
        w_norm += w[i] * w[i]
    w_norm = math.sqrt(w_norm)
    for row in range(m):
        r = -hv[row]
        g_norm = 0.0
        for i in range(n):
            r += Gw[row, i] * w[i]
            g_norm += Gw[row, i] * Gw[row, i]
        if r > 1e-12 * max(1.0, abs(hv[row]), math.sqrt(g_norm) * w_norm):
            return False
    for row in range(m + n):
        dual[row] = 0.0
    for a in range(k):
        dual[int(rows[a])] = lam[a]
    return True


@kernel_inline
def _cold_solve(pw, n, m, Gw, hv, w_nom, w, dual):
    """The projection of ``w_nom`` onto the rows by daqp (:func:`daqp_call.project`): ``OPTIMAL``
    with the rows' multipliers in ``dual``, ``RELAXED`` when daqp finds no point, ``INVALID_INPUT``
    for non-finite data (NaN or inf in ``w_nom`` or ``Gw``, NaN or ``-inf`` in ``hv``)."""
    for i in range(m + n):
        dual[i] = 0.0
    for i in range(n):
        if not math.isfinite(w_nom[i]):
            return INVALID_INPUT
    for row in range(m):
        if math.isnan(hv[row]) or hv[row] == -math.inf:
            return INVALID_INPUT
        for i in range(n):
            if not math.isfinite(Gw[row, i]):
                return INVALID_INPUT
    buffer = pw[_OFF_DAQP:WORK_SIZE]
    if not daqp_call.project(w_nom, Gw, hv, w, dual, buffer):
        for i in range(m + n):
            dual[i] = 0.0
        return RELAXED
    return OPTIMAL


@kernel_inline
def solve(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows=0.0, k_spread=0.0):
    """Build and solve this tick's horizon QP. Returns ``(u_0, status)``. Inlined: the ticks
    call it compiled once, through :mod:`safefilter.cruise.prediction.entry`.

    Warm start: the rows active at the previous tick (kept by block, so the shift of the
    blocks does not lose them) are tried first as equalities; when that point satisfies the
    KKT conditions (positive multipliers, every row within 1e-12 relative) it is the answer
    and daqp is not called; else daqp solves it cold.

    ``status``: ``OPTIMAL`` (``u_0`` is the plan's first input, the
    whole plan at ``plan(pw)``), ``RELAXED`` (daqp found no point of the horizon problem)
    or ``INVALID_INPUT`` (a model with ``tau <= 0`` or ``k <= 0``, non-finite data or a
    Hessian that is not positive definite); on the last two the caller falls back to the PMP
    law, and ``pw[RELAXED_COUNT]`` counts them.
    """
    if not (tau > 0.0 and k > 0.0 and math.isfinite(tau) and math.isfinite(k) and math.isfinite(s)
            and math.isfinite(p) and math.isfinite(v) and math.isfinite(p_f) and math.isfinite(v_f)
            and math.isfinite(a_f) and math.isfinite(tau_rows) and math.isfinite(k_spread)):
        return unsolved(pw, INVALID_INPUT)
    n, m = build(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)
    H = pw[_OFF_H:_OFF_H + n * n].reshape((n, n))
    L = pw[_OFF_L:_OFF_L + n * n].reshape((n, n))
    Linv = pw[_OFF_LINV:_OFF_LINV + n * n].reshape((n, n))
    f = pw[_OFF_F:_OFF_F + n]
    G = pw[_OFF_G:_OFF_G + m * n].reshape((m, n))
    Gw = pw[_OFF_GW:_OFF_GW + m * n].reshape((m, n))
    hv = pw[_OFF_HV:_OFF_HV + m]
    w_nom = pw[_OFF_WNOM:_OFF_WNOM + n]
    w = pw[_OFF_W:_OFF_W + n]
    u = pw[_OFF_U:_OFF_U + n]
    if not _cholesky(H, L, n):
        pw[_N_ACTIVE] = -1.0
        return unsolved(pw, INVALID_INPUT)
    _lower_inverse(L, Linv, n)
    for i in range(n):
        x = 0.0
        for a in range(i + 1):
            x -= Linv[i, a] * f[a]
        w_nom[i] = x
    # row g.u = g.L^{-T} w = (L^{-1} g).w
    for row in range(m):
        for i in range(n):
            x = 0.0
            for a in range(i + 1):
                x += Linv[i, a] * G[row, a]
            Gw[row, i] = x
    dual = pw[_OFF_DUAL:_OFF_DUAL + m + n]
    if pw[_WARM] != 0.0 and _warm_solve(pw, n, m, Gw, hv, w_nom, w, dual):
        status = OPTIMAL
        pw[WARM_HITS] += 1.0
    else:
        status = _cold_solve(pw, n, m, Gw, hv, w_nom, w, dual)
    if status != OPTIMAL:
        pw[_N_ACTIVE] = -1.0
        return unsolved(pw, status)
    pw[STATUS] = OPTIMAL
    _remember(pw, n, m, dual)
    # u = L^{-T} w: back substitution
    for i in range(n - 1, -1, -1):
        x = w[i]
        for a in range(i + 1, n):
            x -= L[a, i] * u[a]
        u[i] = x / L[i, i]
    # U holds to rounding through the change of variables; make it exact
    for i in range(n):
        if u[i] < pw[_U_MIN]:
            u[i] = pw[_U_MIN]
        if u[i] > pw[_U_MAX]:
            u[i] = pw[_U_MAX]
    return u[0], OPTIMAL
