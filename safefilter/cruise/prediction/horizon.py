"""Compiled kernels of the predictive nominal law: the horizon QP, built in one array.

:func:`build` writes this tick's QP: the stage cost integrated exactly within each block (exact
ZOH on the controller's model), the PMP value function as terminal cost, optional caution on the
first hold, ``U`` and the ``horizon_rows`` constraint at every block end (``gap``, ``lead`` or
``rate``), on blocks aligned in time (uniform or graded). The QP is dense (``n <= 16``,
``m <= 49``) and is solved after ``w = L'u``, ``H = L L'``
(:mod:`safefilter.cruise.prediction.solver`); everything lives in the work array ``pw``
(:mod:`safefilter.cruise.prediction.work`), so a tick allocates nothing of its own.

The QP written out, the rows, the block schedules: docs/cruise.md ("Implementation notes"); the
math and the proofs: docs/design.md, section 2.1.
"""

import math

from safefilter._numba import kernel, kernel_inline
from safefilter.cruise.prediction.work import (
    INPUTS_MAX,
    N_USED,
    ROWS_GAP,
    ROWS_LEAD,
    ROWS_RATE,
    ROWS_USED,
    _BLOCK,
    _CAUTION,
    _DELTA,
    _DT,
    _FRONT_DECEL,
    _LEAD_TIME,
    _GRADED,
    _HW,
    _LEVELS,
    _N,
    _NCOEF,
    _NOISE_P,
    _NOISE_V,
    _OFF_COEF,
    _OFF_CP,
    _OFF_CV,
    _OFF_F,
    _OFF_G,
    _OFF_H,
    _OFF_HV,
    _OFF_LEN,
    _OFF_PF,
    _OFF_SP,
    _OFF_SV,
    _OFF_VF,
    _Q,
    _R,
    _RHO,
    _ROWS,
    _TICKS,
    _TICK_NOW,
    _U_MAX,
    _U_MIN,
    _V_REF,
    _XI,
)

# Below this x = dt/tau the series of x - (1 - exp(-x)) is used (as in safefilter.cruise.plant).
_SERIES_X = 1e-2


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


@kernel_inline
def _lead(tc, v, v_f, decel):
    """The rows' lead of the ego's rest point over the front: ``tau*(v - v_f)``, or with
    ``decel > 0`` over where a front braking at ``decel`` would stop, ``tau*v - v_f^2/(2*decel)``."""
    if decel > 0.0:
        v_f = v_f if v_f > 0.0 else 0.0
        return tc * v - 0.5 * v_f * v_f / decel
    return tc * (v - v_f)


@kernel_inline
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
    decel = pw[_FRONT_DECEL]
    in_flight = xi * k * pw[_LEAD_TIME]  # the real row's commands in flight, per unit of the block's command
    if kind == ROWS_LEAD:
        # H_j = c_j + xi*tau_r*(v_j - vf_j) <= 0 at block ends (the last one is the terminal condition);
        # told a braking front, the lead of _lead and the block's command in flight
        for j in range(n):
            for a in range(n):
                G[j, a] = xi * (sp[j + 1, a] + tc * sv[j + 1, a])
            hv[j] = xi * (pf[j + 1] - cp[j + 1]) - delta - xi * _lead(tc, cv[j + 1], vf[j + 1], decel)
            if in_flight > 0.0:
                G[j, j] += in_flight
    elif kind == ROWS_RATE:
        # Hn_j = H_j + xi*(w_p + tau_r*w_v), the H the exact rows see at their worst; along block j
        # (length L, H linear in time) the rows' Hn(i+1) <= rho*Hn(i) at each tick is, at its
        # last tick, Hn_{j+1} <= kappa*Hn_j with kappa = rho/(L*(1 - rho) + rho)
        rho = pw[_RHO]
        shift = delta + pw[_NOISE_P] + tc * pw[_NOISE_V]
        prev_const = shift - xi * (pf[0] - cp[0]) + xi * _lead(tc, cv[0], vf[0], decel)
        for j in range(n):
            kappa = rho / (lengths[j] * (1.0 - rho) + rho)
            const = shift - xi * (pf[j + 1] - cp[j + 1]) + xi * _lead(tc, cv[j + 1], vf[j + 1], decel)
            for a in range(n):
                G[j, a] = xi * (sp[j + 1, a] + tc * sv[j + 1, a]) - kappa * xi * (sp[j, a] + tc * sv[j, a])
            hv[j] = kappa * prev_const - const
            prev_const = const
            if in_flight > 0.0:  # the block's command still in flight at its end (and the last block's)
                G[j, j] += in_flight
                if j > 0:
                    G[j, j - 1] -= kappa * in_flight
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
