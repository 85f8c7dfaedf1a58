"""The compiled cruise-control tick: nominal PMP law, HOCBF rows, projection, in one call.

State and configuration live in one float64 array ``mem`` (layout below,
built by :func:`make_mem`) and the rows in a ``(3, m)`` work array
``work = [g; h; slack]``, so a tick allocates nothing and the Python wrapper
passes two arrays and the six measurements.

Per tick, with the measured ``p, v`` and front ``p_f, v_f, a_f``:

    c     = delta - xi*(p_f - p)                 (safe iff c <= 0)
    c'    = xi*(v - v_f)
    u_nom = clamp(PMP unconstrained arc, U)      (or an external command, clamped)
    row j:  (xi*k_j/tau_j) * u <= xi*(v/tau_j + a_f) - k1*xi*(v - v_f) - k0*c

i.e. ``c'' + k1*c' + k0*c <= 0`` with ``c'' = xi*((k_j*u - v)/tau_j - a_f)``.
``hocbf`` has one row (the model ``tau, k``), ``robust`` one per vertex of the
box ``[tau_lo, tau_hi] x [k_lo, k_hi]``: ``c''`` is bilinear in
``(k, 1/tau)``, so its largest value over the box is at a vertex and four rows
make the input safe for every plant in the box. The answer is the projection
of ``u_nom`` onto ``{u in U : rows}`` (:func:`safefilter.core.kernels.project_interval`).

``paper`` reproduces the paper's switching law: the unconstrained arc until
the first tick with ``c >= 0`` (latched until the next arming), then the
constrained arc ``(v_f + tau*a_f)/k``, both clamped to ``U``. After the
latch its single row is the tangency condition the arc solves,
``(xi*k/tau)*u <= xi*(v_f/tau + a_f)`` (``c'' <= 0`` on the constraint
surface ``v = v_f``); when ``U`` forces ``u`` above the arc the row is
violated, the status is ``RELAXED`` and the slack is that violation.

Returned per tick: ``(u, u_nom, status, c, c_dot, slack)``, slack the
largest row violation ``max_j (g_j*u - h_j)_+`` [units of ``c''``].
Non-finite measurements: ``INVALID_INPUT``, ``u = u_nom =`` the point of
``U`` nearest zero (a stop when ``U`` admits it, else the slowest admissible
command ``u_min``: ``c''`` increases with ``u``, so it is the command that
closes the gap least), ``c = c_dot = slack = 0``, and the state untouched.
"""

import math

import numpy as np
from numba import njit, types

from safefilter.core.kernels import INVALID_INPUT, OPTIMAL, RELAXED, project_interval
from safefilter.pmp import pmp_a0, pmp_plan, pmp_wa_planned

from safefilter.names import MODES as _MODE_NAMES

MODE_PAPER = 0
MODE_HOCBF = 1
MODE_ROBUST = 2
#: The compiled code of each mode of :data:`safefilter.names.MODES`.
MODES = {"paper": MODE_PAPER, "hocbf": MODE_HOCBF, "robust": MODE_ROBUST}
assert set(MODES) == set(_MODE_NAMES), "every mode of safefilter.names.MODES needs a compiled code"

NOMINAL_OPEN_LOOP = 0
NOMINAL_RECEDING = 1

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
    ("NOMINAL", 1, "NOMINAL_OPEN_LOOP or NOMINAL_RECEDING"),
    ("MODE", 1, "MODE_PAPER, MODE_HOCBF or MODE_ROBUST"),
    ("FALLBACK", 1, "the point of U nearest 0"),
    ("VERTEX_TAU", 4, "tau of each robust vertex"),
    ("VERTEX_K", 4, "k of each robust vertex"),
    ("PLAN", 4, "pmp_plan(T, omega, r, h), so a tick evaluates two exponentials"),
    ("ROW_G", 4, "xi*k_j/tau_j, the (constant) row normals"),
    ("ROW_V", 4, "xi/tau_j, the coefficient of v in h_j"),
    ("INV_K", 1, "1/k"),
)
STATE_LAYOUT = (
    ("ARMED", 1, "1.0 once armed"),
    ("W0", 1, "v(0) - v_ref of the open-loop plan"),
    ("LATCHED", 1, "paper mode: 1.0 after the first tick with c >= 0"),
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
    return 4 if mode == MODE_ROBUST else 1


def make_mem(params, mode):
    """The ``mem`` array for :class:`~safefilter.params.CruiseParams` ``params``, unarmed."""
    mem = np.zeros(MEM_SIZE)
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
    mem[NOMINAL] = NOMINAL_RECEDING if params.nominal == "receding" else NOMINAL_OPEN_LOOP
    mem[MODE] = mode
    mem[FALLBACK] = min(max(0.0, params.u_min), params.u_max)
    taus = (params.tau_lo, params.tau_lo, params.tau_hi, params.tau_hi)
    ks = (params.k_lo, params.k_hi, params.k_lo, params.k_hi)
    for j in range(4):
        mem[VERTEX_TAU + j] = taus[j]
        mem[VERTEX_K + j] = ks[j]
    mem[PLAN:PLAN + 4] = pmp_plan(params.T, mem[OMEGA], params.r, params.h)
    # the divisions are done once here, not per tick; row 0 is the model's row
    # in hocbf and paper mode
    if mode != MODE_ROBUST:
        taus, ks = (params.tau,) * 4, (params.k,) * 4
    for j in range(4):
        mem[ROW_G + j] = params.xi * ks[j] / taus[j]
        mem[ROW_V + j] = params.xi / taus[j]
    mem[INV_K] = 1.0 / params.k
    return mem


@njit(cache=True, nogil=True)
def arm(mem, v0):
    """Arm at ``s = 0``: plan the open-loop law from ``v0``, clear the paper latch."""
    mem[ARMED] = 1.0
    mem[W0] = v0 - mem[V_REF]
    mem[LATCHED] = 0.0


@njit(cache=True, nogil=True, inline="always")
def _clamp(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, nogil=True, inline="always")
def prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
    """Everything before the projection. Returns ``(valid, u_nom, c, c_dot)``
    and writes the rows ``work[0] = g``, ``work[1] = h``.

    ``valid`` is False for non-finite measurements, or ones so large that
    ``c``, ``c'`` or a row overflows; then the state is not touched.
    Arms implicitly with the measured ``v`` when not armed.
    """
    if not (math.isfinite(s) and math.isfinite(p) and math.isfinite(v) and math.isfinite(p_f)
            and math.isfinite(v_f) and math.isfinite(a_f)):
        return False, 0.0, 0.0, 0.0
    if use_ext and not math.isfinite(u_ext):
        return False, 0.0, 0.0, 0.0
    tau = mem[TAU]
    xi = mem[XI]
    c = mem[DELTA] - xi * (p_f - p)
    c_dot = xi * (v - v_f)
    m = work.shape[1]
    # one expression for all modes, so a degenerate box reproduces hocbf bit for bit
    base = xi * a_f - mem[K1] * c_dot - mem[K0] * c
    if mem[MODE] == MODE_PAPER:
        # the tangency row the constrained arc solves (c'' = 0 at v = v_f)
        work[0, 0] = mem[ROW_G]
        work[1, 0] = mem[ROW_V] * v_f + xi * a_f
    else:
        for j in range(m):
            work[0, j] = mem[ROW_G + j]
            work[1, j] = mem[ROW_V + j] * v + base
    # Finite but absurd measurements (|v| ~ 1e307) overflow here; an infinite
    # h would read as "row off" to the projection, so they count as invalid,
    # and are rejected before they can arm the filter.
    if not (math.isfinite(base) and math.isfinite(mem[ROW_V] * v)):
        return False, 0.0, 0.0, 0.0
    for j in range(m):
        if not math.isfinite(work[1, j]):
            return False, 0.0, 0.0, 0.0
    if mem[ARMED] == 0.0:
        arm(mem, v)
    T_ = mem[T]
    if use_ext:
        u_star = u_ext
    elif mem[NOMINAL] == NOMINAL_RECEDING:
        sc = _clamp(s, 0.0, T_)
        a0 = pmp_a0(v - mem[V_REF], T_ - sc, mem[OMEGA], mem[R], mem[H])
        u_star = (v + tau * a0) * mem[INV_K]
    else:
        w, a = pmp_wa_planned(mem[W0], s, T_, mem[OMEGA], mem[PLAN], mem[PLAN + 1], mem[PLAN + 2],
                              mem[PLAN + 3])
        u_star = (mem[V_REF] + w + tau * a) * mem[INV_K]
    # NaN would pass the clamp; +-inf clamps to an end of U
    if math.isnan(u_star):
        u_star = mem[FALLBACK]
    u_nom = _clamp(u_star, mem[U_MIN], mem[U_MAX])
    return True, u_nom, c, c_dot


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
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


@njit(cache=True, nogil=True, inline="always")
def tick_core(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
    """One tick; see the module docstring. Returns ``(u, u_nom, status, c, c_dot, slack)``."""
    valid, u_nom, c, c_dot = prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext)
    if not valid:
        fb = mem[FALLBACK]
        return fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0
    if mem[MODE] == MODE_PAPER:
        u, status = _paper(mem, work, u_nom, c, v_f, a_f)
    else:
        u, status = project_interval(u_nom, mem[U_MIN], mem[U_MAX], work[0], work[1], work[2])
    return _finish(mem, work, u, status, u_nom, c, c_dot)


# Explicit signatures: the Python wrapper may pass ints or numpy scalars without
# triggering a compilation per argument-type combination in the control loop.
_RESULT = types.Tuple((types.float64, types.float64, types.int64, types.float64, types.float64, types.float64))
_TICK_SIG = _RESULT(types.float64[::1], types.float64[:, ::1], *([types.float64] * 6))


@njit(_TICK_SIG, cache=True, nogil=True)
def tick(mem, work, s, p, v, p_f, v_f, a_f):
    """One tick with the PMP nominal: ``(u, u_nom, status, c, c_dot, slack)``."""
    return tick_core(mem, work, s, p, v, p_f, v_f, a_f, False, 0.0)


@njit(_TICK_SIG, cache=True, nogil=True)
def tick_command(mem, work, u_cmd, p, v, p_f, v_f, a_f):
    """One tick filtering an external command ``u_cmd`` (clamped to ``U`` as ``u_nom``).

    In ``paper`` mode ``u_cmd`` replaces the unconstrained arc before the latch.
    """
    return tick_core(mem, work, 0.0, p, v, p_f, v_f, a_f, True, u_cmd)


@njit(cache=True, nogil=True)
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
