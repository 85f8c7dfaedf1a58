"""The rows stage of the tick: one row ``g_j*u <= h_j`` per plant ``(tau_j, k_j)``, written in ``work``.

``paper``: the tangency row the constrained arc solves; ``continuous``: the HOCBF
condition ``c'' + k1*c' + k0*c <= 0`` (docs/design.md, section 3); ``exact``: the
rows on the exact zero-order-hold map (section 4); ``braking``: one bound
``u <= u_bar`` (section 4.7, :mod:`safefilter.cruise.braking`), the exact rows
where its assumptions fail. Every row is tightened to the worst measured state
(section 5). The rows of every tick are inlined (measured slower as calls); the braking
stages are kernels the braking families link (:mod:`safefilter.cruise.family`).
"""

import math

from safefilter._numba import kernel, kernel_inline
from safefilter.cruise import braking as _braking
from safefilter.cruise.memory import (
    BRAKING_BOUND,
    BRAKING_LAG_ROWS,
    DT,
    GAMMA_DT,
    K0,
    K1,
    MODE_ADAPTIVE,
    ROW_G,
    ROW_V,
    U_MAX,
    U_MIN,
    VERTEX_K,
    VERTEX_TAU,
)


@kernel_inline
def paper_row(mem, work, v_f, a_f, xi):
    """The tangency row the constrained arc solves (``c'' = 0`` at ``v = v_f``)."""
    work[0, 0] = mem[ROW_G]
    work[1, 0] = mem[ROW_V] * v_f + xi * a_f


@kernel
def braking_row(mem, work, mode, c, v, v_f, a_f, xi, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi):
    """The braking invariant's bound ``u <= u_bar`` for every plant of the box from the worst
    measured state, written in each of the ``m`` rows. Returns ``(braking, refine, c_worst,
    v_worst, lag_rows, tau_lo, tau_hi, k_lo, k_hi)``: the row used (a ``BRAKING_*`` code,
    ``BRAKING_LAG_ROWS`` when an assumption fails and the exact rows stand in), whether the
    bound is refined up to ``u_nom`` once it is known, and the chord lag of the plan's rows."""
    if mode != MODE_ADAPTIVE:
        tau_lo, tau_hi = mem[VERTEX_TAU], mem[VERTEX_TAU + 3]
        k_lo, k_hi = mem[VERTEX_K], mem[VERTEX_K + 3]
    braking = BRAKING_LAG_ROWS
    refine = False
    lag_rows = 0.0
    u_b = mem[U_MIN]
    w_b = max(k_lo * u_b, k_hi * u_b)
    c_worst = c + xi * w_p
    v_worst = v + w_v
    if (_braking.assumptions_hold(v_f, a_f, w_b) and math.isfinite(c_worst) and math.isfinite(v_worst)
            and tau_lo > 0.0 and tau_hi >= tau_lo and k_hi >= k_lo):
        # the ends of U now; a bisection, if needed, once u_nom is known (braking_refine)
        code, u_bar = _braking.screen(c_worst, v_worst, v_f, tau_lo, tau_hi, k_lo, k_hi, mem[DT], xi, u_b,
                                      mem[U_MAX])
        if code != _braking.BOUND_NOT_FINITE and math.isfinite(u_bar):
            braking = BRAKING_BOUND if code == _braking.BOUND_BISECT else code
            refine = code == _braking.BOUND_BISECT
            lag_rows = _braking.chord_lag(v_worst, v_f, tau_hi, w_b)
            for j in range(work.shape[1]):
                work[0, j] = 1.0
                work[1, j] = u_bar  # u_min while a refinement is pending: finite, replaced below
    return braking, refine, c_worst, v_worst, lag_rows, tau_lo, tau_hi, k_lo, k_hi


@kernel_inline
def exact_rows(mem, work, mode, c, v, v_f, a_f, xi, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi):
    """The rows on the exact hold map, ``H = c + tau*xi*(v - v_f)`` over one hold:
    ``g*u <= xi*(v_f + tau*a_f) + xi*min(a_f, 0)*dt/2 - (gamma/dt)*H_worst``. Returns the
    rows' ``base`` (its finiteness is checked with the rows)."""
    gamma_dt = mem[GAMMA_DT]
    base = xi * v_f + xi * min(a_f, 0.0) * 0.5 * mem[DT] - gamma_dt * (c + xi * w_p)
    slope = xi * (a_f - gamma_dt * (v + w_v - v_f))
    for j in range(work.shape[1]):
        if mode == MODE_ADAPTIVE:
            tau_j = tau_lo if j < 2 else tau_hi
            k_j = k_lo if j % 2 == 0 else k_hi
        else:
            tau_j = mem[VERTEX_TAU + j]
            k_j = mem[VERTEX_K + j]
        work[0, j] = xi * k_j
        work[1, j] = base + tau_j * slope
    return base


@kernel_inline
def continuous_rows(mem, work, mode, base, v, xi, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi):
    """The continuous-time rows ``(xi*k_j/tau_j)*u <= xi*(v/tau_j + a_f) - k1*xi*(v - v_f) - k0*c``,
    tightened to the worst measured state (``base`` holds the terms without ``v/tau_j``)."""
    for j in range(work.shape[1]):
        if mode == MODE_ADAPTIVE:
            tau_j = tau_lo if j < 2 else tau_hi
            k_j = k_lo if j % 2 == 0 else k_hi
            row_v = xi / tau_j
            work[0, j] = xi * k_j / tau_j
        else:
            row_v = mem[ROW_V + j]
            work[0, j] = mem[ROW_G + j]
        # the worst measured state: v enters h with xi/tau_j - k1*xi, c with -k0
        tighten = abs(row_v - mem[K1] * xi) * w_v + mem[K0] * xi * w_p
        work[1, j] = row_v * v + base - tighten


@kernel_inline
def rows_finite(mem, work, base, v, c):
    """Finite but absurd measurements (``|v| ~ 1e307``) overflow the rows; an infinite ``h``
    would read as "row off" to the projection, so they count as invalid (before they can arm)."""
    if not (math.isfinite(base) and math.isfinite(mem[ROW_V] * v) and math.isfinite(c)):
        return False
    for j in range(work.shape[1]):
        if not math.isfinite(work[1, j]):
            return False
    return True


@kernel
def braking_refine(mem, work, c_worst, v_worst, v_f, xi, tau_lo, tau_hi, k_lo, k_hi, u_nom):
    """The braking row between ``u_min`` (shown safe) and ``u_nom``: ``u_nom`` itself when it is shown safe."""
    u_bar = _braking.refine(c_worst, v_worst, v_f, tau_lo, tau_hi, k_lo, k_hi, mem[DT], xi, mem[U_MIN],
                            mem[U_MAX], u_nom)
    for j in range(work.shape[1]):
        work[1, j] = u_bar
