"""The predictive law's work array ``pw``: its layout, how it is made, views of its problem.

One float64 array holds everything a tick of the horizon QP needs
(:mod:`safefilter.cruise.prediction.horizon` builds the QP in it,
:mod:`safefilter.cruise.prediction.solver` solves it): the configuration in its
first slots (written once by :func:`make_work`), the outputs of the last
plan, the problem arrays at fixed maximal sizes, then daqp's structs and
bounds (:mod:`safefilter.cruise.prediction.daqp_call`), so a tick allocates nothing of its own
(daqp allocates its workspace inside a cold solve and frees it). The offsets below are constants
the compiled code reads.
"""

import math

import numpy as np

from safefilter.cruise.prediction.daqp_call import buffer_size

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
STATUS = 14  # status of the last problem (OPTIMAL, RELAXED, INVALID_INPUT)
RELAXED_COUNT = 15  # horizon problems that fell back to the PMP law since make_work / reset_count
ROWS_USED = 16
_TICK_NOW = 17  # tick index of the last problem
WARM_HITS = 18  # problems solved from the previous tick's active set (no call to daqp)
_N_ACTIVE = 19  # rows of the remembered active set (-1: none)
_WARM = 20  # 1.0: try the previous active set first
_GRADED = 21  # blocks per finer level of the graded schedule (0: uniform blocks of _BLOCK)
_LEVELS = 22  # finer levels of the graded schedule: block sizes 1, 2, .., 2^(L-1), then _BLOCK = 2^L
_ROWS = 23  # ROWS_GAP, ROWS_LEAD or ROWS_RATE: the plan's constraint at block ends
_RHO = 24  # rate rows: 1 - gamma of the exact rows, gamma = 1 - exp(-alpha1*dt)
_NOISE_P = 25  # rate rows: xi*p_noise_bound
_NOISE_V = 26  # rate rows: xi*v_noise_bound
_CAUTION = 27  # weight of the first hold's expected cost over the gain interval (0: certainty equivalence)
_FRONT_DECEL = 28  # front_decel_max: lead/rate rows keep the rest point behind the front's worst stop (0: off)
_LEAD_TIME = 29  # with it: input_delay_hi + odom_latency_max + dt, how long a block's command may still act after its end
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
_OFF_DUAL = _OFF_U + INPUTS_MAX
_OFF_ACT_TYPE = _OFF_DUAL + ROWS_MAX + INPUTS_MAX  # remembered active rows: kind (0 block end, 1 terminal,
_OFF_ACT_END = _OFF_ACT_TYPE + ROWS_MAX  # 2 upper, 3 lower bound) and the absolute end tick of its block
_OFF_ACT_ROW = _OFF_ACT_END + ROWS_MAX  # their rows in this tick's problem
_OFF_GRAM = _OFF_ACT_ROW + ROWS_MAX  # Gram matrix of the active rows, its factor, the multipliers
_OFF_GRAM_L = _OFF_GRAM + INPUTS_MAX * INPUTS_MAX
_OFF_LAMBDA = _OFF_GRAM_L + INPUTS_MAX * INPUTS_MAX
_OFF_ENDS = _OFF_LAMBDA + INPUTS_MAX  # absolute end tick of each block
_OFF_DAQP = _OFF_ENDS + INPUTS_MAX  # daqp's structs and arrays (daqp_call.project)
WORK_SIZE = _OFF_DAQP + buffer_size(ROWS_MAX)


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
              rows="gap", gamma=1.0, p_noise=0.0, v_noise=0.0, caution=0.0, front_decel=0.0, lead_time=0.0):
    """The ``pw`` array of a predictive law with ``horizon`` decision variables (validated values;
    see :class:`safefilter.cruise.params.CruiseParams`). ``graded = 0``: every block ``block`` ticks
    (the uniform schedule); ``graded = g > 0``: ``g`` blocks on each finer level, of 1, 2, 4, ..
    ticks, then blocks of ``block`` ticks (a power of two), nested in time (:func:`_blocks`).
    ``rows``: the constraint at block ends (``"gap"``, ``"lead"``, ``"rate"``; module docstring),
    ``gamma``, ``p_noise``, ``v_noise``: the exact rows' gain and noise bounds the ``"rate"`` rows
    anticipate. ``front_decel > 0`` (the real robot's row, docs/design.md 10): the ``lead`` and
    ``rate`` rows' ``tau*(v - v_f)`` becomes ``tau*v - v_f^2/(2*front_decel)``, the rest point behind
    where a front braking at ``front_decel`` would stop, which is what that row keeps, and the rest
    point takes ``k*u*lead_time`` more for the block's command ``u`` (that row's commands in flight:
    :func:`work_for` gives ``input_delay_hi + odom_latency_max + dt``).
    ``warm_start``: try the previous tick's active set before daqp (:func:`solve`)."""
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
    pw[_FRONT_DECEL] = front_decel
    pw[_LEAD_TIME] = lead_time if front_decel > 0.0 else 0.0
    return pw


def work_for(params, warm_start=True):
    """:func:`make_work` for a :class:`~safefilter.cruise.params.CruiseParams` (the plan keeps
    ``c <= -horizon_margin``: the QP's ``delta`` is ``delta + horizon_margin``)."""
    return make_work(params.horizon, params.block, params.dt, params.T, params.v_ref, params.q, params.r, params.h,
                     params.delta + params.horizon_margin, params.xi, params.u_min, params.u_max,
                     warm_start=warm_start, graded=params.graded_blocks, rows=params.horizon_rows,
                     gamma=-math.expm1(-params.alpha1 * params.dt), p_noise=params.p_noise_bound,
                     v_noise=params.v_noise_bound, caution=params.horizon_caution,
                     front_decel=params.front_decel_max,
                     lead_time=params.input_delay_hi + params.odom_latency_max + params.dt)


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
