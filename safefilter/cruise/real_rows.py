"""The real robot's row (``CruiseParams.front_decel_max > 0``), compiled: one bound ``u <= h``.

``h`` is the largest command such that "the commands already sent, in force as they will be,
``u`` for one hold, then ``u_min = 0`` for good" keeps the ego ``delta/xi`` behind every front that
brakes at most ``front_decel_max`` (to a stop), for every plant of the box the plant is assumed
in (``robust``'s, ``adaptive``'s prior) at ``(tau_hi, k_hi)``, every second pole up to
``tau2_max``, every command's own delay in ``input_delay_lo..input_delay_hi`` and every tick
within ``tick_jitter_max`` of its grid time, from the odometry measured ``age`` seconds before
the tick (worst within the noise bounds). The ego's
position is bounded by its *rest point* ``P = p + tau2*v + tau*w`` (``P' = k*u``), which is
piecewise linear in time; the worst front is concave; so the largest gap violation over all times
and delays is at finitely many points (the interval's ends for each switch): no time grid, no
delay grid, no margin between grid points. The proofs: docs/design.md, section 10.

The commands sent are a ring in ``mem`` (``REAL_U``, pushed by :func:`real_sent` after every
tick, the fallback included), with a bound on the second pole's unmeasured ``w`` at each tick
(``REAL_W``). The stage folds its bound into every row of the mode (``h_j <- min(h_j,
g_j*h)``): one more upper bound.
"""

import math

from safefilter._numba import kernel, kernel_inline
from safefilter.cruise.memory import (
    AGE_SKIPS,
    DELTA,
    DT,
    FILTERED_HI,
    FILTERED_LO,
    MEASUREMENT_AGE,
    REAL_AGE_MAX,
    REAL_BOUND,
    REAL_DECEL,
    REAL_DELAY_HI,
    REAL_DELAY_LO,
    REAL_HEAD,
    REAL_HELD,
    REAL_JITTER,
    REAL_LAST,
    REAL_PRIOR,
    REAL_START_OK,
    REAL_TAU2,
    REAL_U,
    REAL_W,
    REAL_W_NOW,
    U_MAX,
    U_MIN,
    XI,
)
from safefilter.cruise.params import COMMAND_HISTORY

#: ``REAL_LAST`` codes (``CruiseFilter.real_row``).
REAL_OFF = -1  #: no tick yet (or the rows are off)
REAL_OK = 0  #: the bound, the start of the trajectory shown safe (now or at an earlier tick)
REAL_START = 1  #: not even the start of the trajectory (fixed by the commands sent) shown safe: RELAXED, u_min
REAL_NO_STOP = 2  #: ``u_min > 0``: the backup never stops, no command is safe behind a front that may stop
REAL_STALE = 3  #: the odometry's age is negative (a stamp in the future), above odom_latency_max or NaN

#: The margin of the bound [m], relative to the scale of its terms (:func:`real_row`).
MARGIN_RELATIVE = 1e-12
#: A new command in force for less than this share of ``dt`` (``d0 - d1 = dt``) adds no row: its
#: condition is the start's at ``t + d0``.
SPAN_MIN = 1e-9
#: Ages up to ``odom_latency_max + AGE_TOLERANCE`` are accepted (a stamp rounded to the ns).
AGE_TOLERANCE = 1e-9
#: The adaptive mode learns from two ticks' odometry only when their ages differ by at most this
#: [s]: the stamps are then ``dt`` apart but for that skew, which the slab is widened by (the
#: skew times the plant's ``|v'|`` bound on the prior box: 0.016 m/s per ms on the LIMO's), so a
#: timer's jitter of the stamps still teaches the set; a larger difference (odometry at a rate of
#: its own) would widen the slab past use: no sample, counted in ``AGE_SKIPS``.
TIMING_TOLERANCE = 2e-3


@kernel_inline
def front_travel(s, v_f, decel):
    """The worst front's travel in ``s >= 0`` seconds (Lemma A): braking at ``decel`` from ``v_f``
    to a stop and staying there; concave and non-decreasing in ``s``."""
    if v_f <= 0.0:
        return 0.0
    t_stop = v_f / decel
    if s < t_stop:
        return s * (v_f - 0.5 * decel * s)
    return 0.5 * v_f * t_stop


@kernel_inline
def _back(mem, base, j, unknown):
    """Slot ``base`` of the ring ``j >= 1`` ticks back (``j = 1``: the last tick); NaN reads ``unknown``."""
    n = COMMAND_HISTORY
    x = mem[base + (int(mem[REAL_HEAD]) - j + 1 + n) % n]
    return unknown if math.isnan(x) else x


@kernel_inline
def _largest_sent(mem, ticks, u_prior):
    """The largest command sent over the last ``ticks`` ticks (``u_prior`` before arming)."""
    top = 0.0
    for j in range(1, min(ticks, COMMAND_HISTORY - 1) + 1):
        u = _back(mem, REAL_U, j, u_prior)
        if u > top:
            top = u
    return top


@kernel_inline
def _lead(mem, age, dt, d_lo, d_hi, u_prior):
    """``L``: the in-flight commands' worst lead, ``sum_j (u_j - u_{j+1})*max(0, age - j*dt + d_j)``
    over the switches that may come after the stamp (``u_j`` sent ``j`` ticks ago, ``d_j`` its own
    delay: ``d_lo`` for a rise, ``d_hi`` for a fall). The commands in force from the stamp to a time
    ``s`` after the last switch integrate to at most ``u_1*(s - stamp) - L`` (docs/design.md 10.3)."""
    total = 0.0
    j = 1
    while j * dt < d_hi + age and j < COMMAND_HISTORY - 1:
        rise = _back(mem, REAL_U, j, u_prior) - _back(mem, REAL_U, j + 1, u_prior)
        late = age - j * dt + (d_lo if rise > 0.0 else d_hi)
        if late > 0.0:
            total += rise * late
        j += 1
    return total


@kernel_inline
def _w_bound(mem, age, dt, d_hi, jitter, tau_lo, tau_hi, k_hi, u_prior):
    """A bound on the unmeasured ``w`` of every plant with a second pole, at the odometry's stamp.

    ``w`` is a low-pass of ``k*u`` (``w' = (k*u - w)/tau``), so over a hold it is a convex
    combination of its start and of ``k*u`` of the commands in force then, with the start's weight
    ``exp(-dt/tau)`` in ``[e_lo, e_hi]``: the bound at this tick follows from the last tick's
    (``REAL_W_NOW``, pushed with the command); between two ticks ``w`` stays below the larger of
    the older bound and ``k_hi`` times the commands possibly in force since. Ticks are
    ``dt +- jitter`` apart: a decay over the shortest spacing, a rise over the longest."""
    w_unknown = k_hi * u_prior  # before arming: commands <= u_prior (docs/design.md 10.3)
    spread = int(math.ceil((d_hi + jitter) / dt))
    y = k_hi * _largest_sent(mem, spread + 1, u_prior)
    w_prev = _back(mem, REAL_W, 1, w_unknown)
    e = math.exp(-(dt - jitter) / tau_hi) if w_prev >= y else math.exp(-(dt + jitter) / tau_lo)
    w_now = y + e * (w_prev - y)
    mem[REAL_W_NOW] = w_now
    if age <= 0.0:
        return w_now
    m = int(math.ceil((age + jitter) / dt))
    w_old = _back(mem, REAL_W, m, w_unknown)
    y_since = k_hi * _largest_sent(mem, m + spread + 1, u_prior)
    return max(w_old, y_since)


@kernel_inline
def _age_valid(mem, age):
    """The odometry's age is within ``[0, odom_latency_max]`` (a stamp rounded to the ns); NaN is not."""
    return age >= 0.0 and age <= mem[REAL_AGE_MAX] + AGE_TOLERANCE


@kernel_inline
def _prior_command(mem, v, w_v, k_lo):
    """A4's bound on the commands in force before arming: ``REAL_PRIOR`` once the first row set it,
    else ``max(u_max, (v + w_v)/k_lo)`` (commands in ``U``, or the robot cruising at its measured speed)."""
    u_prior = mem[REAL_PRIOR]
    if math.isnan(u_prior):
        u_prior = max(mem[U_MAX], (v + w_v) / k_lo)
    return u_prior


@kernel_inline
def _commands_over(mem, early, late, u_prior):
    """``(u_lo, u_hi)``: the least and largest command possibly in force between the stamps of
    ages ``late`` (the earlier stamp, one tick back) and ``early`` (this tick's), for every delay of
    ``input_delay_lo..input_delay_hi`` widened by the jitter.

    Time 0 is this tick and the hold is ``[-dt - late, -early]``: the command sent ``j`` ticks ago is
    in force from ``-j*dt + d_j`` until the next one's switch at ``-(j - 1)*dt + d_(j-1)``, so it may
    act on the hold iff ``j*dt > d_lo + early`` and ``(j - 2)*dt < d_hi + late``."""
    dt = mem[DT]
    jitter = mem[REAL_JITTER]
    d_lo = mem[REAL_DELAY_LO] - jitter
    d_hi = mem[REAL_DELAY_HI] + jitter
    u_lo = math.inf
    u_hi = -math.inf
    j = 1
    while (j - 2) * dt < d_hi + late and j < COMMAND_HISTORY - 1:
        if j * dt > d_lo + early:
            u = _back(mem, REAL_U, j, math.nan)
            if math.isnan(u):  # before arming: some command in [0, u_prior] (A4)
                u_lo = min(u_lo, 0.0)
                u_hi = max(u_hi, u_prior)
            else:
                u_lo = min(u_lo, u)
                u_hi = max(u_hi, u)
        j += 1
    return u_lo, u_hi


@kernel_inline
def held_commands(mem, age_prev, age_now, tau_lo, k_lo, k_hi, v_prev, v, w_v, sample):
    """``(u_lo, u_hi, timing)`` for the adaptive mode's sample over the hold from the last tick's
    odometry stamp to this tick's (``sample``: the last tick gave one's start): the least and
    largest command possibly in force over it (:func:`_commands_over`), and a speed bound [m/s]
    for the stamps' spacing being off ``dt`` by up to ``TIMING_TOLERANCE`` (the plant's
    ``|v'| <= max(k*u, v)/tau`` over that time). NaN: no sample (the ages differ by more, so the
    hold is not ``dt`` long; or nothing bounds the commands).

    With a second pole (``tau2_max > 0``) the speed is the first-order plant's response to the
    *filtered* command ``u~`` (``u~' = (u - u~)/tau2``), which over the hold lies between its value at
    the hold's start and the commands in force: the bound on ``u~`` kept in ``FILTERED_LO/HI`` is
    taken in, then carried to this stamp (docs/design.md 6.1). Called once per tick, before the set
    is cut."""
    u_prior = _prior_command(mem, v, w_v, k_lo)  # the first tick: the row stores it after this
    late = age_now if age_now > age_prev else age_prev
    early = age_now if age_now < age_prev else age_prev
    c_lo, c_hi = _commands_over(mem, early, late, u_prior)
    u_lo, u_hi = c_lo, c_hi
    tau2 = mem[REAL_TAU2]
    if tau2 > 0.0:
        f_lo, f_hi = mem[FILTERED_LO], mem[FILTERED_HI]
        if sample and math.isfinite(f_lo) and math.isfinite(f_hi) and c_lo <= c_hi:
            u_lo = min(u_lo, f_lo)
            u_hi = max(u_hi, f_hi)
            # carried over the shortest spacing the stamps can have: the slowest decay
            spacing = mem[DT] - mem[REAL_JITTER] - (age_now - age_prev)
            e = math.exp(-max(spacing, 0.0) / tau2)
            mem[FILTERED_LO] = min(c_lo, c_lo + e * (f_lo - c_lo))
            mem[FILTERED_HI] = max(c_hi, c_hi + e * (f_hi - c_hi))
        else:
            # u~ = (v + tau*v')/k with tau*|v'| <= k*u_prior (|w'| <= k*u_prior/tau): from the speed alone
            u_lo = u_hi = math.nan
            mem[FILTERED_LO] = max(v - w_v, 0.0) / k_hi - u_prior
            mem[FILTERED_HI] = (v + w_v) / k_lo + u_prior
    skew = abs(age_now - age_prev)
    if sample and not (skew <= TIMING_TOLERANCE) and _age_valid(mem, age_now):
        mem[AGE_SKIPS] += 1.0  # (a stale age is counted as such: the row's fallback)
    if not (skew <= TIMING_TOLERANCE) or not (u_lo <= u_hi) or not sample:
        return math.nan, math.nan, math.nan
    timing = 0.0
    if skew > 0.0:
        timing = skew * max(k_hi * u_hi, max(v_prev, v) + w_v) / tau_lo
    return u_lo, u_hi, timing


@kernel_inline
def real_row(mem, p, v, p_f, v_f, w_v, w_p, tau_lo, tau_hi, k_lo, k_hi):
    """This tick's bound ``h`` (``REAL_BOUND``), its code (``REAL_LAST``) and whether the start of
    the trajectory is shown safe (``REAL_START_OK``). Returns False when the tick is invalid input
    (the odometry's age out of bounds, a box or a bound that is not finite)."""
    age = mem[MEASUREMENT_AGE]
    if not _age_valid(mem, age):
        mem[REAL_LAST] = REAL_STALE
        return False
    if not (tau_lo > 0.0 and tau_hi >= tau_lo and k_lo > 0.0 and k_hi >= k_lo and math.isfinite(tau_hi)
            and math.isfinite(k_hi)):
        return False
    dt = mem[DT]
    u_min = mem[U_MIN]
    u_prior = _prior_command(mem, v, w_v, k_lo)
    mem[REAL_PRIOR] = u_prior
    d_lo = mem[REAL_DELAY_LO]
    d_hi = mem[REAL_DELAY_HI]
    jitter = mem[REAL_JITTER]  # 2*tick_jitter_max: another tick's send time is off its grid time by at most this
    tau2 = mem[REAL_TAU2]
    decel = mem[REAL_DECEL]
    v_f_pos = v_f if v_f > 0.0 else 0.0  # A2: v_f >= 0
    # the worst rest point at the stamp (Lemma B): P = p + tau2*v + tau*w, largest at tau_hi, tau2_max
    v_hi = max(v + w_v, 0.0)
    w_s = v_hi  # tau2 = 0: w = v
    if tau2 > 0.0:
        w_s = max(w_s, _w_bound(mem, age, dt, d_hi, jitter, tau_lo, tau_hi, k_hi, u_prior))
    gap = p_f - p - w_p
    rest = tau2 * v_hi + tau_hi * w_s - gap + mem[DELTA] / mem[XI]  # P - p_f + delta/xi, before the commands
    margin = MARGIN_RELATIVE * (1.0 + abs(gap) + abs(rest) + k_hi * u_prior * (d_hi + jitter + age + dt))
    held = mem[REAL_HELD] != 0.0
    bound = math.inf
    start_short = 0.0  # by how much the start (u-independent) misses, when not shown safe before
    # each command has its own delay in [d_lo, d_hi] (in order); the new command switches in at
    # t + d0, the stop after it at t + dt + d1: the worst of both at the interval's ends (section
    # 10.3), the in-flight switches at their own worst (_lead). The other ticks' send times are off
    # their grid times, seen from this tick, by up to +-jitter: their delays widen by that
    u_last = _back(mem, REAL_U, 1, u_prior)
    lead = _lead(mem, age, dt, d_lo - jitter, d_hi + jitter, u_prior)
    for a in range(2):
        d0 = d_lo if a == 0 else d_hi
        sent = k_hi * (u_last * (d0 + age) - lead)  # P's rise from the stamp to t + d0
        if not held:
            short = rest + sent + margin - front_travel(d0, v_f_pos, decel)
            if short > start_short:
                start_short = short
        for b in range(2):
            d1 = d_lo - jitter if b == 0 else d_hi + jitter
            span = dt + d1 - d0  # how long the new command is in force
            if span <= SPAN_MIN * dt:
                continue  # never in force: the start at t + d0 above
            room = front_travel(dt + d1, v_f_pos, decel) - rest - sent - margin
            h_d = room / (k_hi * span)
            if h_d < bound:
                bound = h_d
    code = REAL_OK
    if u_min > 0.0:
        bound = min(bound, 0.0)  # the backup never stops (Lemma C): slack >= u_min
        code = REAL_NO_STOP
    elif start_short > 0.0:
        bound = min(bound, u_min - start_short / (k_hi * dt))
        code = REAL_START
    if not math.isfinite(bound):
        return False
    mem[REAL_BOUND] = bound
    mem[REAL_START_OK] = 1.0 if (held or start_short <= 0.0) else 0.0
    mem[REAL_LAST] = code
    return True


@kernel_inline
def fold_real_row(mem, work):
    """``h_j <- min(h_j, g_j*h)`` in every row of the mode (``g_j > 0``)."""
    bound = mem[REAL_BOUND]
    for j in range(work.shape[1]):
        limit = work[0, j] * bound
        if limit < work[1, j]:
            work[1, j] = limit


@kernel_inline
def real_sent(mem, u, valid):
    """After every tick: push the command sent (the fallback of an invalid tick too) with this
    tick's bound on ``w``; a valid tick whose command met the bound from a start shown safe
    makes the trajectory from then on one the rows have shown safe (``REAL_HELD``)."""
    if valid and mem[REAL_START_OK] != 0.0 and u <= mem[REAL_BOUND]:
        mem[REAL_HELD] = 1.0
    head = (int(mem[REAL_HEAD]) + 1) % COMMAND_HISTORY
    mem[REAL_U + head] = u
    mem[REAL_W + head] = mem[REAL_W_NOW] if valid else math.nan
    mem[REAL_W_NOW] = math.nan
    mem[REAL_HEAD] = head


@kernel
def sent(mem, u, valid):
    """:func:`real_sent` from Python (the OSQP backend)."""
    real_sent(mem, u, valid)
