"""The convex polygon of plants in ``theta = (a, b)``: the prior quadrilateral, a cut, the nearest point,
the (tau, k) box and the point estimate (:mod:`safefilter.cruise.estimation.set_membership` uses them).

Rounding never cuts the true plant away: every cut moves outwards by ``_CUT_ULPS`` ulps of the terms
of ``n . theta - d``, the prior quadrilateral is inflated by ``_PRIOR_ULPS``, the (tau, k) box
rounded outwards by ``_BOX_ULPS``, and a cut that would need more vertices than the capacity is
skipped (a superset). docs/cruise.md ("Implementation notes").
"""

from __future__ import annotations

import math

from safefilter._numba import kernel
from safefilter.cruise.estimation.layout import (
    BOX,
    B_MAX,
    CAPACITY,
    DT,
    EST_AB,
    EST_TAU_K,
    HEADER,
    N_SAMPLES,
    N_VERT,
    PRIOR,
    SKIPPED,
    S_UU,
    S_UY,
    S_VU,
    S_VV,
    S_VY,
)

_EPS = 2.220446049250313e-16
# Outward margin of every cut, in ulps of the terms of n . theta - d (module docstring).
_CUT_ULPS = 32.0
# Relative inflation of the prior quadrilateral and outward rounding of the (tau, k) box.
_PRIOR_ULPS = 32.0
_BOX_ULPS = 4.0
# Below this relative determinant the normal equations do not determine (a, b).
_LS_CONDITION = 1e-10


@kernel
def prior_quadrilateral(state):
    """The polygon back to the prior box ``[tau_lo, tau_hi] x [k_lo, k_hi]`` (``PRIOR``), mapped exactly to
    ``(a, b)`` and inflated outwards by a few ulps; ``B_MAX`` its largest ``b``."""
    cap = int(state[CAPACITY])
    dt = state[DT]
    tau_lo, tau_hi, k_lo, k_hi = state[PRIOR], state[PRIOR + 1], state[PRIOR + 2], state[PRIOR + 3]
    one_minus_a_lo = -math.expm1(-dt / tau_lo)  # 1 - a without cancellation
    one_minus_a_hi = -math.expm1(-dt / tau_hi)
    # Inflate along the edges: a outwards by a few ulps, the slanted edges
    # b = k*(1 - a) evaluated at the moved a and then shifted outwards by a few
    # ulps of the largest b (scaling the vertices would tilt those edges inwards).
    a_lo = math.exp(-dt / tau_lo)
    a_hi = math.exp(-dt / tau_hi)
    da_lo = _PRIOR_ULPS * _EPS * a_lo
    da_hi = _PRIOR_ULPS * _EPS * a_hi
    b_max = k_hi * (one_minus_a_lo + da_lo)
    db = _PRIOR_ULPS * _EPS * b_max
    A = HEADER
    B = HEADER + cap
    # counter-clockwise: bottom edge b = k_lo*(1 - a) left to right, then the top edge back
    state[A + 0], state[B + 0] = a_lo - da_lo, k_lo * (one_minus_a_lo + da_lo) - db
    state[A + 1], state[B + 1] = a_hi + da_hi, k_lo * (one_minus_a_hi - da_hi) - db
    state[A + 2], state[B + 2] = a_hi + da_hi, k_hi * (one_minus_a_hi - da_hi) + db
    state[A + 3], state[B + 3] = a_lo - da_lo, k_hi * (one_minus_a_lo + da_lo) + db
    state[N_VERT] = 4.0
    state[B_MAX] = b_max + db


@kernel
def cut(state, na, nb, d):
    """Clip the polygon by ``na*a + nb*b <= d`` (plus the rounding margin). Returns True if it changed."""
    n = int(state[N_VERT])
    if n == 0:
        return False
    cap = int(state[CAPACITY])
    A = HEADER
    B = HEADER + cap
    SA = HEADER + 2 * cap
    SB = SA + cap + 1
    d = d + _CUT_ULPS * _EPS * (abs(na) + abs(nb) * state[B_MAX] + abs(d))
    inside = True
    for i in range(n):
        if na * state[A + i] + nb * state[B + i] > d:
            inside = False
            break
    if inside:  # the usual case once the set is small: nothing to do
        return False
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ai, bi, aj, bj = state[A + i], state[B + i], state[A + j], state[B + j]
        fi = na * ai + nb * bi - d
        fj = na * aj + nb * bj - d
        if fi <= 0.0:
            if m <= cap:
                state[SA + m] = ai
                state[SB + m] = bi
            m += 1
        if (fi < 0.0 and fj > 0.0) or (fi > 0.0 and fj < 0.0):
            t = fi / (fi - fj)
            if m <= cap:
                state[SA + m] = ai + t * (aj - ai)
                state[SB + m] = bi + t * (bj - bi)
            m += 1
    if m > cap:  # keep the larger polygon: a superset never excludes the plant
        state[SKIPPED] += 1.0
        return False
    # m == 0 (the set is empty) leaves the vertex list untouched: update() relies on it
    for i in range(m):
        state[A + i] = state[SA + i]
        state[B + i] = state[SB + i]
    state[N_VERT] = float(m)
    return True


@kernel
def nearest_point(state, a, b):
    """The point of the polygon nearest ``(a, b)`` (Euclidean)."""
    n = int(state[N_VERT])
    cap = int(state[CAPACITY])
    A = HEADER
    B = HEADER + cap
    inside = n >= 3
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        cross = (state[A + j] - state[A + i]) * (b - state[B + i]) - (state[B + j] - state[B + i]) * (a - state[A + i])
        if cross < 0.0:
            inside = False
            break
    if inside:
        return a, b
    best = math.inf
    pa, pb = state[A], state[B]
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ea = state[A + j] - state[A + i]
        eb = state[B + j] - state[B + i]
        length2 = ea * ea + eb * eb
        t = 0.0
        if length2 > 0.0:
            t = ((a - state[A + i]) * ea + (b - state[B + i]) * eb) / length2
            t = min(max(t, 0.0), 1.0)
        qa = state[A + i] + t * ea
        qb = state[B + i] + t * eb
        dist2 = (qa - a) * (qa - a) + (qb - b) * (qb - b)
        if dist2 < best:
            best = dist2
            pa, pb = qa, qb
    return pa, pb


@kernel
def refresh(state, polygon_changed):
    """Recompute the (tau, k) box (when ``polygon_changed`` is not 0) and the point estimate.
    (A float: numba compiles a kernel once per argument type, and a literal ``True`` is a type of
    its own.)"""
    n = int(state[N_VERT])
    if n == 0:
        for j in range(BOX, EST_TAU_K + 2):  # box and estimate
            state[j] = math.nan
        return
    cap = int(state[CAPACITY])
    dt = state[DT]
    A = HEADER
    B = HEADER + cap
    if polygon_changed != 0.0:
        a_min = math.inf
        a_max = -math.inf
        k_min = math.inf
        k_max = -math.inf
        for i in range(n):
            a = state[A + i]
            b = state[B + i]
            a_min = min(a_min, a)
            a_max = max(a_max, a)
            kk = b / (1.0 - a)
            k_min = min(k_min, kk)
            k_max = max(k_max, kk)
        down = 1.0 - _BOX_ULPS * _EPS
        up = 1.0 + _BOX_ULPS * _EPS
        tau_lo = -dt / math.log(a_min) * down if a_min > 0.0 else 0.0
        tau_hi = -dt / math.log(a_max) * up if a_max < 1.0 else math.inf
        k_min *= down
        k_max *= up
        p_tau_lo, p_tau_hi, p_k_lo, p_k_hi = state[PRIOR], state[PRIOR + 1], state[PRIOR + 2], state[PRIOR + 3]
        # the true plant is in the prior box, so the prior bounds are valid bounds too
        tau_hi = min(tau_hi, p_tau_hi)
        tau_lo = min(max(tau_lo, p_tau_lo), tau_hi)
        k_max = min(k_max, p_k_hi)
        k_min = min(max(k_min, p_k_lo), k_max)
        state[BOX] = tau_lo
        state[BOX + 1] = tau_hi
        state[BOX + 2] = k_min
        state[BOX + 3] = k_max
    tau_lo, tau_hi, k_min, k_max = state[BOX], state[BOX + 1], state[BOX + 2], state[BOX + 3]
    # point estimate: least squares, else the vertex centroid, projected onto the polygon
    s_vv, s_vu, s_uu = state[S_VV], state[S_VU], state[S_UU]
    det = s_vv * s_uu - s_vu * s_vu
    if state[N_SAMPLES] >= 2.0 and det > _LS_CONDITION * s_vv * s_uu and math.isfinite(det):
        a = (s_uu * state[S_VY] - s_vu * state[S_UY]) / det
        b = (s_vv * state[S_UY] - s_vu * state[S_VY]) / det
    else:
        a = 0.0
        b = 0.0
        for i in range(n):
            a += state[A + i]
            b += state[B + i]
        a /= n
        b /= n
    a, b = nearest_point(state, a, b)
    state[EST_AB] = a
    state[EST_AB + 1] = b
    tau = -dt / math.log(a) if 0.0 < a < 1.0 else tau_hi
    k = b / (1.0 - a) if a < 1.0 else k_max
    state[EST_TAU_K] = min(max(tau, tau_lo), tau_hi)
    state[EST_TAU_K + 1] = min(max(k, k_min), k_max)
