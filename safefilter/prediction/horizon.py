"""Compiled kernels of the predictive nominal law: the horizon QP, built and solved in one array.

Each tick, from the measured ego ``(p, v)`` and front car ``(p_f, v_f, a_f)``
at tick index ``t = round(s/dt)`` since arming, on the controller's model
``(tau, k)``::

    minimise    sum_j  int_{block j} q*(v - v_ref)^2 + r*a^2 dt  +  P(H_rem) * (v_end - v_ref)^2
                + caution * (k_spread^2/12) * d^2/dk^2 [cost of block 0] / 2     (adaptive, learning)
    over        u_0 .. u_{n-1}            (u_j held over block j, exact ZOH)
    subject to  u_min <= u_j <= u_max
                one of (horizon_rows), at the end e_j of every block j:
                "gap":  c_j = delta - xi*(p_f(t_j) - p_j) <= 0,  and  H_end <= 0   (terminal condition)
                "lead": H_j = c_j + xi*tau_r*(v_j - v_f(t_j)) <= 0
                "rate": Hn_{j+1} <= kappa_j * Hn_j,   Hn = H + xi*(w_p + tau_r*w_v),
                        kappa_j = rho/(L_j*(1 - rho) + rho),  rho = 1 - gamma = exp(-alpha1*dt)

``a = (k*u - v)/tau`` is the model's acceleration; the stage cost of a block
is integrated exactly (the in-hold trajectory is one exponential,
:func:`safefilter.plant.step_cost_matrix` over the block's length). The
front car is extrapolated from its measured speed and acceleration
(``p_f + v_f*t + a_f*t^2/2``; a braking car stops at ``v_f/|a_f|`` and
stands). The terminal condition says the ego can still match the front
car's speed from the end of the horizon without crossing the line: holding
``u = v_f/k`` from ``(c_end, v_end)`` gives ``c -> c_end + xi*tau*(v_end - v_f)``
monotonically. ``P(H)`` is the value function of the PMP law
(:mod:`safefilter.pmp`) over the rest of the paper's horizon, ``H_rem = T - t_end``:
``P(H) = r*omega*(h + r*omega*tanh(omega*H))/(r*omega + h*tanh(omega*H))``,
the solution of the Riccati equation ``P' = q - P^2/r``, ``P(0) = h``.

The ``rate`` rows are what the exact sampled-data rows (docs/design.md,
section 4) will demand of the plan: they let ``Hn`` of the plant approach
0 by at most the factor ``rho`` per tick, on the noise-tightened state. Over
a block of ``L`` ticks with ``u`` constant (and a constant front) ``H`` is
linear in time, so the tick-by-tick condition is tightest at the block's
last tick, which is the row above: a plan that meets it is not braked by
the rows of its own model. ``tau_r`` (``tau_rows`` of :func:`build`) is
the rows' largest lag (the adaptive set's ``tau_hi``: the binding corner
while the ego closes in), the model's ``tau`` by default. ``caution``
(``CruiseParams.horizon_caution``) averages the first hold's cost over a
gain uniform on ``k +- k_spread/2`` (``E[k^2] = k^2 + k_spread^2/12``: a
larger weight on ``u_0^2``), the classic cautious controller while the set
is wide; later holds are planned on ``k`` (the set will have shrunk).

Move blocking, aligned in time (:func:`_blocks`): uniform (``graded = 0``),
the block ends are the multiples of ``block`` ticks since arming, so the
first block shrinks by one tick per tick and the others keep their place
until a new block is appended; graded (``graded = g``), ``g`` blocks on each
level of 1, 2, 4, .. ticks, then blocks of ``block = 2^L`` ticks, each end a
multiple of its block length, so ends only appear (between old ones, or at
the far end) and never move. The horizon ends at the paper's ``T`` (fewer
blocks near the end); past ``T`` it slides on with ``P = h``.

Recursive feasibility (exact model, no noise, a constant front car, ``gap``
rows with uniform blocks or ``lead``/``rate`` rows with any schedule): the
previous plan's tail, with ``u = v_f/k`` on appended blocks, is feasible for
the next tick's problem (docs/design.md, section 2.1, the math of this
module, with the proof and what the layer does not give).

The QP ``min 1/2 u'Hu + f'u, rows`` is dense (``n <= 16``, ``m = 3n + 1 <= 49``
with the ``gap`` rows, ``3n`` otherwise: the rows above and ``U`` as ``2n``
rows) and goes to the projection
core through the change of variables ``w = L'u``, ``H = L L'``: it becomes
``min 1/2 ||w - w_nom||^2`` with ``w_nom = -L^{-1} f`` and rows
``(L^{-1} g_i)' w <= h_i`` (:func:`safefilter.core.kernels.project_into`).

Everything lives in one float64 array ``pw`` (:func:`make_work`): the
configuration in its first slots, then the problem, then the core's work
arrays, so a tick allocates nothing.
"""

import math

import numpy as np

from safefilter.core._jit import kernel
from safefilter.core.kernels import (
    FWORK_SIZE,
    INVALID_INPUT,
    IWORK_SIZE,
    OPTIMAL,
    RELAXED,
    project_into,
)

#: Largest number of decision variables (the projection core's ``N_MAX``).
INPUTS_MAX = 16
#: Largest block length [ticks].
BLOCK_MAX = 64
ROWS_MAX = 3 * INPUTS_MAX + 1

# configuration
_N = 0  # decision variables
_BLOCK = 1  # ticks per block
_DT = 2
_TICKS = 3  # round(T/dt): the paper's horizon in ticks
_V_REF = 4
_Q = 5
_R = 6
_HW = 7  # the terminal weight h of the paper's cost
_DELTA = 8
_XI = 9
_U_MIN = 10
_U_MAX = 11
_OMEGA = 12
# outputs of the last plan
N_USED = 13  # decision variables of the last problem
STATUS = 14  # core status of the last problem (OPTIMAL, RELAXED, INVALID_INPUT)
RELAXED_COUNT = 15  # horizon problems that fell back to the PMP law since make_work / reset_count
ROWS_USED = 16
_TICK_NOW = 17  # tick index of the last problem
WARM_HITS = 18  # problems solved from the previous tick's active set (no call to the core)
_N_ACTIVE = 19  # rows of the remembered active set (-1: none)
_WARM = 20  # 1.0: try the previous active set first
_GRADED = 21  # blocks per finer level of the graded schedule (0: uniform blocks of _BLOCK)
_LEVELS = 22  # finer levels of the graded schedule: block sizes 1, 2, .., 2^(L-1), then _BLOCK = 2^L
_ROWS = 23  # ROWS_GAP, ROWS_LEAD or ROWS_RATE: the plan's constraint at block ends
_RHO = 24  # rate rows: 1 - gamma of the exact rows, gamma = 1 - exp(-alpha1*dt)
_NOISE_P = 25  # rate rows: xi*p_noise_bound
_NOISE_V = 26  # rate rows: xi*v_noise_bound
_CAUTION = 27  # weight of the first hold's expected cost over the gain interval (0: certainty equivalence)
_HEADER = 32

#: The plan's constraint at block ends (``CruiseParams.horizon_rows``): ``c <= 0`` and the terminal
#: condition; ``H <= 0``; the exact rows' rate ``H+ <= (1 - gamma)*H`` on the noise-tightened ``H``.
ROWS_GAP = 0
ROWS_LEAD = 1
ROWS_RATE = 2
ROWS_CODES = {"gap": ROWS_GAP, "lead": ROWS_LEAD, "rate": ROWS_RATE}

# problem arrays (fixed maximal sizes, views of the used part)
_OFF_LEN = _HEADER  # block lengths [ticks]
_OFF_COEF = _OFF_LEN + INPUTS_MAX  # per block: e, k(1-e), tau(1-e), k tau (x - (1-e)), M00 M01 M02 M11 M12 M22
_NCOEF = 10
_OFF_CV = _OFF_COEF + INPUTS_MAX * _NCOEF  # v at block starts: constant parts (n + 1)
_OFF_CP = _OFF_CV + INPUTS_MAX + 1
_OFF_SV = _OFF_CP + INPUTS_MAX + 1  # sensitivities dv_j/du, dp_j/du ((n + 1) x n)
_OFF_SP = _OFF_SV + (INPUTS_MAX + 1) * INPUTS_MAX
_OFF_PF = _OFF_SP + (INPUTS_MAX + 1) * INPUTS_MAX  # front gap displacement at block ends (relative)
_OFF_VF = _OFF_PF + INPUTS_MAX + 1
_OFF_H = _OFF_VF + INPUTS_MAX + 1  # Hessian, then its Cholesky factor and inverse factor (n x n)
_OFF_L = _OFF_H + INPUTS_MAX * INPUTS_MAX
_OFF_LINV = _OFF_L + INPUTS_MAX * INPUTS_MAX
_OFF_F = _OFF_LINV + INPUTS_MAX * INPUTS_MAX
_OFF_G = _OFF_F + INPUTS_MAX  # rows in u (m x n), then in w
_OFF_GW = _OFF_G + ROWS_MAX * INPUTS_MAX
_OFF_HV = _OFF_GW + ROWS_MAX * INPUTS_MAX
_OFF_WNOM = _OFF_HV + ROWS_MAX
_OFF_W = _OFF_WNOM + INPUTS_MAX
_OFF_U = _OFF_W + INPUTS_MAX  # the plan
_OFF_LB = _OFF_U + INPUTS_MAX
_OFF_UB = _OFF_LB + INPUTS_MAX
_OFF_SLACK = _OFF_UB + INPUTS_MAX
_OFF_DUAL = _OFF_SLACK + ROWS_MAX
_OFF_ACT_TYPE = _OFF_DUAL + ROWS_MAX + INPUTS_MAX  # remembered active rows: kind (0 block end, 1 terminal,
_OFF_ACT_END = _OFF_ACT_TYPE + ROWS_MAX  # 2 upper, 3 lower bound) and the absolute end tick of its block
_OFF_ACT_ROW = _OFF_ACT_END + ROWS_MAX  # their rows in this tick's problem
_OFF_GRAM = _OFF_ACT_ROW + ROWS_MAX  # Gram matrix of the active rows, its factor, the multipliers
_OFF_GRAM_L = _OFF_GRAM + INPUTS_MAX * INPUTS_MAX
_OFF_LAMBDA = _OFF_GRAM_L + INPUTS_MAX * INPUTS_MAX
_OFF_ENDS = _OFF_LAMBDA + INPUTS_MAX  # absolute end tick of each block
_OFF_FWORK = _OFF_ENDS + INPUTS_MAX
_OFF_IWORK = _OFF_FWORK + FWORK_SIZE
WORK_SIZE = _OFF_IWORK + IWORK_SIZE

# Below this x = dt/tau the series of x - (1 - exp(-x)) is used (as in safefilter.plant).
_SERIES_X = 1e-2


def graded_levels(horizon, block, graded):
    """Number ``L`` of finer levels of a graded schedule (``block = 2^L``); ``ValueError`` when
    ``horizon``, ``block`` and ``graded`` do not make one (``graded = 0``: uniform, ``L = 0``)."""
    if graded == 0 or block == 1:
        return 0
    if block & (block - 1):
        raise ValueError(f"block must be a power of two with graded blocks (graded_blocks > 0), got {block!r}")
    levels = block.bit_length() - 1
    if horizon < levels * graded + 1:
        raise ValueError(f"horizon must be >= {levels * graded + 1} for block={block} and graded_blocks={graded} "
                         f"({graded} blocks on each of the {levels} finer levels and one of {block} ticks), "
                         f"got {horizon!r}")
    return levels


def make_work(horizon, block, dt, T, v_ref, q, r, h, delta, xi, u_min, u_max, warm_start=True, graded=0,
              rows="gap", gamma=1.0, p_noise=0.0, v_noise=0.0, caution=0.0):
    """The ``pw`` array of a predictive law with ``horizon`` decision variables (validated values;
    see :class:`safefilter.params.CruiseParams`). ``graded = 0``: every block ``block`` ticks
    (the uniform schedule); ``graded = g > 0``: ``g`` blocks on each finer level, of 1, 2, 4, ..
    ticks, then blocks of ``block`` ticks (a power of two), nested in time (:func:`_blocks`).
    ``rows``: the constraint at block ends (``"gap"``, ``"lead"``, ``"rate"``; module docstring),
    ``gamma``, ``p_noise``, ``v_noise``: the exact rows' gain and noise bounds the ``"rate"`` rows
    anticipate. ``warm_start``: try the previous tick's active set before the core (:func:`solve`)."""
    if not 1 <= horizon <= INPUTS_MAX:
        raise ValueError(f"horizon must be in 1..{INPUTS_MAX}, got {horizon!r}")
    if not 1 <= block <= BLOCK_MAX:
        raise ValueError(f"block must be in 1..{BLOCK_MAX}, got {block!r}")
    if not 0 <= graded <= INPUTS_MAX:
        raise ValueError(f"graded_blocks must be in 0..{INPUTS_MAX}, got {graded!r}")
    levels = graded_levels(horizon, block, graded)
    pw = np.zeros(WORK_SIZE)
    pw[_N] = horizon
    pw[_BLOCK] = block
    pw[_DT] = dt
    pw[_TICKS] = round(T / dt)
    pw[_V_REF] = v_ref
    pw[_Q] = q
    pw[_R] = r
    pw[_HW] = h
    pw[_DELTA] = delta
    pw[_XI] = xi
    pw[_U_MIN] = u_min
    pw[_U_MAX] = u_max
    pw[_OMEGA] = math.sqrt(q / r)
    pw[_N_ACTIVE] = -1.0
    pw[_WARM] = 1.0 if warm_start else 0.0
    pw[_GRADED] = graded if levels > 0 else 0
    pw[_LEVELS] = levels
    if rows not in ROWS_CODES:
        raise ValueError(f"horizon_rows must be one of {tuple(ROWS_CODES)}, got {rows!r}")
    pw[_ROWS] = ROWS_CODES[rows]
    pw[_RHO] = 1.0 - gamma
    pw[_NOISE_P] = xi * p_noise
    pw[_NOISE_V] = xi * v_noise
    pw[_CAUTION] = caution
    return pw


def work_for(params, warm_start=True):
    """:func:`make_work` for a :class:`~safefilter.params.CruiseParams` (the plan keeps
    ``c <= -horizon_margin``: the QP's ``delta`` is ``delta + horizon_margin``)."""
    return make_work(params.horizon, params.block, params.dt, params.T, params.v_ref, params.q, params.r, params.h,
                     params.delta + params.horizon_margin, params.xi, params.u_min, params.u_max,
                     warm_start=warm_start, graded=params.graded_blocks, rows=params.horizon_rows,
                     gamma=-math.expm1(-params.alpha1 * params.dt), p_noise=params.p_noise_bound,
                     v_noise=params.v_noise_bound, caution=params.horizon_caution)


@kernel
def terminal_weight(H, q, r, h):
    """``P(H)`` with ``P(H)*w0^2`` the optimal cost of the unconstrained problem
    ``int_0^H q*w^2 + r*a^2 dt + h*w(H)^2`` (``w' = a``) from ``w0``."""
    if H <= 0.0:
        return h
    omega = math.sqrt(q / r)
    if omega * H < 1e-150:  # q = 0 (or H ~ 0): the linear limit
        return r * h / (r + h * H)
    ro = r * omega
    th = math.tanh(omega * H)
    return ro * (h + ro * th) / (ro + h * th)


@kernel
def _x_minus_one_minus_e(x):
    if x < _SERIES_X:
        return x * x * (1 / 2 - x * (1 / 6 - x * (1 / 24 - x * (1 / 120 - x * (1 / 720 - x / 5040)))))
    return x + math.expm1(-x)


@kernel
def _block_coefficients(coef, j, duration, tau, k, q, r, v_ref):
    """Exact ZOH map and stage-cost matrix of a hold of ``duration`` seconds (row ``j`` of ``coef``)."""
    x = duration / tau
    ome = -math.expm1(-x)  # 1 - e
    ome2 = -math.expm1(-2.0 * x)  # 1 - e^2
    coef[j, 0] = 1.0 - ome
    coef[j, 1] = k * ome
    coef[j, 2] = tau * ome
    coef[j, 3] = k * tau * _x_minus_one_minus_e(x)
    # M = q*D*w w' + q*tau*(1-e)*(w d' + d w') + (q*tau/2 + r/(2*tau))*(1-e^2)*d d'
    # with w = [0, k, -v_ref], d = [1, -k, 0] over z = [v, u, 1]
    a = q * duration
    b = q * tau * ome
    c = (q * tau / 2.0 + r / (2.0 * tau)) * ome2
    coef[j, 4] = c  # M00
    coef[j, 5] = b * k - c * k  # M01
    coef[j, 6] = -b * v_ref  # M02
    coef[j, 7] = a * k * k - 2.0 * b * k * k + c * k * k  # M11
    coef[j, 8] = -a * k * v_ref + b * k * v_ref  # M12
    coef[j, 9] = a * v_ref * v_ref  # M22


@kernel
def _front(gap, v_f, a_f, t):
    """Front car extrapolated ``t`` seconds ahead: ``(gap displacement, speed)``; a braking car stops."""
    if a_f < 0.0:
        if v_f <= 0.0:
            return gap + v_f * t, v_f
        t_stop = -v_f / a_f
        if t >= t_stop:
            return gap + 0.5 * v_f * t_stop, 0.0
    return gap + v_f * t + 0.5 * a_f * t * t, v_f + a_f * t


@kernel
def _blocks(pw, tick):
    """Write the block lengths from tick index ``tick``; return their number and the ticks
    left after the horizon within ``T`` (-1 past ``T``).

    The block ends are the ticks ``e > tick`` with ``e <= tick + W(level(e))``: level ``l < L``
    holds the multiples of ``2^l``, window ``W = 2*g*2^l``, level ``L`` the multiples of
    ``block``, window ``(n - L*g)*block`` (uniform: ``L = 0``, window ``n*block``), each
    end at the highest level it belongs to. An end stays an end until it is passed (the
    window only moves forward), so the next tick's ends contain this tick's and the last
    end never moves back (docs/design.md, section 2.1); there are exactly ``n`` of them
    (``g`` odd multiples of ``2^l`` in each window of ``2*g`` of them), fewer at ``T``."""
    n_max = int(pw[_N])
    b = int(pw[_BLOCK])
    g = int(pw[_GRADED])
    levels = int(pw[_LEVELS])
    n_ticks = int(pw[_TICKS])
    lengths = pw[_OFF_LEN:_OFF_LEN + INPUTS_MAX]
    start = tick
    n = 0
    while n < n_max:
        end = -1
        for level in range(levels + 1):
            if level < levels:
                size = 1 << level
                window = 2 * g * size
            else:
                size = b
                window = (n_max - levels * g) * b
            candidate = (start // size + 1) * size
            if candidate <= tick + window:
                end = candidate
                break
        if end < 0:
            break
        if tick < n_ticks and end > n_ticks:
            end = n_ticks
        lengths[n] = end - start
        n += 1
        start = end
        if tick < n_ticks and start >= n_ticks:
            break
    rest = n_ticks - start if tick < n_ticks else -1
    return n, rest


@kernel
def build(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows=0.0, k_spread=0.0):
    """Write the horizon QP of this tick into ``pw``; return ``(n, m)``.

    ``H`` (n x n) at ``_OFF_H``, ``f`` at ``_OFF_F``, rows ``G u <= hv`` (m x n,
    the ``n`` block-end rows, the terminal row, then ``u <= u_max`` and
    ``-u <= -u_min``) at ``_OFF_G``/``_OFF_HV``. Positions are relative to the ego
    (``p_0 = 0``). Inputs are assumed finite (the tick checks them).
    """
    dt = pw[_DT]
    q = pw[_Q]
    r = pw[_R]
    v_ref = pw[_V_REF]
    xi = pw[_XI]
    delta = pw[_DELTA]
    tick = int(math.floor(max(s, 0.0) / dt + 0.5))
    n, rest = _blocks(pw, tick)
    kind = int(pw[_ROWS])
    nt = n if kind != ROWS_GAP else n + 1  # rows before U: the block ends (and the terminal row)
    m = nt + 2 * n
    lengths = pw[_OFF_LEN:_OFF_LEN + n]
    coef = pw[_OFF_COEF:_OFF_COEF + INPUTS_MAX * _NCOEF].reshape((INPUTS_MAX, _NCOEF))
    # each distinct block length once (lengths come in runs: uniform, or 1, .., 2, .., 4, ..)
    for j in range(n):
        same = -1
        for i in range(j - 1, -1, -1):
            if lengths[i] == lengths[j]:
                same = i
                break
        if same >= 0:
            for i in range(_NCOEF):
                coef[j, i] = coef[same, i]
        else:
            _block_coefficients(coef, j, lengths[j] * dt, tau, k, q, r, v_ref)
    cv = pw[_OFF_CV:_OFF_CV + n + 1]
    cp = pw[_OFF_CP:_OFF_CP + n + 1]
    sv = pw[_OFF_SV:_OFF_SV + (n + 1) * n].reshape((n + 1, n))
    sp = pw[_OFF_SP:_OFF_SP + (n + 1) * n].reshape((n + 1, n))
    pf = pw[_OFF_PF:_OFF_PF + n + 1]
    vf = pw[_OFF_VF:_OFF_VF + n + 1]
    H = pw[_OFF_H:_OFF_H + n * n].reshape((n, n))
    f = pw[_OFF_F:_OFF_F + n]
    G = pw[_OFF_G:_OFF_G + m * n].reshape((m, n))
    hv = pw[_OFF_HV:_OFF_HV + m]
    for i in range(n):
        f[i] = 0.0
        for j in range(n):
            H[i, j] = 0.0
            sv[0, j] = 0.0
            sp[0, j] = 0.0
    cv[0] = v
    cp[0] = 0.0
    gap0 = p_f - p
    pf[0] = gap0
    vf[0] = v_f
    elapsed = 0.0
    for j in range(n):
        e, kome, tome, ktx = coef[j, 0], coef[j, 1], coef[j, 2], coef[j, 3]
        m00, m01, m02, m11, m12 = coef[j, 4], coef[j, 5], coef[j, 6], coef[j, 7], coef[j, 8]
        # stage cost z'Mz, z = [v_j, u_j, 1], v_j = cv_j + sv_j.u: Hessian 2*(...), gradient 2*(...)
        c = cv[j]
        for a in range(j):
            sa = sv[j, a]
            f[a] += 2.0 * (m00 * c + m02) * sa
            H[a, j] += 2.0 * m01 * sa
            H[j, a] += 2.0 * m01 * sa
            for bb in range(j):
                H[a, bb] += 2.0 * m00 * sa * sv[j, bb]
        H[j, j] += 2.0 * m11
        if j == 0 and k_spread > 0.0:
            # the first hold's cost averaged over a gain uniform on an interval of width
            # k_spread around k (M11 is k^2 times a factor): E[k^2] = k^2 + k_spread^2/12
            H[0, 0] += 2.0 * pw[_CAUTION] * m11 * k_spread * k_spread / (12.0 * k * k)
        f[j] += 2.0 * (m01 * c + m12)
        # the block's exact map
        cv[j + 1] = e * cv[j]
        cp[j + 1] = cp[j] + tome * cv[j]
        for a in range(n):
            sv[j + 1, a] = e * sv[j, a]
            sp[j + 1, a] = sp[j, a] + tome * sv[j, a]
        sv[j + 1, j] += kome
        sp[j + 1, j] += ktx
        elapsed += lengths[j] * dt
        pf[j + 1], vf[j + 1] = _front(gap0, v_f, a_f, elapsed)
    # terminal cost P*(v_n - v_ref)^2
    P = terminal_weight(rest * dt if rest >= 0 else 0.0, q, r, pw[_HW])
    c = cv[n] - v_ref
    for a in range(n):
        f[a] += 2.0 * P * c * sv[n, a]
        for bb in range(n):
            H[a, bb] += 2.0 * P * sv[n, a] * sv[n, bb]
    # the rows' lag: H of the rows' worst plant (tau_rows), the model's when not given
    tc = tau_rows if tau_rows > 0.0 else tau
    if kind == ROWS_LEAD:
        # H_j = c_j + xi*tau_r*(v_j - vf_j) <= 0 at block ends (the last one is the terminal condition)
        for j in range(n):
            for a in range(n):
                G[j, a] = xi * (sp[j + 1, a] + tc * sv[j + 1, a])
            hv[j] = xi * (pf[j + 1] - cp[j + 1]) - delta - xi * tc * (cv[j + 1] - vf[j + 1])
    elif kind == ROWS_RATE:
        # Hn_j = H_j + xi*(w_p + tau_r*w_v), the H the exact rows see at their worst; along block j
        # (length L, H linear in time) the rows' Hn(i+1) <= rho*Hn(i) at each tick is, at its
        # last tick, Hn_{j+1} <= kappa*Hn_j with kappa = rho/(L*(1 - rho) + rho)
        rho = pw[_RHO]
        shift = delta + pw[_NOISE_P] + tc * pw[_NOISE_V]
        prev_const = shift - xi * (pf[0] - cp[0]) + xi * tc * (cv[0] - vf[0])
        for j in range(n):
            kappa = rho / (lengths[j] * (1.0 - rho) + rho)
            const = shift - xi * (pf[j + 1] - cp[j + 1]) + xi * tc * (cv[j + 1] - vf[j + 1])
            for a in range(n):
                G[j, a] = xi * (sp[j + 1, a] + tc * sv[j + 1, a]) - kappa * xi * (sp[j, a] + tc * sv[j, a])
            hv[j] = kappa * prev_const - const
            prev_const = const
    else:
        # c_j = delta - xi*(pf_j - p_j) <= 0 at block ends:  xi*sp_j.u <= xi*(pf_j - cp_j) - delta
        for j in range(n):
            for a in range(n):
                G[j, a] = xi * sp[j + 1, a]
            hv[j] = xi * (pf[j + 1] - cp[j + 1]) - delta
        # terminal: c_n + xi*tau*(v_n - vf_n) <= 0
        for a in range(n):
            G[n, a] = xi * (sp[n, a] + tau * sv[n, a])
        hv[n] = xi * (pf[n] - cp[n]) - delta - xi * tau * (cv[n] - vf[n])
    for i in range(n):
        for a in range(n):
            G[nt + i, a] = 0.0
            G[nt + n + i, a] = 0.0
        G[nt + i, i] = 1.0
        hv[nt + i] = pw[_U_MAX]
        G[nt + n + i, i] = -1.0
        hv[nt + n + i] = -pw[_U_MIN]
    pw[N_USED] = n
    pw[ROWS_USED] = m
    pw[_TICK_NOW] = tick
    return n, m


@kernel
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


@kernel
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


@kernel
def _block_ends(pw, n):
    """Writes the absolute end tick of every block at ``pw[_OFF_ENDS:]`` (no view returned:
    the tick's kernels run without reference counting, which cannot return a new view)."""
    total = pw[_TICK_NOW]
    for j in range(n):
        total += pw[_OFF_LEN + j]
        pw[_OFF_ENDS + j] = total


@kernel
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


@kernel
def _warm_solve(pw, n, m, Gw, hv, w_nom, w, dual):
    """Try the previous tick's active set: the projection of ``w_nom`` onto its rows held
    as equalities. Accepted only when it is the answer (KKT): every multiplier positive and
    every row met within the core's contract; otherwise False and the core solves it cold."""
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


@kernel
def solve(pw, tau, k, s, p, v, p_f, v_f, a_f, tau_rows=0.0, k_spread=0.0):
    """Build and solve this tick's horizon QP. Returns ``(u_0, status)``.

    Warm start: the rows active at the previous tick (kept by block, so the shift of the
    blocks does not lose them) are tried first as equalities; when that point satisfies the
    KKT conditions (positive multipliers, every row within the core's contract of 1e-12
    relative) it is the answer and the core is not called; else the core solves it cold.

    ``status`` is the core's: ``OPTIMAL`` (``u_0`` is the plan's first input, the
    whole plan at ``plan(pw)``), ``RELAXED`` (the horizon problem is infeasible)
    or ``INVALID_INPUT`` (non-finite data or a Hessian that is not positive
    definite); on the last two the caller falls back to the PMP law.
    """
    if not (math.isfinite(tau) and math.isfinite(k) and tau > 0.0 and k > 0.0):
        pw[STATUS] = INVALID_INPUT
        return math.nan, INVALID_INPUT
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
    lb = pw[_OFF_LB:_OFF_LB + n]
    ub = pw[_OFF_UB:_OFF_UB + n]
    if not _cholesky(H, L, n):
        pw[_N_ACTIVE] = -1.0
        pw[STATUS] = INVALID_INPUT
        pw[RELAXED_COUNT] += 1.0
        return math.nan, INVALID_INPUT
    _lower_inverse(L, Linv, n)
    for i in range(n):
        x = 0.0
        for a in range(i + 1):
            x -= Linv[i, a] * f[a]
        w_nom[i] = x
        lb[i] = -np.inf
        ub[i] = np.inf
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
        status = project_into(w_nom, lb, ub, Gw, hv, w, pw[_OFF_SLACK:_OFF_SLACK + m], dual,
                              pw[_OFF_FWORK:_OFF_IWORK], pw[_OFF_IWORK:WORK_SIZE].view(np.int64))
    pw[STATUS] = status
    if status != OPTIMAL:
        pw[_N_ACTIVE] = -1.0
        pw[RELAXED_COUNT] += 1.0
        return math.nan, status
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


def problem(pw):
    """Views of the last problem built in ``pw``: ``(H, f, G, hv, lengths)`` (for tests and tools)."""
    n = int(pw[N_USED])
    m = int(pw[ROWS_USED])
    return (
        pw[_OFF_H:_OFF_H + n * n].reshape((n, n)),
        pw[_OFF_F:_OFF_F + n],
        pw[_OFF_G:_OFF_G + m * n].reshape((m, n)),
        pw[_OFF_HV:_OFF_HV + m],
        pw[_OFF_LEN:_OFF_LEN + n],
    )


def plan(pw):
    """The last solved plan ``u_0 .. u_{n-1}`` (a view; valid after an ``OPTIMAL`` :func:`solve`)."""
    return pw[_OFF_U:_OFF_U + int(pw[N_USED])]


__all__ = ["INPUTS_MAX", "BLOCK_MAX", "WORK_SIZE", "STATUS", "RELAXED_COUNT", "N_USED", "make_work", "build",
           "solve", "problem", "plan", "terminal_weight", "OPTIMAL", "RELAXED", "INVALID_INPUT"]
