"""The cruise tick's memory: the codes of each configuration and the ``mem`` layout.

State and configuration live in one float64 array ``mem`` (the tables below,
built by :func:`make_mem`) and the rows in a ``(3, m)`` work array
``work = [g; h; slack]``, so a tick allocates nothing; the tick is in
:mod:`safefilter.cruise.tick`, the layout in docs/architecture.md.
"""

import math

import numpy as np

from safefilter._numba import kernel
from safefilter.cruise import braking as _braking
from safefilter.cruise.estimation import set_membership as _sm
from safefilter.cruise.params import COMMAND_HISTORY
from safefilter.cruise.pmp import pmp_plan
from safefilter.cruise.prediction import work as _horizon_work
from safefilter.names import INVARIANTS as _INVARIANT_NAMES
from safefilter.names import MODES as _MODE_NAMES
from safefilter.names import NOMINAL_VARIANTS as _NOMINAL_NAMES
from safefilter.names import SAMPLINGS as _SAMPLING_NAMES

MODE_PAPER = 0
MODE_HOCBF = 1
MODE_ROBUST = 2
MODE_ADAPTIVE = 3
#: The compiled code of each mode of :data:`safefilter.names.MODES`.
MODES = {"paper": MODE_PAPER, "hocbf": MODE_HOCBF, "robust": MODE_ROBUST, "adaptive": MODE_ADAPTIVE}
assert set(MODES) == set(_MODE_NAMES), "every mode of safefilter.names.MODES needs a compiled code"

SAMPLING_CONTINUOUS = 0
SAMPLING_EXACT = 1
SAMPLINGS = {"continuous": SAMPLING_CONTINUOUS, "exact": SAMPLING_EXACT}
assert set(SAMPLINGS) == set(_SAMPLING_NAMES), "every sampling of safefilter.names.SAMPLINGS needs a code"

INVARIANT_LAG = 0
INVARIANT_BRAKING = 1
#: The compiled code of each invariant of :data:`safefilter.names.INVARIANTS`.
INVARIANTS = {"lag": INVARIANT_LAG, "braking": INVARIANT_BRAKING}
assert set(INVARIANTS) == set(_INVARIANT_NAMES), "every invariant of safefilter.names.INVARIANTS needs a code"

#: ``BRAKING_LAST``: the braking row's bound (``safefilter.cruise.braking.BOUND_OK``), the backup
#: ``u_min`` (``BOUND_BACKUP``: not even ``u_min`` shown in the invariant), or the lag rows
#: (an assumption of docs/design.md section 4.7 failed at that tick).
BRAKING_BOUND = _braking.BOUND_OK
BRAKING_BACKUP = _braking.BOUND_BACKUP
BRAKING_LAG_ROWS = -1

NOMINAL_OPEN_LOOP = 0
NOMINAL_RECEDING = 1
NOMINAL_PREDICTIVE = 2
#: The compiled code of each nominal law of :data:`safefilter.names.NOMINAL_VARIANTS`.
NOMINALS = {"open_loop": NOMINAL_OPEN_LOOP, "receding": NOMINAL_RECEDING, "predictive": NOMINAL_PREDICTIVE}
assert set(NOMINALS) == set(_NOMINAL_NAMES), "every nominal of safefilter.names.NOMINAL_VARIANTS needs a code"

#: Slots of the adaptive mode's set-membership state (safefilter.cruise.estimation), fixed capacity.
ESTIMATOR_CAPACITY = _sm.DEFAULT_CAPACITY
ESTIMATOR_SIZE = _sm.state_size(ESTIMATOR_CAPACITY)

#: The ``mem`` layout, in order: ``(name, slots, meaning)``. Configuration is
#: written once by :func:`make_mem`; state is changed by :func:`arm` and the
#: ticks. The offsets below are generated from these tables (module globals,
#: so that the compiled code reads them as constants); a slot is added here
#: and nowhere else.
CONFIG_LAYOUT = (
    ("TAU", 1, "model tau"),
    ("K", 1, "model k"),
    ("V_REF", 1, "reference speed"),
    ("OMEGA", 1, "sqrt(q/r), the PMP law's rate"),
    ("R", 1, "cost weight r"),
    ("H", 1, "terminal weight h"),
    ("T", 1, "horizon"),
    ("DELTA", 1, "delta of c"),
    ("XI", 1, "xi of c"),
    ("U_MIN", 1, "lower end of U"),
    ("U_MAX", 1, "upper end of U"),
    ("K1", 1, "alpha1 + alpha2"),
    ("K0", 1, "alpha1 * alpha2"),
    ("NOMINAL", 1, "NOMINAL_OPEN_LOOP, NOMINAL_RECEDING or NOMINAL_PREDICTIVE"),
    ("MODE", 1, "MODE_PAPER, MODE_HOCBF, MODE_ROBUST or MODE_ADAPTIVE"),
    ("FALLBACK", 1, "the point of U nearest 0"),
    ("VERTEX_TAU", 4, "tau of each robust vertex (the model in hocbf and paper mode)"),
    ("VERTEX_K", 4, "k of each robust vertex (the model in hocbf and paper mode)"),
    ("PLAN", 4, "pmp_plan(T, omega, r, h), so a tick evaluates two exponentials"),
    ("ROW_G", 4, "xi*k_j/tau_j, the (constant) row normals"),
    ("ROW_V", 4, "xi/tau_j, the coefficient of v in h_j"),
    ("INV_K", 1, "1/k"),
    ("SAMPLING", 1, "SAMPLING_CONTINUOUS or SAMPLING_EXACT"),
    ("DT", 1, "sample time"),
    ("GAMMA_DT", 1, "exact rows: gamma/dt, gamma = 1 - exp(-alpha1*dt)"),
    ("V_NOISE", 1, "bound on the speed measurement noise"),
    ("P_NOISE", 1, "bound on the position measurement noise"),
    ("PMP_DECAY", 1, "exp(-omega*dt): e_s = exp(-omega*s) one tick on"),
    ("PMP_GROW", 1, "exp(omega*dt): 1 + em one tick on, em = expm1(-omega*(T - s))"),
    ("PMP_GROW_M1", 1, "expm1(omega*dt)"),
    ("INVARIANT", 1, "exact rows: INVARIANT_LAG or INVARIANT_BRAKING"),
    # -- the real robot's rows (safefilter.cruise.real_rows, docs/design.md section 10) --
    ("REAL_ON", 1, "1.0 when the real robot's rows are on (front_decel_max > 0)"),
    ("REAL_DELAY_LO", 1, "input_delay_lo"),
    ("REAL_DELAY_HI", 1, "input_delay_hi"),
    ("REAL_TAU2", 1, "tau2_max"),
    ("REAL_DECEL", 1, "front_decel_max"),
    ("REAL_AGE_MAX", 1, "odom_latency_max"),
    ("REAL_JITTER", 1, "2*tick_jitter_max: how far two ticks' spacing may be from its grid's"),
)
STATE_LAYOUT = (
    ("ARMED", 1, "1.0 once armed"),
    ("W0", 1, "v(0) - v_ref of the open-loop plan"),
    ("LATCHED", 1, "paper mode: 1.0 after the first tick with c >= 0"),
    ("PREV_V", 1, "adaptive: the speed measured at the last valid tick"),
    ("PREV_U", 1, "adaptive: the command applied after it"),
    ("PREV_VALID", 1, "adaptive: 1.0 when (PREV_V, PREV_U) and this tick's v form a sample"),
    ("SAMPLE_REJECTED", 1, "adaptive: 1.0 when the last tick dropped its sample as an outlier"),
    ("ESTIMATOR", ESTIMATOR_SIZE, "adaptive: the set-membership state (safefilter.cruise.estimation)"),
    ("PMP_S", 1, "open-loop law: the s of the last evaluation (NaN: none; recurrence below)"),
    ("PMP_ES", 1, "exp(-omega*s) at PMP_S"),
    ("PMP_EM", 1, "expm1(-omega*(T - s)) at PMP_S"),
    ("PMP_EFAR", 1, "exp(-omega*(T - s)) at PMP_S"),
    ("PMP_STEPS", 1, "recurrence steps since the last exact evaluation"),
    ("BRAKING_LAST", 1, "invariant braking: the last valid tick's row: a BRAKING_* code"),
    ("BRAKING_FALLBACKS", 1, "invariant braking: valid ticks that used the lag rows (an assumption failed)"),
    # -- the real robot's rows (safefilter.cruise.real_rows) --
    ("MEASUREMENT_AGE", 1, "real rows: the age of this tick's odometry (tick time minus its stamp), set before the tick"),
    ("REAL_HEAD", 1, "real rows: the slot of REAL_U / REAL_W written last"),
    ("REAL_U", COMMAND_HISTORY, "real rows: the commands sent at the last ticks (a ring; NaN: before arming)"),
    ("REAL_W", COMMAND_HISTORY, "real rows: a bound on the second pole's w at those ticks (NaN: not known)"),
    ("REAL_PRIOR", 1, "real rows: the bound on the commands in force before arming (NaN: set at the next tick)"),
    ("REAL_W_NOW", 1, "real rows: the bound on w at this tick (NaN: not computed)"),
    ("REAL_BOUND", 1, "real rows: this tick's bound h of the row u <= h"),
    ("REAL_START_OK", 1, "real rows: 1.0 when this tick showed the start of its trajectory safe"),
    ("REAL_HELD", 1, "real rows: 1.0 once a tick's command was shown safe from its start (docs/design.md 10.3)"),
    ("REAL_LAST", 1, "real rows: the last tick's row: a REAL_* code of safefilter.cruise.real_rows"),
    ("PREV_AGE", 1, "adaptive with the real rows: the odometry's age at the last valid tick (PREV_V's)"),
    ("FILTERED_LO", 1, "adaptive, real rows, tau2_max > 0: a lower bound on the second pole's filtered command at the last stamp"),
    ("FILTERED_HI", 1, "... and an upper bound (NaN: not known; docs/design.md 6.1)"),
    ("AGE_SKIPS", 1, "adaptive, real rows: samples not taken since construction, the two stamps not dt apart"),
)


def _layout(*tables):
    offsets, offset = {}, 0
    for table in tables:
        for name, slots, _meaning in table:
            offsets[name] = offset
            offset += slots
    return offsets, offset


OFFSETS, MEM_SIZE = _layout(CONFIG_LAYOUT, STATE_LAYOUT)
CONFIG_SIZE = _layout(CONFIG_LAYOUT)[1]
globals().update(OFFSETS)  # TAU, K, ..., ARMED, W0, LATCHED


def rows_of(mode):
    """Number of constraint rows of a mode (the width of ``work``)."""
    return 4 if mode in (MODE_ROBUST, MODE_ADAPTIVE) else 1


def make_mem(params, mode):
    """The ``mem`` array for :class:`~safefilter.cruise.params.CruiseParams` ``params``, unarmed.

    With the predictive nominal, the horizon QP's work array
    (:func:`safefilter.cruise.prediction.work.make_work`) follows the state at ``mem[MEM_SIZE:]``."""
    predictive = params.nominal == "predictive"
    mem = np.zeros(MEM_SIZE + (_horizon_work.WORK_SIZE if predictive else 0))
    if predictive:
        # the plan's constraint c + horizon_margin <= 0 is c <= 0 with delta + horizon_margin
        mem[MEM_SIZE:] = _horizon_work.work_for(params)
    mem[TAU] = params.tau
    mem[K] = params.k
    mem[V_REF] = params.v_ref
    mem[OMEGA] = math.sqrt(params.q / params.r)
    mem[R] = params.r
    mem[H] = params.h
    mem[T] = params.T
    mem[DELTA] = params.delta
    mem[XI] = params.xi
    mem[U_MIN] = params.u_min
    mem[U_MAX] = params.u_max
    mem[K1] = params.k1
    mem[K0] = params.k0
    mem[NOMINAL] = NOMINALS[params.nominal]
    mem[MODE] = mode
    mem[FALLBACK] = min(max(0.0, params.u_min), params.u_max)
    taus = (params.tau_lo, params.tau_lo, params.tau_hi, params.tau_hi)
    ks = (params.k_lo, params.k_hi, params.k_lo, params.k_hi)
    # row 0 is the model's row in hocbf and paper mode; adaptive mode writes
    # its rows from the current set every tick
    if mode not in (MODE_ROBUST, MODE_ADAPTIVE):
        taus, ks = (params.tau,) * 4, (params.k,) * 4
    for j in range(4):
        mem[VERTEX_TAU + j] = taus[j]
        mem[VERTEX_K + j] = ks[j]
    mem[PLAN:PLAN + 4] = pmp_plan(params.T, mem[OMEGA], params.r, params.h)
    # the divisions are done once here, not per tick
    for j in range(4):
        mem[ROW_G + j] = params.xi * ks[j] / taus[j]
        mem[ROW_V + j] = params.xi / taus[j]
    mem[INV_K] = 1.0 / params.k
    mem[SAMPLING] = SAMPLINGS[params.sampling]
    mem[DT] = params.dt
    mem[GAMMA_DT] = -math.expm1(-params.alpha1 * params.dt) / params.dt
    mem[V_NOISE] = params.v_noise_bound
    mem[P_NOISE] = params.p_noise_bound
    mem[PMP_DECAY] = math.exp(-mem[OMEGA] * params.dt)
    mem[PMP_GROW] = math.exp(mem[OMEGA] * params.dt)
    mem[PMP_GROW_M1] = math.expm1(mem[OMEGA] * params.dt)
    mem[PMP_S] = math.nan
    mem[INVARIANT] = INVARIANTS[params.invariant]
    mem[BRAKING_LAST] = BRAKING_LAG_ROWS
    if mode == MODE_ADAPTIVE:  # (the other modes never read it: they do not compile the estimator)
        mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE] = _sm.new_state(
            params.dt, params.tau_lo, params.tau_hi, params.k_lo, params.k_hi, ESTIMATOR_CAPACITY,
            params.falsify_after,
            # the disturbance bound and the recovery policy (docs/design.md 6.4)
            disturbance=params.v_disturbance_bound, recover=params.falsify_recovery == "relearn",
            disturbance_max=params.v_disturbance_max)
    _make_real(mem, params)
    return mem


def _make_real(mem, params):
    """The real robot's rows' slots (safefilter.cruise.real_rows): off unless ``front_decel_max > 0``."""
    mem[REAL_ON] = 1.0 if params.real_rows else 0.0
    mem[REAL_DELAY_LO] = params.input_delay_lo
    mem[REAL_DELAY_HI] = params.input_delay_hi
    mem[REAL_TAU2] = params.tau2_max
    mem[REAL_DECEL] = params.front_decel_max
    mem[REAL_AGE_MAX] = params.odom_latency_max
    mem[REAL_JITTER] = 2.0 * params.tick_jitter_max
    rearm_real(mem)


def rearm_real(mem):
    """Forget the commands sent and the bound on ``w`` (at construction and at ``reset``): the next
    tick takes the worst history (docs/design.md section 10.3)."""
    mem[MEASUREMENT_AGE] = 0.0
    mem[REAL_HEAD] = 0.0
    mem[REAL_U:REAL_U + COMMAND_HISTORY] = math.nan
    mem[REAL_W:REAL_W + COMMAND_HISTORY] = math.nan
    mem[REAL_W_NOW] = math.nan
    mem[REAL_PRIOR] = math.nan
    mem[REAL_BOUND] = math.inf
    mem[REAL_START_OK] = 0.0
    mem[REAL_HELD] = 0.0
    mem[REAL_LAST] = -1.0
    mem[FILTERED_LO] = math.nan
    mem[FILTERED_HI] = math.nan


@kernel
def arm(mem, v0):
    """Arm at ``s = 0``: plan the open-loop law from ``v0``, clear the paper latch.

    The adaptive mode's set is kept; the sample in progress is dropped (the
    time since the last tick is not ``dt``)."""
    mem[ARMED] = 1.0
    mem[W0] = v0 - mem[V_REF]
    mem[LATCHED] = 0.0
    mem[PREV_VALID] = 0.0
    mem[PMP_S] = math.nan


def family_of(mem):
    """``(mode, sampling, invariant, nominal, real_rows)`` codes a ``mem`` of :func:`make_mem` was built for."""
    return int(mem[MODE]), int(mem[SAMPLING]), int(mem[INVARIANT]), int(mem[NOMINAL]), mem[REAL_ON] != 0.0
