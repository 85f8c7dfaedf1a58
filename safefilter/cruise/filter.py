"""The cruise-control safety filter.

::

    from safefilter import CruiseFilter, PAPER
    f = CruiseFilter(PAPER.params, mode="hocbf", backend="numba")
    f.reset(v0=0.5)                        # arm: s = 0 from here
    r = f.step(s, p, v, p_f, v_f, a_f)     # StepResult(u, u_nom, status, c, c_dot, slack)

Per tick the filter computes the nominal command ``u_nom`` (the PMP
unconstrained arc of :mod:`safefilter.cruise.pmp`, or with ``nominal="predictive"``
the first input of a horizon QP, :mod:`safefilter.cruise.prediction`; clamped to
``U = [u_min, u_max]``) and returns the closest admissible command that keeps the HOCBF condition

    c'' + k1*c' + k0*c <= 0,   c = delta - xi*(p_f - p),   k1 = alpha1 + alpha2,  k0 = alpha1*alpha2

under the model ``v' = (k*u - v)/tau``; one row per vertex of the plant box
in ``robust`` mode; one row per vertex of the box of the plants consistent
with the measurements so far in ``adaptive`` mode; the paper's switching law
in ``paper`` mode. ``CruiseParams.sampling="exact"`` replaces the
continuous-time condition by rows on the exact zero-order-hold map that keep
``c <= 0`` at and between samples for every plant of the box; with
``invariant="braking"`` they keep the larger set from which holding
``u_min`` keeps ``c <= 0`` against a front that keeps its speed
(``braking_fallbacks`` counts the ticks that used the lag rows instead). The rows are in
:mod:`safefilter.cruise.tick`, the math and its proofs in
docs/design.md.

``adaptive`` mode (docs/design.md, section 6) learns: each tick it cuts the
set of plants ``(tau, k)`` of the prior box ``tau_lo..k_hi`` with the last
hold (the measured speeds and the command applied), so the rows tighten as
the set shrinks and the nominal law uses the set's point estimate.
``parameter_box()`` is the current box; ``model_falsified`` becomes True when
no plant of the prior box explains the measurements (within
``v_noise_bound``): every tick then returns the fallback with
``INVALID_INPUT`` until ``reset_model()``; a single sample no plant of the
set explains is dropped as an outlier (that tick: the fallback,
``INVALID_INPUT``; counted in ``rejected_samples``) until
``falsify_after`` of them falsify the model (100 consistent samples after
one forget it). With ``falsify_recovery="relearn"`` a falsification instead
restarts the set from the prior box with a larger disturbance bound
(``model_recoveries``, ``v_disturbance_bound``, ``v_disturbance_needed``;
docs/design.md 6.4). ``reset(v0)`` re-arms and keeps
what was learned. The command applied is taken to be the returned ``u``; call
``record_applied(u)`` after a tick when the robot applied something else.

Status codes (``safefilter.core``): ``OPTIMAL`` (0) the exact projection;
``RELAXED`` (1) no admissible command satisfies the rows (e.g. the paper's
numbers: ``k_hat*u_min = 0.14 > v_f = 0.1``), the least-violating one is
returned and ``slack`` is the largest violation; ``INVALID_INPUT`` (2) a
non-finite measurement: ``u`` is the point of ``U`` nearest zero (a stop
when admissible, else ``u_min``, the command that closes the gap least),
``c = c_dot = slack = 0``, and the filter's state (arming time plan, paper
latch) is kept, so the next valid tick continues normally. ``step`` never
raises and never returns NaN.

``s`` is the time [s] since arming; it is clipped to ``[0, T]`` (past ``T``
the nominal law holds its value at ``T``). ``step`` before ``reset`` arms the
filter implicitly with the measured ``v`` as ``v(0)`` (the safety rows do not
depend on the plan, so the filter is safe from its first tick).

Backends: ``numba`` runs the whole tick in one compiled call (~0.75 us from
Python); ``osqp`` computes the same rows and solves the projection with the
persistent OSQP workspace of :class:`safefilter.qp.OsqpProjector` (a
cross-check, ~100 us per tick measured here); it may also report
``safefilter.qp.INACCURATE`` (3) when OSQP's point misses a row by more than
1e-9 relative (``u`` is then OSQP's point clipped to ``U``: do not trust the
rows). ``paper`` mode has no QP and runs the compiled tick under both backends.
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import numpy as np

from safefilter.cruise import family as _family
from safefilter.cruise import real_rows as _real_rows
from safefilter.cruise import tick as _ck
from safefilter.cruise.estimation import set_membership as _sm
from safefilter.cruise.prediction import work as _horizon_work
from safefilter.names import BACKENDS, INVALID_INPUT, MODES, OPTIMAL, RELAXED
from safefilter.cruise.params import CruiseParams
from safefilter.cruise.presets import warn_unsafe_mode

__all__ = ["BACKENDS", "MODES", "CruiseFilter", "StepResult", "OPTIMAL", "RELAXED", "INVALID_INPUT"]


class StepResult(NamedTuple):
    """One tick of the filter.

    ``u`` [m/s]: the safe command. ``u_nom``: the nominal command (clamped to ``U``).
    ``status``: ``OPTIMAL``, ``RELAXED`` or ``INVALID_INPUT``.
    ``c`` [m]: ``delta - xi*(p_f - p)`` (safe iff ``<= 0``); ``c_dot = xi*(v - v_f)``.
    ``slack``: the largest row violation ``max_j (g_j*u - h_j)_+`` (0 when all rows hold).
    """

    u: float
    u_nom: float
    status: int
    c: float
    c_dot: float
    slack: float


_make = StepResult._make

_AGE = _ck.MEASUREMENT_AGE


def _real_number(x) -> float:
    """``x`` as a float when it is a real number (Python or numpy), else NaN (invalid input)."""
    return float(x) if isinstance(x, numbers.Real) and not isinstance(x, bool) else math.nan


_REAL_ROW_NAMES = {_real_rows.REAL_OK: "bound", _real_rows.REAL_START: "outside", _real_rows.REAL_NO_STOP: "no stop",
                   _real_rows.REAL_STALE: "stale"}


def _all_real(*values) -> bool:
    """Whether every value is a real number (Python or numpy), i.e. a valid argument type."""
    return all(isinstance(x, numbers.Real) for x in values)


class CruiseFilter:
    """Safety filter for the ego robot following a front robot.

    ``params``: a :class:`~safefilter.cruise.params.CruiseParams` (the controller's
    model, cost, constraint, ``U``, HOCBF gains, nominal variant and robust box).
    ``mode``: ``"hocbf"`` (default), ``"robust"``, ``"adaptive"`` or ``"paper"``.
    ``backend``: ``"numba"`` (default) or ``"osqp"``.
    """

    def __init__(self, params: CruiseParams, mode: str = "hocbf", backend: str = "numba"):
        if not isinstance(params, CruiseParams):
            raise ValueError(f"params must be a CruiseParams, got {type(params).__name__}")
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        warn_unsafe_mode(params, mode)  # adaptive without exact rows: UnsafeModeWarning (docs/presets.md)
        if params.real_rows and mode == "paper":
            raise ValueError("front_decel_max must be 0 in mode 'paper' (the paper's law has no rows to add "
                             "the real robot's row to), got front_decel_max=" + repr(params.front_decel_max))
        self.params = params
        self.mode = mode
        self._real_rows = params.real_rows
        self.backend = backend
        code = _ck.MODES[mode]
        m = _ck.rows_of(code)
        self._mem = _ck.make_mem(params, code)
        self._work = np.zeros((3, m))
        self._family = _family.of_params(params, mode)
        self._qp = None
        if backend == "numba" or mode == "paper":
            # compiled here (or loaded from the cache), never in the control loop; the tick of
            # filter_command on its first call (most users never call it; the node warms it up)
            self._family.ready()
            self._tick = self._family.tick
            self._tick_command = None
        else:
            from safefilter.qp import OsqpProjector

            self._family.ready_prepare()
            self._qp = OsqpProjector(1, m)
            self._u_nom = np.zeros(1)
            self._lb = np.full(1, params.u_min)
            self._ub = np.full(1, params.u_max)
            self._G = self._work[0].reshape(m, 1)  # a view: prepare() writes the rows in place
            self._h = self._work[1]

    @property
    def armed(self) -> bool:
        """True once ``reset`` (or a first ``step``) has armed the filter."""
        return self._mem[_ck.ARMED] != 0.0

    @property
    def latched(self) -> bool:
        """``paper`` mode: True once ``c >= 0`` has been seen since arming."""
        return self._mem[_ck.LATCHED] != 0.0

    @property
    def horizon_fallbacks(self) -> int:
        """``nominal="predictive"``: ticks whose horizon QP was not solved (``RELAXED``,
        or ``INVALID_INPUT`` for a degenerate model) and used the PMP law instead, since
        construction (0 for the other nominal laws)."""
        if self.params.nominal != "predictive":
            return 0
        return int(self._mem[_ck.MEM_SIZE + _horizon_work.RELAXED_COUNT])

    @property
    def braking_fallbacks(self) -> int:
        """``invariant="braking"``: valid ticks whose rows were the lag rows of ``invariant="lag"``
        because an assumption of the braking invariant failed at that tick (a braking front,
        ``k*u_min >= v_f`` for a plant of the box, values too large to evaluate), since
        construction (0 otherwise; docs/design.md, section 4.7)."""
        return int(self._mem[_ck.BRAKING_FALLBACKS])

    @property
    def braking_row(self) -> str:
        """``invariant="braking"``: the last valid tick's row: ``"bound"`` (the braking bound),
        ``"backup"`` (not even ``u_min`` shown to stay in the invariant: ``u_min``, ``RELAXED``
        with the excess [m] as slack) or ``"lag"`` (the fallback to the lag rows)."""
        return {_ck.BRAKING_BOUND: "bound", _ck.BRAKING_BACKUP: "backup"}.get(int(self._mem[_ck.BRAKING_LAST]), "lag")

    @property
    def real_row(self) -> str:
        """The real robot's row (``front_decel_max > 0``, docs/design.md section 10) at the last tick:
        ``"bound"`` (its bound ``u <= h`` in every row), ``"outside"`` (not even the start of the
        trajectory, fixed by the commands already sent, shown safe: ``u_min``, ``RELAXED``),
        ``"no stop"`` (``u_min > 0``: no command is safe behind a front that may stop: ``u_min``,
        ``RELAXED``), ``"stale"`` (the odometry's age was negative, above ``odom_latency_max`` or NaN:
        the fallback, ``INVALID_INPUT``), ``"off"`` (the rows off, or no tick yet)."""
        if not self.params.real_rows:
            return "off"
        return _REAL_ROW_NAMES.get(int(self._mem[_ck.REAL_LAST]), "off")

    @property
    def v0(self) -> float:
        """``v(0)`` of the open-loop plan (NaN before arming)."""
        return float(self._mem[_ck.W0] + self.params.v_ref) if self.armed else math.nan

    def reset(self, v0: float) -> None:
        """Arm at ``s = 0``: plan the open-loop law from ``v0`` [m/s]; clear the paper latch."""
        v0 = float(v0)
        if not math.isfinite(v0):
            raise ValueError(f"v0 must be finite, got {v0!r}")
        _ck.arm(self._mem, v0)
        if self.params.real_rows:
            _ck.rearm_real(self._mem)

    def parameter_box(self) -> tuple[float, float, float, float]:
        """``(tau_lo, tau_hi, k_lo, k_hi)`` of the plants the rows are safe for: in
        ``adaptive`` mode the box of the current set (NaN once falsified), in
        ``robust`` mode the configured box, otherwise the model (a degenerate box)."""
        return tuple(float(x) for x in _ck.model_box(self._mem))

    @property
    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(g, h)``: copies of the rows ``g_j*u <= h_j`` of the last valid tick (not defined after an
        ``INVALID_INPUT`` tick): one per corner of ``parameter_box()`` in ``robust`` and ``adaptive``
        mode (in no promised order), the model's in ``hocbf``, the tangency row in ``paper``; with
        ``invariant="braking"`` the bound ``u <= u_bar`` in every row unless it fell back to the lag
        rows; with the real robot's row (``front_decel_max > 0``) its bound ``h`` folded into each,
        ``h_j <- min(h_j, g_j*h)`` (docs/design.md, sections 3 to 5 and 10)."""
        return self._work[0].copy(), self._work[1].copy()

    def model_estimate(self) -> tuple[float, float]:
        """``(tau, k)`` the nominal law uses: the point estimate in ``adaptive`` mode, else the model."""
        return tuple(float(x) for x in _ck.model_estimate(self._mem))

    @property
    def model_falsified(self) -> bool:
        """``adaptive`` mode: True once no plant of the prior box explains the measurements."""
        return bool(_ck.falsified(self._mem))

    @property
    def rejected_samples(self) -> int:
        """``adaptive`` mode: samples dropped as outliers (no plant of the set explained them)
        since the last ``reset_model()``; 0 in the other modes."""
        if self._mem[_ck.MODE] != _ck.MODE_ADAPTIVE:
            return 0
        return _sm.rejected(self._estimator())

    def _estimator(self) -> np.ndarray:
        return self._mem[_ck.ESTIMATOR:_ck.ESTIMATOR + _ck.ESTIMATOR_SIZE]

    # --- the disturbance bound and the falsification recovery (docs/design.md 6.4) ---
    @property
    def model_recoveries(self) -> int:
        """``adaptive`` mode, ``falsify_recovery="relearn"``: falsifications recovered from (the set
        restarted from the prior box with a larger disturbance bound) since construction; 0 otherwise."""
        if self._mem[_ck.MODE] != _ck.MODE_ADAPTIVE:
            return 0
        return _sm.recoveries(self._estimator())

    @property
    def v_disturbance_bound(self) -> float:
        """``adaptive`` mode: the disturbance bound [m/s per hold] the set uses now
        (``params.v_disturbance_bound`` until a recovery enlarges it); 0.0 in the other modes."""
        if self._mem[_ck.MODE] != _ck.MODE_ADAPTIVE:
            return 0.0
        return _sm.disturbance(self._estimator())

    @property
    def v_disturbance_needed(self) -> float:
        """``adaptive`` mode: at the last falsification (recovered from or not), the disturbance bound
        [m/s per hold] with which a plant of the set explained every sample since the set last
        restarted: what would have covered the data (0.0 before any falsification)."""
        if self._mem[_ck.MODE] != _ck.MODE_ADAPTIVE:
            return 0.0
        return _sm.disturbance_needed(self._estimator())
    # --- end of the disturbance block ---

    @property
    def learned_samples(self) -> int:
        """``adaptive`` mode: samples the set was cut with since it last (re)started; 0 otherwise."""
        if self._mem[_ck.MODE] != _ck.MODE_ADAPTIVE:
            return 0
        return _sm.n_samples(self._estimator())

    @property
    def skipped_samples(self) -> int:
        """``adaptive`` mode with the real robot's rows: samples not taken since construction because
        the two ticks' odometry ages differed (its stamps not ``dt`` apart, e.g. odometry at a rate of
        its own; docs/design.md 6.1); 0 otherwise."""
        if self._mem[_ck.MODE] != _ck.MODE_ADAPTIVE or not self.params.real_rows:
            return 0
        return int(self._mem[_ck.AGE_SKIPS])

    @property
    def sample_rejected(self) -> bool:
        """``adaptive`` mode: True when the last tick dropped its sample as an outlier (and
        sent the fallback); the model is not falsified (yet)."""
        return self._mem[_ck.SAMPLE_REJECTED] != 0.0

    def reset_model(self) -> None:
        """``adaptive`` mode: forget what was learned, back to the prior box and the configured
        disturbance bound (clears a falsification; ``model_recoveries`` is kept)."""
        _ck.reset_model(self._mem)

    def record_applied(self, u: float) -> None:
        """The command actually applied over the hold after the last tick, when it was not
        the returned ``u`` (``adaptive`` mode learns from it). Non-finite: the sample is dropped."""
        u = float(u)
        if math.isfinite(u):
            _ck.record(self._mem, u)
        else:
            self._mem[_ck.PREV_VALID] = 0.0
        if self.params.real_rows:
            # the real row predicts with the commands in force: the worst of U when not known
            self._mem[_ck.REAL_U + int(self._mem[_ck.REAL_HEAD])] = u if math.isfinite(u) else self.params.u_max

    def step(self, s, p, v, p_f, v_f, a_f, age=0.0) -> StepResult:
        """One tick: time ``s`` [s] since arming, ego ``p`` [m], ``v`` [m/s],
        front ``p_f`` [m], ``v_f`` [m/s], ``a_f`` [m/s^2]. Never raises on values.

        ``age`` [s]: how old the odometry ``p, v`` is (the tick's time minus its stamp; with the real
        robot's rows, ``front_decel_max > 0``): the row predicts from it with the commands in force
        since. Negative (a stamp in the future), above ``odom_latency_max`` or NaN: the fallback,
        ``INVALID_INPUT``, ``real_row == "stale"``. Without the real rows only 0 is valid."""
        if self._real_rows:
            self._mem[_AGE] = age if type(age) is float else _real_number(age)
        elif (age if type(age) is float else _real_number(age)) != 0.0:
            p = math.nan  # an age is understood only by the real rows: invalid input (an array too)
        if self._qp is None:
            try:
                return _make(self._tick(self._mem, self._work, s, p, v, p_f, v_f, a_f))
            except TypeError:
                # the compiled signature refuses a non-number (None, a string): the same answer
                # as NaN; with numbers only, the TypeError is a bug and must not be hidden
                if _all_real(s, p, v, p_f, v_f, a_f):
                    raise
                return self._invalid()
        return self._step_osqp(s, p, v, p_f, v_f, a_f, False, 0.0)

    def filter_command(self, u_cmd, p, v, p_f, v_f, a_f, age=0.0) -> StepResult:
        """Filter an external nominal command ``u_cmd`` (clamped to ``U``) instead of the PMP law
        (``age``: as in :meth:`step`).

        Its compiled tick is compiled (or loaded from the cache) on the first call, announced
        on stderr: call it once before a control loop that needs it (the node does)."""
        if self._real_rows:
            self._mem[_AGE] = age if type(age) is float else _real_number(age)
        elif (age if type(age) is float else _real_number(age)) != 0.0:
            p = math.nan  # an age is understood only by the real rows: invalid input (an array too)
        if self._qp is None:
            if self._tick_command is None:
                self._tick_command = self._family.ready_command().tick_command
            try:
                return _make(self._tick_command(self._mem, self._work, u_cmd, p, v, p_f, v_f, a_f))
            except TypeError:
                if _all_real(u_cmd, p, v, p_f, v_f, a_f):
                    raise
                return self._invalid()
        return self._step_osqp(0.0, p, v, p_f, v_f, a_f, True, u_cmd)

    def _invalid(self) -> StepResult:
        fb = float(self._mem[_ck.FALLBACK])
        self._sent(fb, False)
        return StepResult(fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0)

    def _sent(self, u, valid) -> None:
        """The real row's history, where the compiled tick did not write it (the OSQP backend, a
        refused argument type)."""
        if self.params.real_rows:
            _real_rows.sent(self._mem, u, valid)

    def _step_osqp(self, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
        raw = (s, p, v, p_f, v_f, a_f, u_ext)
        try:
            # strings are not measurements (the numba backend rejects them too)
            args = tuple(math.nan if isinstance(x, (str, bytes)) else float(x) for x in raw)
        except (TypeError, ValueError):
            args = (math.nan,) * 7
        valid, u_nom, c, c_dot = self._family.prepare(self._mem, self._work, *args[:6], use_ext, args[6])
        fb = float(self._mem[_ck.FALLBACK])
        if not valid:
            self._mem[_ck.PREV_VALID] = 0.0
            self._sent(fb, False)
            return StepResult(fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0)
        self._u_nom[0] = u_nom
        u, status, slack = self._qp.solve(self._u_nom, self._lb, self._ub, self._G, self._h)
        u = float(np.asarray(u).reshape(-1)[0])
        if status == INVALID_INPUT or not math.isfinite(u):
            self._mem[_ck.PREV_VALID] = 0.0
            self._sent(fb, False)
            return StepResult(fb, fb, INVALID_INPUT, 0.0, 0.0, 0.0)
        _ck.record(self._mem, u)
        self._sent(u, True)
        worst = float(np.max(slack)) if np.size(slack) else 0.0
        return StepResult(u, u_nom, int(status), c, c_dot, max(worst, 0.0))
