"""The compiled cruise-control tick: learning, rows, nominal law, projection, in one call.

Per tick, with the measured ``p, v`` and front ``p_f, v_f, a_f``: ``c = delta -
xi*(p_f - p)`` (safe iff ``c <= 0``), the adaptive set cut with the last hold
(:mod:`~safefilter.cruise.learning`), the rows (:mod:`~safefilter.cruise.rows`), the
nominal command clamped to ``U`` (:mod:`~safefilter.cruise.nominal`), then its
projection onto ``{u in U : rows}`` (:func:`safefilter.core.interval.project_interval`;
``paper`` mode: the paper's switching law, :func:`_paper`). Returned:
``(u, u_nom, status, c, c_dot, slack)``, slack the largest row violation; a
non-finite measurement gives ``INVALID_INPUT`` and the point of ``U`` nearest zero,
and leaves the state untouched. The stages are inlined into one compiled tick per
configuration family (:mod:`~safefilter.cruise.family`); the entry points below take
any ``mem`` and call its family's. The math is in docs/design.md, the stages and
families in docs/architecture.md.
"""

import math

from safefilter._numba import kernel_inline
from safefilter.core.interval import project_interval
from safefilter.cruise.estimation.set_membership import prior_box
from safefilter.cruise.learning import (  # noqa: F401 (the tick's public names)
    falsified,
    learn,
    model_box,
    model_estimate,
    record,
    reset_model,
)
from safefilter.cruise.memory import (  # noqa: F401 (the tick's public names)
    BRAKING_BACKUP,
    BRAKING_BOUND,
    BRAKING_LAG_ROWS,
    CONFIG_LAYOUT,
    CONFIG_SIZE,
    ESTIMATOR_CAPACITY,
    ESTIMATOR_SIZE,
    INVARIANT_BRAKING,
    INVARIANT_LAG,
    INVARIANTS,
    MEM_SIZE,
    MODE_ADAPTIVE,
    MODE_HOCBF,
    MODE_PAPER,
    MODE_ROBUST,
    MODES,
    NOMINAL_OPEN_LOOP,
    NOMINAL_PREDICTIVE,
    NOMINAL_RECEDING,
    NOMINALS,
    OFFSETS,
    SAMPLING_CONTINUOUS,
    SAMPLING_EXACT,
    SAMPLINGS,
    STATE_LAYOUT,
    arm,
    family_of,
    make_mem,
    rearm_real,
    rows_of,
)
from safefilter.cruise.nominal import PMP_RESYNC, clamp, nominal_command, open_loop  # noqa: F401
from safefilter.cruise.real_rows import fold_real_row, held_commands, real_row, real_sent
from safefilter.cruise.rows import braking_refine, braking_row, continuous_rows, exact_rows, paper_row, rows_finite
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED

from safefilter.cruise.memory import (
    ARMED,
    BRAKING_FALLBACKS,
    BRAKING_LAST,
    DELTA,
    ESTIMATOR,
    FALLBACK,
    INV_K,
    K,
    K0,
    K1,
    LATCHED,
    MEASUREMENT_AGE,
    P_NOISE,
    PREV_AGE,
    PREV_U,
    PREV_V,
    PREV_VALID,
    REAL_JITTER,
    SAMPLE_REJECTED,
    TAU,
    U_MAX,
    U_MIN,
    V_NOISE,
    VERTEX_K,
    VERTEX_TAU,
    XI,
)


@kernel_inline
def prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext, mode, exact_lag, continuous, braking_invariant,
            nominal, real_rows):
    """Everything before the projection: ``(valid, u_nom, c, c_dot)``, the rows written in
    ``work[0] = g``, ``work[1] = h``. The stages are chosen by the family's compile-time
    constants: ``mode``, ``nominal`` (codes), ``exact_lag`` (the exact rows, also the braking
    invariant's fallback), ``continuous`` (the continuous-time rows), ``braking_invariant``,
    ``real_rows`` (the real robot's row, :mod:`~safefilter.cruise.real_rows`, folded into the others).

    ``valid`` is False for non-finite measurements, or ones so large that ``c``, ``c'``
    or a row overflows, and for an adaptive sample dropped as an outlier
    (``SAMPLE_REJECTED`` set); then the state is not touched. Arms implicitly with the
    measured ``v`` when not armed."""
    mem[SAMPLE_REJECTED] = 0.0
    if not (math.isfinite(s) and math.isfinite(p) and math.isfinite(v) and math.isfinite(p_f)
            and math.isfinite(v_f) and math.isfinite(a_f)):
        return False, 0.0, 0.0, 0.0
    if use_ext and not math.isfinite(u_ext):
        return False, 0.0, 0.0, 0.0
    tau = mem[TAU]
    k_model = mem[K]
    inv_k = mem[INV_K]
    xi = mem[XI]
    c = mem[DELTA] - xi * (p_f - p)
    c_dot = xi * (v - v_f)
    w_v = mem[V_NOISE]
    w_p = mem[P_NOISE]
    tau_lo = tau_hi = k_lo = k_hi = 0.0
    if mode == MODE_ADAPTIVE:
        u_lo = u_hi = mem[PREV_U]
        w_sample = w_v
        if real_rows:  # the commands in force over the last hold, under the delay (design.md 6.1)
            prior_tau_lo, _, prior_k_lo, prior_k_hi = prior_box(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])
            u_lo, u_hi, timing = held_commands(mem, mem[PREV_AGE], mem[MEASUREMENT_AGE], prior_tau_lo, prior_k_lo,
                                               prior_k_hi, mem[PREV_V], v, w_v, mem[PREV_VALID] != 0.0)
            w_sample = w_v + timing
            mem[PREV_AGE] = mem[MEASUREMENT_AGE]
        valid, tau, k_model, tau_lo, tau_hi, k_lo, k_hi = learn(mem, v, w_sample, u_lo, u_hi)
        if not valid:
            return False, 0.0, 0.0, 0.0
        inv_k = 1.0 / k_model
    learned_tau_lo, learned_tau_hi, learned_k_lo, learned_k_hi = tau_lo, tau_hi, k_lo, k_hi
    # one expression for all modes, so a degenerate box reproduces hocbf bit for bit
    base = xi * a_f - mem[K1] * c_dot - mem[K0] * c
    braking = BRAKING_LAG_ROWS  # the row used: a BRAKING_* code
    refine = False  # the braking row's bound is refined up to u_nom once it is known
    c_worst = v_worst = 0.0
    lag_rows = 0.0  # the braking row's chord lag for the plan's rows (> 0 when that row is used)
    if mode == MODE_PAPER:
        paper_row(mem, work, v_f, a_f, xi)
    if braking_invariant:
        braking, refine, c_worst, v_worst, lag_rows, tau_lo, tau_hi, k_lo, k_hi = braking_row(
            mem, work, mode, c, v, v_f, a_f, xi, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi)
    if exact_lag:
        if braking == BRAKING_LAG_ROWS:
            base = exact_rows(mem, work, mode, c, v, v_f, a_f, xi, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi)
    if continuous:
        continuous_rows(mem, work, mode, base, v, xi, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi)
    if not rows_finite(mem, work, base, v, c):
        return False, 0.0, 0.0, 0.0
    if real_rows:
        # -- the real robot's row (docs/design.md section 10): its bound is folded in at the end --
        # on a box the plant is in at every tick (Theorem 5): robust's, or adaptive's learned one,
        # whose slabs take the commands in force (Theorem 3'); its prior when the ticks jitter, since
        # the slabs assume holds of dt
        if mode == MODE_ADAPTIVE and mem[REAL_JITTER] == 0.0:
            box_tau_lo, box_tau_hi = learned_tau_lo, learned_tau_hi
            box_k_lo, box_k_hi = learned_k_lo, learned_k_hi
        elif mode == MODE_ADAPTIVE:
            box_tau_lo, box_tau_hi, box_k_lo, box_k_hi = prior_box(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])
        else:
            box_tau_lo, box_tau_hi = mem[VERTEX_TAU], mem[VERTEX_TAU + 3]
            box_k_lo, box_k_hi = mem[VERTEX_K], mem[VERTEX_K + 3]
        if not real_row(mem, p, v, p_f, v_f, w_v, w_p, box_tau_lo, box_tau_hi, box_k_lo, box_k_hi):
            return False, 0.0, 0.0, 0.0
    if braking_invariant:
        mem[BRAKING_LAST] = braking
        if braking == BRAKING_LAG_ROWS:
            mem[BRAKING_FALLBACKS] += 1.0
    if mem[ARMED] == 0.0:
        arm(mem, v)
    p_nom = p
    if real_rows:
        # the plan starts from the ego now, not at the odometry's stamp: carried at its speed
        p_nom = p + v * mem[MEASUREMENT_AGE]
    u_star = nominal_command(mem, work, mode, nominal, use_ext, u_ext, s, p_nom, v, p_f, v_f, a_f, tau, k_model,
                             inv_k, tau_hi, k_lo, k_hi, lag_rows)
    # NaN would pass the clamp; +-inf clamps to an end of U
    if math.isnan(u_star):
        u_star = mem[FALLBACK]
    u_nom = clamp(u_star, mem[U_MIN], mem[U_MAX])
    if braking_invariant:
        if refine:
            braking_refine(mem, work, c_worst, v_worst, v_f, xi, tau_lo, tau_hi, k_lo, k_hi, u_nom)
    if real_rows:
        fold_real_row(mem, work)
    return True, u_nom, c, c_dot


@kernel_inline
def _finish(mem, work, u, status, u_nom, c, c_dot):
    """Result tuple; a non-finite ``u`` (overflowing inputs) becomes the fallback."""
    if status == INVALID_INPUT or not math.isfinite(u):
        fb = mem[FALLBACK]
        return fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0
    worst = 0.0
    for j in range(work.shape[1]):
        if work[2, j] > worst:
            worst = work[2, j]
    if not math.isfinite(worst):  # g*u - h overflowed: h was within an ulp of -DBL_MAX
        fb = mem[FALLBACK]
        return fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0
    return u, u_nom, status, c, c_dot, worst


@kernel_inline
def _paper(mem, work, u_nom, c, v_f, a_f):
    """The paper's switching law: ``u_nom`` until the first ``c >= 0`` (latched until the next
    arming), then the constrained arc ``(v_f + tau*a_f)/k`` clamped to ``U`` (``RELAXED``, its
    row's violation as slack, when ``U`` forces ``u`` above the arc)."""
    if c >= 0.0:
        mem[LATCHED] = 1.0
    slack = work[2]
    slack[0] = 0.0
    if mem[LATCHED] == 0.0:
        return u_nom, OPTIMAL
    arc = (v_f + mem[TAU] * a_f) * mem[INV_K]
    u = clamp(arc, mem[U_MIN], mem[U_MAX])
    status = OPTIMAL
    if u > arc:
        excess = work[0, 0] * u - work[1, 0]
        slack[0] = excess if excess > 0.0 else 0.0
        status = RELAXED
    return u, status


@kernel_inline
def tick_core(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext, mode, exact_lag, continuous, braking_invariant,
              nominal, real_rows):
    """One tick of a family; see the module docstring. Returns ``(u, u_nom, status, c, c_dot, slack)``."""
    valid, u_nom, c, c_dot = prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext, mode, exact_lag, continuous,
                                     braking_invariant, nominal, real_rows)
    if not valid:
        mem[PREV_VALID] = 0.0  # no sample for the estimator across an invalid tick
        fb = mem[FALLBACK]
        if real_rows:
            real_sent(mem, fb, False)
        return fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0
    if mode == MODE_PAPER:
        u, status = _paper(mem, work, u_nom, c, v_f, a_f)
    else:
        u, status = project_interval(u_nom, mem[U_MIN], mem[U_MAX], work[0], work[1], work[2])
    result = _finish(mem, work, u, status, u_nom, c, c_dot)
    if result[2] != INVALID_INPUT:
        record(mem, result[0])
    if real_rows:
        real_sent(mem, result[0], result[2] != INVALID_INPUT)
    return result


def _family(mem):
    from safefilter.cruise import family

    return family.of_mem(mem)


def tick(mem, work, s, p, v, p_f, v_f, a_f):
    """One tick with the law of ``mem``'s nominal: ``(u, u_nom, status, c, c_dot, slack)`` (its family's compiled tick)."""
    return _family(mem).tick(mem, work, s, p, v, p_f, v_f, a_f)


def tick_command(mem, work, u_cmd, p, v, p_f, v_f, a_f):
    """One tick filtering an external command ``u_cmd`` (clamped to ``U`` as ``u_nom``; in ``paper``
    mode it replaces the unconstrained arc before the latch)."""
    return _family(mem).ready_command().tick_command(mem, work, u_cmd, p, v, p_f, v_f, a_f)


def run_ticks(mem, work, s, p, v, p_f, v_f, a_f, out_u, out_status):
    """Run ``len(s)`` ticks over measurement arrays inside compiled code (the family's loop).

    Writes ``out_u[i]`` and ``out_status[i]`` (int64); returns the largest slack.
    The state in ``mem`` evolves exactly as under repeated :func:`tick` calls."""
    return _family(mem).run_ticks(mem, work, s, p, v, p_f, v_f, a_f, out_u, out_status)


def prepare_rows(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
    """:func:`prepare` of ``mem``'s family from Python (the OSQP backend): ``(valid, u_nom, c, c_dot)``."""
    return _family(mem).prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext)


globals().update(OFFSETS)  # every offset of the layout by name (tick.ARMED, tick.PMP_S, ...)
