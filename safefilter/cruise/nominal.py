"""The nominal stage of the tick: the command the filter would send without rows.

The PMP unconstrained arc (``open_loop``: :func:`open_loop`, its exponentials advanced
by a recurrence; ``receding``: re-planned from the measured ``v``), or the first
input of the predictive horizon QP (``predictive``:
:func:`safefilter.cruise.prediction.solver.solve`, its work array at
``mem[MEM_SIZE:]``; the ``receding`` arc when that problem is not solved), or an
external command. docs/design.md, sections 1 and 2.1.
"""

import math

from safefilter._numba import kernel, kernel_inline
from safefilter.cruise.memory import (
    DT,
    H,
    MEM_SIZE,
    MODE_ADAPTIVE,
    NOMINAL_OPEN_LOOP,
    NOMINAL_PREDICTIVE,
    OMEGA,
    PLAN,
    PMP_DECAY,
    PMP_EFAR,
    PMP_EM,
    PMP_ES,
    PMP_GROW,
    PMP_GROW_M1,
    PMP_S,
    PMP_STEPS,
    R,
    T,
    V_REF,
    VERTEX_TAU,
    W0,
)
from safefilter.cruise.pmp import _OMEGA_LINEAR, pmp_a0, pmp_wa_planned, pmp_wa_terms
from safefilter.cruise.prediction import entry as _horizon_entry

# Recurrence steps before an exact evaluation: each step adds ~1 ulp to the two
# exponentials, so the law stays within ~1e-14 relative of the exact one.
PMP_RESYNC = 64


@kernel_inline
def open_loop(mem, s):
    """The open-loop PMP law ``(w, a)`` at ``s`` (:func:`safefilter.cruise.pmp.pmp_wa_planned`).

    Its exponentials cost ~20 ns of a ~45 ns tick (a compiled loop here; ~26 ns with
    the recurrence). When ``s`` is the last
    evaluation's plus ``dt`` (to 4 ulps of ``s``, inside ``[0, T]``) they are advanced
    by multiplications (``e_s *= exp(-omega dt)``, ``exp(-omega (T - s)) *= exp(omega dt)``
    and, where ``exp(-omega (T - s)) > 1/2``, ``em = em*exp(omega dt) + expm1(omega dt)``,
    which keeps ``em``'s accuracy near ``s = T``); otherwise, and every ``PMP_RESYNC``
    steps, evaluated exactly."""
    T_ = mem[T]
    omega = mem[OMEGA]
    w0 = mem[W0]
    last = mem[PMP_S]
    dt = mem[DT]
    step = last + dt
    if (omega >= _OMEGA_LINEAR and abs(s - step) <= 4.0 * _ULP * abs(s) and step <= T_ and last >= 0.0
            and mem[PMP_STEPS] < PMP_RESYNC):
        e_s = mem[PMP_ES] * mem[PMP_DECAY]
        e_far = mem[PMP_EFAR] * mem[PMP_GROW]
        # em from e_far where that does not cancel; the additive recurrence only on
        # the last stretch (e_far > 1/2), where it amplifies errors by at most 2
        if e_far <= 0.5:
            em = e_far - 1.0
        else:
            em = mem[PMP_EM] * mem[PMP_GROW] + mem[PMP_GROW_M1]
        if em > 0.0:  # rounding at s = T
            em = 0.0
            e_far = 1.0
        mem[PMP_S] = step
        mem[PMP_ES] = e_s
        mem[PMP_EM] = em
        mem[PMP_EFAR] = e_far
        mem[PMP_STEPS] += 1.0
        return pmp_wa_terms(w0, omega, mem[PLAN], mem[PLAN + 1], mem[PLAN + 2], mem[PLAN + 3], e_s, em, e_far)
    if omega >= _OMEGA_LINEAR and 0.0 <= s <= T_:
        e_s = math.exp(-omega * s)
        em = math.expm1(-omega * (T_ - s))
        mem[PMP_S] = s
        mem[PMP_ES] = e_s
        mem[PMP_EM] = em
        # the seed of the multiplicative recurrence: exp itself, not 1 + em, which
        # has lost its relative accuracy where it is small (early in the horizon)
        mem[PMP_EFAR] = math.exp(-omega * (T_ - s))
        mem[PMP_STEPS] = 0.0
        return pmp_wa_terms(w0, omega, mem[PLAN], mem[PLAN + 1], mem[PLAN + 2], mem[PLAN + 3], e_s, em, 1.0 + em)
    mem[PMP_S] = math.nan
    return pmp_wa_planned(w0, s, T_, omega, mem[PLAN], mem[PLAN + 1], mem[PLAN + 2], mem[PLAN + 3])


_ULP = 2.220446049250313e-16


@kernel_inline
def clamp(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@kernel_inline
def open_loop_command(mem, s, tau, inv_k):
    """The open-loop PMP law's command ``(v_ref + w + tau*a)/k`` at ``s`` (inlined: the hot path of
    most ticks, measured slower as a call)."""
    w, a = open_loop(mem, s)
    return (mem[V_REF] + w + tau * a) * inv_k


@kernel
def receding_command(mem, s, v, tau, inv_k):
    """The PMP law re-planned from the measured ``v`` at ``s`` (clipped to ``[0, T]``)."""
    T_ = mem[T]
    sc = clamp(s, 0.0, T_)
    a0 = pmp_a0(v - mem[V_REF], T_ - sc, mem[OMEGA], mem[R], mem[H])
    return (v + tau * a0) * inv_k


@kernel_inline
def predictive_command(mem, work, mode, s, p, v, p_f, v_f, a_f, tau, k_model, tau_hi, k_lo, k_hi, lag_rows):
    """The plan's first input on the model (adaptive: the estimate); NaN when the horizon
    problem was not solved (``RELAXED`` or ``INVALID_INPUT``, counted in the work array).
    The horizon QP is called through a pointer (:mod:`safefilter.cruise.prediction.entry`), so
    no tick compiles its code again."""
    # the rows' largest lag (their binding corner while the ego closes in) and, while
    # learning, the width of the gain interval (prediction.horizon: the rows, caution)
    if mode == MODE_ADAPTIVE:
        tau_rows, k_spread = tau_hi, k_hi - k_lo
    else:
        tau_rows, k_spread = mem[VERTEX_TAU], 0.0
        for j in range(1, work.shape[1]):
            tau_rows = max(tau_rows, mem[VERTEX_TAU + j])
    if lag_rows > 0.0:  # the braking row: the plan's rows on its chord lag (docs/design.md 4.7)
        tau_rows = lag_rows
    u_star, _status = _horizon_entry.solve(mem[MEM_SIZE:], tau, k_model, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)
    return u_star


@kernel_inline
def nominal_command(mem, work, mode, nominal, use_ext, u_ext, s, p, v, p_f, v_f, a_f, tau, k_model, inv_k,
                    tau_hi, k_lo, k_hi, lag_rows):
    """``u*`` before the clamp to ``U`` (NaN: none; the caller sends the fallback point).
    ``mode``, ``nominal``, ``use_ext`` are a family's constants: the laws it does not use are
    pruned before they are compiled."""
    if use_ext:
        return u_ext
    if nominal == NOMINAL_OPEN_LOOP:
        return open_loop_command(mem, s, tau, inv_k)
    u_star = math.nan
    if nominal == NOMINAL_PREDICTIVE:
        # the PMP law re-planned from the measured v stands in when the plan is not solved
        u_star = predictive_command(mem, work, mode, s, p, v, p_f, v_f, a_f, tau, k_model, tau_hi, k_lo, k_hi,
                                    lag_rows)
    if math.isnan(u_star):
        u_star = receding_command(mem, s, v, tau, inv_k)
    return u_star
