"""The compiled cruise-control tick: estimation, nominal PMP law, safety rows, projection, in one call.

State and configuration live in one float64 array ``mem`` (layout below,
built by :func:`make_mem`) and the rows in a ``(3, m)`` work array
``work = [g; h; slack]``, so a tick allocates nothing and the Python wrapper
passes two arrays and the six measurements. The math is in docs/design.md
(section numbers below).

Per tick, with the measured ``p, v`` and front ``p_f, v_f, a_f``:

    c     = delta - xi*(p_f - p)                 (safe iff c <= 0)
    c'    = xi*(v - v_f)
    u_nom = clamp(nominal law, U)                (or an external command, clamped)

and one row ``g_j*u <= h_j`` per plant ``(tau_j, k_j)``: the model in
``hocbf`` mode, the four vertices of the box ``[tau_lo, tau_hi] x [k_lo,
k_hi]`` in ``robust`` mode, the four vertices of the current set's box in
``adaptive`` mode. ``sampling="continuous"`` (section 3):

    (xi*k_j/tau_j) * u <= xi*(v/tau_j + a_f) - k1*xi*(v - v_f) - k0*c

i.e. ``c'' + k1*c' + k0*c <= 0`` with ``c'' = xi*((k_j*u - v)/tau_j - a_f)``,
bilinear in ``(k, 1/tau)``, so its largest value over a box is at a vertex.
``sampling="exact"`` (section 4), with ``H_j = c + tau_j*xi*(v - v_f)`` and
``gamma = 1 - exp(-alpha1*dt)``:

    (xi*k_j) * u <= xi*(v_f + tau_j*a_f) + xi*min(a_f, 0)*dt/2 - (gamma/dt)*H_j

which makes ``c <= 0`` hold at and between samples for the plant ``j``
(affine in ``(tau, k)`` for fixed ``u``: its worst case over a box is a
vertex). With ``invariant="braking"`` (section 4.7) the exact rows are
instead one bound ``u <= u_bar`` (:mod:`safefilter.cruise.braking`, written in
each of the ``m`` rows): "``u`` for one hold, then ``u_min`` for good" keeps
``c <= 0`` for every plant of the box against a front that keeps its speed;
a tick where that cannot be shown (a braking front, ``k*u_min >= v_f``,
overflow) uses the lag rows above and is counted (``BRAKING_FALLBACKS``).
With noise bounds ``w_v, w_p`` every row is tightened to the worst
measured state (section 5). The answer is the projection of ``u_nom`` onto
``{u in U : rows}`` (:func:`safefilter.core.interval.project_interval`).

``adaptive`` (section 6) first cuts its set-membership polygon
(:mod:`safefilter.cruise.estimation`) with the last hold, ``(v_prev, u_prev, v)``,
then uses the set's ``(tau, k)`` box for the rows and its point estimate as
the nominal law's model (certainty equivalence). Once the set is empty the
model is falsified: every tick returns the fallback with ``INVALID_INPUT``
until :func:`reset_model`. A sample that would empty the set is dropped as
an outlier (that tick: the fallback, ``INVALID_INPUT``, the set kept) until
``falsify_after`` of them (none forgotten: ``OUTLIER_MEMORY`` consistent
samples after one forget it) falsify the model.

The nominal law is the PMP unconstrained arc (``open_loop``, ``receding``)
or the first input of the predictive horizon QP (``predictive``:
:func:`safefilter.cruise.prediction.solver.solve`, its work array at
``mem[MEM_SIZE:]``; when that problem is not solved, the ``receding`` arc).

``paper`` reproduces the paper's switching law: the unconstrained arc until
the first tick with ``c >= 0`` (latched until the next arming), then the
constrained arc ``(v_f + tau*a_f)/k``, both clamped to ``U``. After the
latch its single row is the tangency condition the arc solves,
``(xi*k/tau)*u <= xi*(v_f/tau + a_f)`` (``c'' <= 0`` on the constraint
surface ``v = v_f``); when ``U`` forces ``u`` above the arc the row is
violated, the status is ``RELAXED`` and the slack is that violation.

Returned per tick: ``(u, u_nom, status, c, c_dot, slack)``, slack the
largest row violation ``max_j (g_j*u - h_j)_+`` [units of ``c''``, or of
``xi*k*u`` (m/s) for exact rows]. Non-finite measurements:
``INVALID_INPUT``, ``u = u_nom =`` the point of ``U`` nearest zero (a stop
when ``U`` admits it, else the slowest admissible command ``u_min``: every
row is an upper bound on ``u``, so it is the command that closes the gap
least), ``c = c_dot = slack = 0``, and the state untouched (except that the
adaptive mode's sample in progress is dropped).
"""

import math

import numpy as np
from numba import njit, types

from safefilter import _numba as _jit
from safefilter._numba import kernel, kernel_inline
from safefilter.core.interval import project_interval
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED
from safefilter.cruise.estimation import set_membership as _sm
from safefilter.cruise.pmp import _OMEGA_LINEAR, pmp_a0, pmp_plan, pmp_wa_planned, pmp_wa_terms

from safefilter.cruise import braking as _braking
from safefilter.names import INVARIANTS as _INVARIANT_NAMES
from safefilter.names import MODES as _MODE_NAMES
from safefilter.names import NOMINAL_VARIANTS as _NOMINAL_NAMES
from safefilter.names import SAMPLINGS as _SAMPLING_NAMES
from safefilter.cruise.prediction import solver as _horizon_solver
from safefilter.cruise.prediction import work as _horizon_work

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
    mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE] = _sm.new_state(params.dt, params.tau_lo, params.tau_hi, params.k_lo,
                                                              params.k_hi, ESTIMATOR_CAPACITY, params.falsify_after)
    return mem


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


@kernel
def reset_model(mem):
    """Adaptive mode: back to the prior set (what was learned is forgotten, a falsification cleared)."""
    _sm.reset(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])
    mem[PREV_VALID] = 0.0


@kernel_inline
def record(mem, u):
    """The command ``u`` applied after this tick's measurement (adaptive mode: it pairs with the next speed)."""
    mem[PREV_U] = u
    mem[PREV_VALID] = 1.0


@kernel
def model_box(mem):
    """``(tau_lo, tau_hi, k_lo, k_hi)`` the rows use: the current set's box in adaptive mode."""
    if mem[MODE] == MODE_ADAPTIVE:
        return _sm.parameter_box(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])
    return mem[VERTEX_TAU], mem[VERTEX_TAU + 3], mem[VERTEX_K], mem[VERTEX_K + 3]


@kernel
def model_estimate(mem):
    """``(tau, k)`` of the nominal law: the point estimate in adaptive mode, else the model."""
    if mem[MODE] == MODE_ADAPTIVE:
        return _sm.estimate(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])
    return mem[TAU], mem[K]


@kernel
def falsified(mem):
    """Adaptive mode: True once no plant of the prior box explains the measurements."""
    return mem[MODE] == MODE_ADAPTIVE and _sm.is_empty(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])


@kernel_inline
def _clamp(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@kernel_inline
def prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
    """Everything before the projection. Returns ``(valid, u_nom, c, c_dot)``
    and writes the rows ``work[0] = g``, ``work[1] = h``.

    ``valid`` is False for non-finite measurements, or ones so large that
    ``c``, ``c'`` or a row overflows, and for an adaptive sample dropped as an
    outlier (``SAMPLE_REJECTED`` set); then the state is not touched.
    Arms implicitly with the measured ``v`` when not armed.
    """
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
    m = work.shape[1]
    mode = mem[MODE]
    w_v = mem[V_NOISE]
    w_p = mem[P_NOISE]
    tau_lo = tau_hi = k_lo = k_hi = 0.0
    if mode == MODE_ADAPTIVE:
        est = mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE]
        if _sm.is_empty(est):  # falsified: the fallback until reset_model
            return False, 0.0, 0.0, 0.0
        # learn from the last hold before using the set (docs/design.md, section 6); a
        # sample no plant of the set explains is dropped (an outlier) until falsify_after
        # of them falsify the model: either way this tick sends the fallback
        if mem[PREV_VALID] != 0.0:
            if not _sm.update(est, mem[PREV_V], mem[PREV_U], v, w_v):
                return False, 0.0, 0.0, 0.0
            if _sm.last_rejected(est):
                mem[SAMPLE_REJECTED] = 1.0
                return False, 0.0, 0.0, 0.0
        mem[PREV_V] = v
        mem[PREV_VALID] = 0.0  # until record() gives the command of this tick
        tau_lo, tau_hi, k_lo, k_hi = _sm.parameter_box(est)
        tau, k_model = _sm.estimate(est)
        inv_k = 1.0 / k_model
    # one expression for all modes, so a degenerate box reproduces hocbf bit for bit
    base = xi * a_f - mem[K1] * c_dot - mem[K0] * c
    # the braking invariant's row (docs/design.md, section 4.7) is tried on this tick
    braking_invariant = mode != MODE_PAPER and mem[SAMPLING] == SAMPLING_EXACT and mem[INVARIANT] == INVARIANT_BRAKING
    braking = BRAKING_LAG_ROWS  # the row used: a BRAKING_* code
    refine = False  # the braking row's bound is refined up to u_nom once it is known
    c_worst = v_worst = 0.0
    lag_rows = 0.0  # the braking row's chord lag for the plan's rows (> 0 when that row is used)
    if mode == MODE_PAPER:
        # the tangency row the constrained arc solves (c'' = 0 at v = v_f)
        work[0, 0] = mem[ROW_G]
        work[1, 0] = mem[ROW_V] * v_f + xi * a_f
    elif braking_invariant:
        # the braking invariant (docs/design.md, section 4.7): one bound u <= u_bar for every
        # plant of the box from the worst measured state, written in each of the m rows
        if mode != MODE_ADAPTIVE:
            tau_lo, tau_hi = mem[VERTEX_TAU], mem[VERTEX_TAU + 3]
            k_lo, k_hi = mem[VERTEX_K], mem[VERTEX_K + 3]
        u_b = mem[U_MIN]
        w_b = max(k_lo * u_b, k_hi * u_b)
        c_worst = c + xi * w_p
        v_worst = v + w_v
        if (_braking.assumptions_hold(v_f, a_f, w_b) and math.isfinite(c_worst) and math.isfinite(v_worst)
                and tau_lo > 0.0 and tau_hi >= tau_lo and k_hi >= k_lo):
            # the ends of U now; a bisection, if needed, once u_nom is known (below)
            code, u_bar = _braking.screen(c_worst, v_worst, v_f, tau_lo, tau_hi, k_lo, k_hi, mem[DT], xi, u_b,
                                          mem[U_MAX])
            if code != _braking.BOUND_NOT_FINITE and math.isfinite(u_bar):
                braking = BRAKING_BOUND if code == _braking.BOUND_BISECT else code
                refine = code == _braking.BOUND_BISECT
                lag_rows = _braking.chord_lag(v_worst, v_f, tau_hi, w_b)
                for j in range(m):
                    work[0, j] = 1.0
                    work[1, j] = u_bar  # u_min while a refinement is pending: finite, replaced below
    if mem[SAMPLING] == SAMPLING_EXACT and mode != MODE_PAPER and braking == BRAKING_LAG_ROWS:
        # H = c + tau*xi*(v - v_f) over one hold (docs/design.md, section 4):
        # g*u <= xi*(v_f + tau*a_f) + xi*min(a_f, 0)*dt/2 - (gamma/dt)*H_worst
        # (also the braking invariant's fallback, for a tick where its assumptions fail)
        gamma_dt = mem[GAMMA_DT]
        base = xi * v_f + xi * min(a_f, 0.0) * 0.5 * mem[DT] - gamma_dt * (c + xi * w_p)
        slope = xi * (a_f - gamma_dt * (v + w_v - v_f))
        for j in range(m):
            if mode == MODE_ADAPTIVE:
                tau_j = tau_lo if j < 2 else tau_hi
                k_j = k_lo if j % 2 == 0 else k_hi
            else:
                tau_j = mem[VERTEX_TAU + j]
                k_j = mem[VERTEX_K + j]
            work[0, j] = xi * k_j
            work[1, j] = base + tau_j * slope
    elif mode != MODE_PAPER and mem[SAMPLING] != SAMPLING_EXACT:
        for j in range(m):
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
    # Finite but absurd measurements (|v| ~ 1e307) overflow here; an infinite
    # h would read as "row off" to the projection, so they count as invalid,
    # and are rejected before they can arm the filter.
    if not (math.isfinite(base) and math.isfinite(mem[ROW_V] * v) and math.isfinite(c)):
        return False, 0.0, 0.0, 0.0
    for j in range(m):
        if not math.isfinite(work[1, j]):
            return False, 0.0, 0.0, 0.0
    if braking_invariant:
        mem[BRAKING_LAST] = braking
        if braking == BRAKING_LAG_ROWS:
            mem[BRAKING_FALLBACKS] += 1.0
    if mem[ARMED] == 0.0:
        arm(mem, v)
    T_ = mem[T]
    nominal = mem[NOMINAL]
    if use_ext:
        u_star = u_ext
    elif nominal == NOMINAL_OPEN_LOOP:
        w, a = open_loop(mem, s)
        u_star = (mem[V_REF] + w + tau * a) * inv_k
    else:
        u_star = math.nan
        if nominal == NOMINAL_PREDICTIVE:
            # the plan's first input on the model (adaptive: the estimate); NaN when the
            # horizon problem was not solved (RELAXED or INVALID_INPUT, counted in the
            # work array): the PMP law re-planned from the measured v stands in
            # the rows' largest lag (their binding corner while the ego closes in) and, while
            # learning, the width of the gain interval (prediction.horizon: the rows, caution)
            if mode == MODE_ADAPTIVE:
                tau_rows, k_spread = tau_hi, k_hi - k_lo
            else:
                tau_rows, k_spread = mem[VERTEX_TAU], 0.0
                for j in range(1, m):
                    tau_rows = max(tau_rows, mem[VERTEX_TAU + j])
            if lag_rows > 0.0:  # the braking row: the plan's rows on its chord lag (docs/design.md 4.7)
                tau_rows = lag_rows
            u_star, _status = _horizon_solver.solve(mem[MEM_SIZE:], tau, k_model, s, p, v, p_f, v_f, a_f, tau_rows, k_spread)
        if math.isnan(u_star):
            sc = _clamp(s, 0.0, T_)
            a0 = pmp_a0(v - mem[V_REF], T_ - sc, mem[OMEGA], mem[R], mem[H])
            u_star = (v + tau * a0) * inv_k
    # NaN would pass the clamp; +-inf clamps to an end of U
    if math.isnan(u_star):
        u_star = mem[FALLBACK]
    u_nom = _clamp(u_star, mem[U_MIN], mem[U_MAX])
    if refine:
        # the braking row between u_min (shown safe) and u_nom: u_nom itself when it is shown safe
        u_bar = _braking.refine(c_worst, v_worst, v_f, tau_lo, tau_hi, k_lo, k_hi, mem[DT], xi, mem[U_MIN],
                                mem[U_MAX], u_nom)
        for j in range(m):
            work[1, j] = u_bar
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
    if c >= 0.0:
        mem[LATCHED] = 1.0
    slack = work[2]
    slack[0] = 0.0
    if mem[LATCHED] == 0.0:
        return u_nom, OPTIMAL
    arc = (v_f + mem[TAU] * a_f) * mem[INV_K]
    u = _clamp(arc, mem[U_MIN], mem[U_MAX])
    status = OPTIMAL
    if u > arc:
        excess = work[0, 0] * u - work[1, 0]
        slack[0] = excess if excess > 0.0 else 0.0
        status = RELAXED
    return u, status


@kernel_inline
def tick_core(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
    """One tick; see the module docstring. Returns ``(u, u_nom, status, c, c_dot, slack)``."""
    valid, u_nom, c, c_dot = prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext)
    if not valid:
        mem[PREV_VALID] = 0.0  # no sample for the estimator across an invalid tick
        fb = mem[FALLBACK]
        return fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0
    if mem[MODE] == MODE_PAPER:
        u, status = _paper(mem, work, u_nom, c, v_f, a_f)
    else:
        u, status = project_interval(u_nom, mem[U_MIN], mem[U_MAX], work[0], work[1], work[2])
    result = _finish(mem, work, u, status, u_nom, c, c_dot)
    if result[2] != INVALID_INPUT:
        record(mem, result[0])
    return result


# Explicit signatures: the Python wrapper may pass ints or numpy scalars without
# triggering a compilation per argument-type combination in the control loop.
_RESULT = types.Tuple((types.float64, types.float64, types.int64, types.float64, types.float64, types.float64))
_TICK_SIG = _RESULT(types.float64[::1], types.float64[:, ::1], *([types.float64] * 6))


@njit(_TICK_SIG, **_jit.OPTIONS)
def tick(mem, work, s, p, v, p_f, v_f, a_f):
    """One tick with the PMP nominal: ``(u, u_nom, status, c, c_dot, slack)``."""
    return tick_core(mem, work, s, p, v, p_f, v_f, a_f, False, 0.0)


@njit(_TICK_SIG, **_jit.OPTIONS)
def tick_command(mem, work, u_cmd, p, v, p_f, v_f, a_f):
    """One tick filtering an external command ``u_cmd`` (clamped to ``U`` as ``u_nom``).

    In ``paper`` mode ``u_cmd`` replaces the unconstrained arc before the latch.
    """
    return tick_core(mem, work, 0.0, p, v, p_f, v_f, a_f, True, u_cmd)


@kernel
def run_ticks(mem, work, s, p, v, p_f, v_f, a_f, out_u, out_status):
    """Run ``len(s)`` ticks over measurement arrays inside compiled code.

    Writes ``out_u[i]`` and ``out_status[i]`` (int64); returns the largest slack.
    The state in ``mem`` evolves exactly as under repeated :func:`tick` calls.
    """
    worst = 0.0
    for i in range(s.shape[0]):
        u, _u_nom, status, _c, _c_dot, slack = tick_core(mem, work, s[i], p[i], v[i], p_f[i], v_f[i], a_f[i],
                                                         False, 0.0)
        out_u[i] = u
        out_status[i] = status
        if slack > worst:
            worst = slack
    return worst
