"""The exact rows' braking invariant (``CruiseParams.invariant = "braking"``), compiled.

One row ``u <= u_bar``: the largest ``u`` such that "``u`` for one hold, then ``u_min`` for good"
keeps ``c <= 0`` for every plant of the box from the worst measured state, against a front that keeps
its speed. :func:`excess` bounds that trajectory's largest ``c``; :func:`bound` bisects for
``u_bar`` on the safe side of its own rounding (:func:`screen` and :func:`refine` split it around the
nominal law); :func:`assumptions_hold` says when the tick must use the lag rows instead.
The construction: docs/cruise.md ("The braking invariant", "Implementation notes"); the math:
docs/design.md, section 4.7.
"""

import math

from safefilter._numba import kernel, kernel_inline

#: Bisection steps: the bound's resolution is ``(u_cap - u_min)*2**-BISECTION_STEPS``
#: (1e-10 m/s for ``U = [0, 0.4]``), about the margin's effect on ``u_bar``.
BISECTION_STEPS = 32
#: Relative size of the margin (:func:`margin`).
MARGIN_RELATIVE = 1e-10

#: What :func:`bound` found (the caller's status of the braking row).
BOUND_OK = 0  #: ``u_bar >= u_min``: the excess at ``u_bar`` was evaluated <= -margin
BOUND_BACKUP = 1  #: not even ``u_min`` shown safe: ``u_bar = u_min - excess(u_min)``
BOUND_NOT_FINITE = 2  #: the excess is not finite: the caller falls back to the lag rows
BOUND_BISECT = 3  #: :func:`screen`: ``u_min`` shown safe, ``u_max`` not: :func:`refine` finds ``u_bar``


@kernel_inline
def overshoot(v, v_f, w):
    """``f(v; w) = (v - v_f) - (v_f - w)*log((v - w)/(v_f - w))`` for ``v > v_f > w``: ``tau*xi*f``
    is the rise of ``c`` while the speed falls from ``v`` towards ``w`` (its peak, where the speed
    passes ``v_f``). Written ``(v_f - w)*(x - log1p(x))``, ``x = (v - v_f)/(v_f - w)``, so that its
    absolute error is a few ulp of ``v - v_f`` (``0 <= x - log1p(x) <= x``)."""
    d = v_f - w
    x = (v - v_f) / d
    return d * (x - math.log1p(x))


@kernel_inline
def assumptions_hold(v_f, a_f, w_b):
    """Section 4.7's assumptions at this tick: the front does not brake (``a_f >= 0``, so
    ``p_f + v_f*t`` is a lower bound of its position for good) and every plant's backup speed
    ``k*u_b <= w_b`` is below ``v_f`` (else ``S`` is empty); all finite."""
    return math.isfinite(v_f) and math.isfinite(a_f) and math.isfinite(w_b) and a_f >= 0.0 and w_b < v_f


@kernel_inline
def margin(c, v, v_f, tau_hi, k_hi, dt, xi, u_min, u_max):
    """The margin below 0 the evaluated excess must reach: ``1e-10`` of the scale of its terms.

    Every term of :func:`excess` is a product or sum of at most ~10 quantities of magnitude
    at most ``scale = 1 + |c| + xi*(tau_hi + dt)*(|v| + |v_f| + k_hi*max(|u_min|, |u_max|))``,
    each computed with a relative error of a few ulp (``exp``, ``expm1``, ``log1p`` within 1 ulp;
    :func:`overshoot` within a few ulp of ``v - v_f``): the rounding error of the excess is below
    ``~100 ulp * scale = 2e-14 * scale``, 5000 times less than the margin. The margin costs
    ``1e-10 * scale`` metres of ``c`` (a fraction of a nanometre at these scales). (``c`` itself,
    rounded from ``p_f - p``, is the measurement's, as for the rows of section 4.)"""
    u_abs = max(abs(u_min), abs(u_max))
    scale = 1.0 + abs(c) + xi * (tau_hi + dt) * (abs(v) + abs(v_f) + k_hi * u_abs)
    return MARGIN_RELATIVE * scale


@kernel_inline
def _corner(u, c, v, v_f, tau, k, e, one_minus_e, dt, xi):
    """One plant's hold from ``(c, v)`` under ``u``: ``(largest c over the hold, c1, v1)``."""
    ku = k * u
    c1 = c + xi * (ku * dt + tau * one_minus_e * (v - ku) - v_f * dt)
    v1 = ku + (v - ku) * e
    worst = c1 if c1 > c else c
    # the speed passes v_f inside the hold (v > v_f > k*u and v1 < v_f): c peaks there
    if v > v_f and v_f > ku and v1 < v_f:
        peak = c + xi * tau * overshoot(v, v_f, ku)
        if peak > worst:
            worst = peak
    return worst, c1, v1


@kernel_inline
def excess(u, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, e_lo, e_hi, m_lo, m_hi, dt, xi, w_b):
    """An upper bound, over every plant of the box, of the largest ``c`` along "``u`` for one
    hold, then ``u_b`` for good" from ``(c, v)``, the front at ``v_f`` for good
    (``e = exp(-dt/tau)``, ``m = 1 - e`` at ``tau_lo``, ``tau_hi``; ``w_b``: the largest
    ``k*u_b`` of the box, ``< v_f``). Non-decreasing in ``u``.

    ``c(t)`` over the hold is bilinear in ``(k, tau*(1 - exp(-t/tau)))`` and ``v1`` in
    ``(k, exp(-dt/tau))``: each is largest at a corner of the box, so the corners' largest
    ``c`` over the hold (ends and in-hold peak) bounds every plant's, and the tail's
    overshoot, growing with ``c1``, ``v1``, ``tau`` and ``k*u_b``, is bounded from the corners'
    largest ``c1`` and ``v1`` with ``tau_hi`` and ``w_b``."""
    worst, c1, v1 = _corner(u, c, v, v_f, tau_lo, k_lo, e_lo, m_lo, dt, xi)
    c1_max, v1_max = c1, v1
    w, c1, v1 = _corner(u, c, v, v_f, tau_lo, k_hi, e_lo, m_lo, dt, xi)
    worst, c1_max, v1_max = max(worst, w), max(c1_max, c1), max(v1_max, v1)
    w, c1, v1 = _corner(u, c, v, v_f, tau_hi, k_lo, e_hi, m_hi, dt, xi)
    worst, c1_max, v1_max = max(worst, w), max(c1_max, c1), max(v1_max, v1)
    w, c1, v1 = _corner(u, c, v, v_f, tau_hi, k_hi, e_hi, m_hi, dt, xi)
    worst, c1_max, v1_max = max(worst, w), max(c1_max, c1), max(v1_max, v1)
    if v1_max > v_f:  # then u_b: c rises while the speed falls to v_f
        tail = c1_max + xi * tau_hi * overshoot(v1_max, v_f, w_b)
        if tail > worst:
            worst = tail
    return worst


@kernel_inline
def _constants(v, c, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max):
    """``(w_b, e_lo, e_hi, m_lo, m_hi, limit)`` of a tick (``limit = -margin``)."""
    w_b = max(k_lo * u_min, k_hi * u_min)
    e_lo = math.exp(-dt / tau_lo)
    e_hi = math.exp(-dt / tau_hi)
    m_lo = -math.expm1(-dt / tau_lo)
    m_hi = -math.expm1(-dt / tau_hi)
    limit = -margin(c, v, v_f, tau_hi, k_hi, dt, xi, u_min, u_max)
    return w_b, e_lo, e_hi, m_lo, m_hi, limit


@kernel
def screen(c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max):
    """The ends of ``U`` (two evaluations): ``(code, u_bar)``. ``BOUND_OK`` with ``u_bar = u_max``
    when ``u_max`` is shown safe; ``BOUND_BACKUP`` with ``u_bar = u_min - max(excess(u_min), 0)``
    when not even ``u_min`` is; ``BOUND_NOT_FINITE``; else ``BOUND_BISECT`` (``u_bar`` is then
    :func:`refine`'s). The caller has checked :func:`assumptions_hold`."""
    w_b, e_lo, e_hi, m_lo, m_hi, limit = _constants(v, c, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max)
    top = excess(u_max, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, e_lo, e_hi, m_lo, m_hi, dt, xi, w_b)
    if not math.isfinite(top):
        return BOUND_NOT_FINITE, u_min
    if top <= limit:
        return BOUND_OK, u_max
    bottom = excess(u_min, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, e_lo, e_hi, m_lo, m_hi, dt, xi, w_b)
    if not math.isfinite(bottom):
        return BOUND_NOT_FINITE, u_min
    if bottom > limit:
        return BOUND_BACKUP, u_min - max(bottom, 0.0)
    return BOUND_BISECT, u_min


@kernel
def refine(c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max, u_cap):
    """After :func:`screen` said ``BOUND_BISECT`` (``u_min`` shown safe, ``u_max`` not): a bound
    ``u_bar >= min(u_cap, the largest safe u)`` at which the excess was evaluated ``<= -margin``:
    ``u_cap`` itself when it is shown safe (the tick passes ``u_nom``: the projection's answer is
    then ``u_nom``, as with the largest bound, in one evaluation), else the bisection on
    ``[u_min, u_cap]``, ``BISECTION_STEPS`` steps keeping ``excess(lo) <= -margin``, ``lo``
    returned. A compiled call of its own (not inlined into the tick: its ~33 evaluations dwarf
    the call)."""
    w_b, e_lo, e_hi, m_lo, m_hi, limit = _constants(v, c, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max)
    if u_cap > u_min and excess(u_cap, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, e_lo, e_hi, m_lo, m_hi, dt, xi,
                                w_b) <= limit:
        return u_cap
    # invariant: excess(lo) <= limit (evaluated; lo = u_min by screen()), excess(hi) > limit
    lo, hi = u_min, u_cap
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if excess(mid, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, e_lo, e_hi, m_lo, m_hi, dt, xi, w_b) <= limit:
            lo = mid
        else:
            hi = mid
    return lo


@kernel
def bound(c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max):
    """The largest ``u_bar`` of the braking row over ``U`` from the worst measured state ``(c, v)``
    and the box: ``(u_bar, code)``, ``code`` one of ``BOUND_OK``, ``BOUND_BACKUP``,
    ``BOUND_NOT_FINITE`` (:func:`screen`, then :func:`refine` on all of ``U``; the tick refines
    only up to ``u_nom``)."""
    code, u_bar = screen(c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max)
    if code == BOUND_BISECT:
        return refine(c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min, u_max, u_max), BOUND_OK
    return u_bar, code


@kernel_inline
def chord_lag(v, v_f, tau_hi, w_b):
    """The plan's rows' lag under the braking invariant: ``tau_hi*f(v; w_b)/(v - v_f)``, the chord
    of the convex overshoot ``f`` from ``v_f`` (where it is 0) to the worst speed now, so that the
    plan's ``H``-type rows (``c + xi*lag*(v - v_f)``) match the braking row at ``v``;
    ``1e-3*tau_hi`` when the ego does not close in (a positive lag for the plan's rows)."""
    if v > v_f:
        lag = tau_hi * overshoot(v, v_f, w_b) / (v - v_f)
        if math.isfinite(lag) and lag > 0.0:
            return lag
    return 1e-3 * tau_hi


@kernel
def braking_excess(u, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, dt, xi, u_min):
    """:func:`excess` as a compiled call (for tests and tools), with ``u_b = u_min``."""
    w_b = max(k_lo * u_min, k_hi * u_min)
    return excess(u, c, v, v_f, tau_lo, tau_hi, k_lo, k_hi, math.exp(-dt / tau_lo), math.exp(-dt / tau_hi),
                  -math.expm1(-dt / tau_lo), -math.expm1(-dt / tau_hi), dt, xi, w_b)


@kernel
def braking_margin(c, v, v_f, tau_hi, k_hi, dt, xi, u_min, u_max):
    """:func:`margin` as a compiled call (for tests)."""
    return margin(c, v, v_f, tau_hi, k_hi, dt, xi, u_min, u_max)
