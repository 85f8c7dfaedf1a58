"""One compiled tick per configuration family, compiled on first use and cached.

A family is what the compiled code of a tick depends on: the mode, the rows
(continuous, exact, exact with the braking invariant) and the nominal law. Its
entry points are closures over those codes (ints and bools only, so that numba's
cache key, which includes the closure's cell contents, is the same in every
process); numba prunes the branches on them before it inlines the stages of
:mod:`safefilter.cruise.tick`, so a family compiles only the stages it runs (``paper``
never compiles the estimator or the horizon QP). The heavy pieces (the estimator's
update, the braking bound) stay separate kernels every family links; the horizon QP is a C
function the predictive ticks call through a pointer (:mod:`safefilter.cruise.prediction.entry`),
on a first compilation compiled in a second process while the tick compiles here.
Before a first compilation one line goes to stderr. docs/architecture.md.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

from numba import njit, types

from safefilter import _numba as _jit
from safefilter._numba import cache as _numba_cache
from safefilter.cruise import braking as _braking
from safefilter.cruise import memory as _memory
from safefilter.cruise.estimation import set_membership as _sm
from safefilter.cruise.memory import (
    INVARIANT_BRAKING,
    INVARIANT_LAG,
    INVARIANTS,
    MODE_ADAPTIVE,
    MODE_PAPER,
    MODES,
    NOMINAL_OPEN_LOOP,
    NOMINAL_PREDICTIVE,
    NOMINALS,
    SAMPLING_CONTINUOUS,
    SAMPLING_EXACT,
    SAMPLINGS,
)
from safefilter.cruise.prediction import entry as _horizon_entry
from safefilter.cruise.tick import prepare, tick_core

# Explicit signatures: the Python wrapper may pass ints or numpy scalars without
# triggering a compilation per argument-type combination in the control loop.
_RESULT = types.Tuple((types.float64, types.float64, types.int64, types.float64, types.float64, types.float64))
TICK_SIGNATURE = _RESULT(types.float64[::1], types.float64[:, ::1], *([types.float64] * 6))
PREPARE_SIGNATURE = types.Tuple((types.boolean, types.float64, types.float64, types.float64))(
    types.float64[::1], types.float64[:, ::1], *([types.float64] * 6), types.boolean, types.float64)

#: Seconds of a first compilation (CPU seconds measured by bench/first_compile.py): an entry
#: point of a family (tick, command tick), and the separate kernels it links when they are not
#: cached yet (the notice's estimate; tests/compile_ahead.py balances its shares by them).
SECONDS_ENTRY = 3
SECONDS_ADAPTIVE = 3
SECONDS_BRAKING = 3
SECONDS_HORIZON = 10


def _build(mode, exact_lag, continuous, braking_invariant, nominal, real_rows):
    """The family's compiled entry points (not compiled yet): tick, tick_command, run_ticks, prepare."""

    def tick(mem, work, s, p, v, p_f, v_f, a_f):
        return tick_core(mem, work, s, p, v, p_f, v_f, a_f, False, 0.0, mode, exact_lag, continuous,
                         braking_invariant, nominal, real_rows)

    def tick_command(mem, work, u_cmd, p, v, p_f, v_f, a_f):
        return tick_core(mem, work, 0.0, p, v, p_f, v_f, a_f, True, u_cmd, mode, exact_lag, continuous,
                         braking_invariant, nominal, real_rows)

    def run_ticks(mem, work, s, p, v, p_f, v_f, a_f, out_u, out_status):
        worst = 0.0
        for i in range(s.shape[0]):
            u, _u_nom, status, _c, _c_dot, slack = tick_core(mem, work, s[i], p[i], v[i], p_f[i], v_f[i], a_f[i],
                                                             False, 0.0, mode, exact_lag, continuous,
                                                             braking_invariant, nominal, real_rows)
            out_u[i] = u
            out_status[i] = status
            if slack > worst:
                worst = slack
        return worst

    def prepare_rows(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
        return prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext, mode, exact_lag, continuous,
                       braking_invariant, nominal, real_rows)

    return tuple(njit(**_jit.OPTIONS)(f) for f in (tick, tick_command, run_ticks, prepare_rows))


def _cached(dispatcher, signature=None) -> bool:
    """Whether numba's cache holds ``dispatcher`` for ``signature`` (any signature: None)."""
    return _numba_cache.holds(getattr(dispatcher, "_cache", None), signature, dispatcher.targetctx.codegen())


def _cache_dir(dispatcher) -> str:
    return str(getattr(getattr(dispatcher, "_cache", None), "_cache_path", "memory"))


def _say(line):
    sys.stderr.write(f"safefilter: {line}\n")
    sys.stderr.flush()


class _Heartbeat:
    """While a compilation runs: a line on stderr every ``PERIOD`` s, so a long one is never silent
    (numba compiles in Python and in LLVM calls that release the GIL, so the thread gets its turn)."""

    PERIOD = 20.0

    def __enter__(self):
        self._done = threading.Event()
        self._start = time.monotonic()
        self._thread = threading.Thread(target=self._beat, daemon=True)
        self._thread.start()
        return self

    def _beat(self):
        while not self._done.wait(self.PERIOD):
            _say(f"still compiling ({time.monotonic() - self._start:.0f} s)")

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()
        return False


class Family:
    """The compiled entry points of one configuration family (see the module docstring)."""

    def __init__(self, mode, sampling, invariant, nominal, real_rows=False):
        self.mode, self.sampling, self.invariant, self.nominal = mode, sampling, invariant, nominal
        self.real_rows = bool(real_rows)  # the real robot's row (safefilter.cruise.real_rows)
        exact_lag = mode != MODE_PAPER and sampling == SAMPLING_EXACT
        continuous = mode != MODE_PAPER and sampling == SAMPLING_CONTINUOUS
        self.braking_invariant = exact_lag and invariant == INVARIANT_BRAKING
        self._tick, self._tick_command, self._run_ticks, self._prepare = _build(
            mode, exact_lag, continuous, self.braking_invariant, nominal, self.real_rows)
        self.tick = self.tick_command = None

    @property
    def name(self) -> str:
        """e.g. ``hocbf``, ``robust/exact/braking``, ``adaptive/exact/predictive``."""
        parts = [_name(MODES, self.mode)]
        if self.mode != MODE_PAPER:
            if self.sampling == SAMPLING_EXACT:
                parts.append("exact")
            if self.braking_invariant:
                parts.append("braking")
        if self.nominal != NOMINAL_OPEN_LOOP:
            parts.append(_name(NOMINALS, self.nominal))
        if self.real_rows:
            parts.append("real")
        return "/".join(parts)

    def _seconds(self, ticks_cached=False) -> int:
        seconds = 0 if ticks_cached else SECONDS_ENTRY
        if self.mode == MODE_ADAPTIVE and not _cached(_sm.update):
            seconds += SECONDS_ADAPTIVE
        if self.braking_invariant and not _cached(_braking.screen):
            seconds += SECONDS_BRAKING
        if self.nominal == NOMINAL_PREDICTIVE and not _horizon_entry.cached():
            # in a second process alongside the ticks (_compile), when there is a second CPU
            alongside = not ticks_cached and _horizon_entry.cpus() > 1
            seconds = max(seconds, SECONDS_HORIZON) if alongside else seconds + SECONDS_HORIZON
        return seconds

    def _horizon_cached(self) -> bool:
        return self.nominal != NOMINAL_PREDICTIVE or _horizon_entry.cached()

    def _link_horizon(self):
        """A predictive tick calls the horizon QP through a pointer (prediction.entry): compiled or
        loaded before the tick is."""
        if self.nominal == NOMINAL_PREDICTIVE:
            _horizon_entry.link()

    def _announce(self, what, dispatcher, ticks_cached=False):
        _say(f"compiling the {self.name} {what} once (~{self._seconds(ticks_cached)} s); "
             f"cached in {_cache_dir(dispatcher)}")

    def _compile(self, what, dispatchers, signature, fixed_signature=True):
        """Compile ``dispatchers`` for ``signature`` (one line on stderr first when not cached);
        with ``fixed_signature`` no other signature is compiled later (numbers convert to it)."""
        ticks_cached = all(_cached(d, signature) for d in dispatchers)
        cached = ticks_cached and self._horizon_cached()
        if not cached:
            self._announce(what, dispatchers[0], ticks_cached)
        with contextlib.nullcontext() if cached else _Heartbeat():
            # the horizon QP compiles in a second process while the ticks compile here (they need
            # only its slot): on 2 cores the slower of the two, instead of their sum
            elsewhere = None if ticks_cached or self.nominal != NOMINAL_PREDICTIVE else _horizon_entry.link_elsewhere()
            try:
                if elsewhere is None:
                    self._link_horizon()
                for dispatcher in dispatchers:
                    dispatcher.compile(signature)
                    if fixed_signature:
                        dispatcher.disable_compile()
            except BaseException:
                _horizon_entry.stop_elsewhere(elsewhere)
                raise
            if elsewhere is not None:
                _horizon_entry.link(elsewhere)

    def ready(self) -> Family:
        """Compile ``tick`` (once; from the cache when it has it)."""
        if self.tick is None:
            self._compile("tick", (self._tick,), TICK_SIGNATURE)
            self.tick = self._tick
        return self

    def ready_command(self) -> Family:
        """Compile ``tick_command`` (once; from the cache when it has it): apart from ``tick``, as
        most users never filter an external command and it is a second compilation of the
        stages (~40% of a family's, measured for ``hocbf``: 3.8 of 9.4 s)."""
        if self.tick_command is None:
            self._compile("command tick", (self._tick_command,), TICK_SIGNATURE)
            self.tick_command = self._tick_command
        return self

    def ready_prepare(self) -> Family:
        """Compile :meth:`prepare` (once; from the cache when it has it)."""
        if not self._prepare.signatures:
            self._compile("rows", (self._prepare,), PREPARE_SIGNATURE)
        return self

    def prepare(self, mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext):
        """The stages before the projection, from Python (the OSQP backend): ``(valid, u_nom, c, c_dot)``."""
        return self.ready_prepare()._prepare(mem, work, s, p, v, p_f, v_f, a_f, use_ext, u_ext)

    def run_ticks(self, mem, work, s, p, v, p_f, v_f, a_f, out_u, out_status):
        """``len(s)`` ticks inside compiled code; the state evolves as under repeated ``tick`` calls."""
        args = (mem, work, s, p, v, p_f, v_f, a_f, out_u, out_status)
        if not self._run_ticks.signatures:
            signature = tuple(self._run_ticks.typeof_pyval(a) for a in args)
            self._compile("tick loop", (self._run_ticks,), signature, fixed_signature=False)
        return self._run_ticks(*args)


def _name(codes, code):
    return next(name for name, value in codes.items() if value == code)


def key(mode, sampling, invariant, nominal, real_rows=False):
    """The family of a configuration (codes of :mod:`safefilter.cruise.memory`): ``paper``
    ignores the rows' settings and the continuous rows the invariant; ``real_rows`` (the real
    robot's row) is a family of its own, so that the others never compile it."""
    if mode == MODE_PAPER or sampling == SAMPLING_CONTINUOUS:
        invariant = INVARIANT_LAG
    if mode == MODE_PAPER:
        sampling = SAMPLING_CONTINUOUS
        real_rows = False
    if real_rows:
        return mode, sampling, invariant, nominal, True
    return mode, sampling, invariant, nominal


_FAMILIES: dict[tuple, Family] = {}


def get(mode, sampling, invariant, nominal, real_rows=False) -> Family:
    """The family of these codes (built once per process; compiled by :meth:`Family.ready`)."""
    k = key(mode, sampling, invariant, nominal, real_rows)
    family = _FAMILIES.get(k)
    if family is None:
        family = _FAMILIES[k] = Family(*k)
    return family


def of_params(params, mode: str) -> Family:
    """The family of a :class:`~safefilter.cruise.params.CruiseParams` in ``mode`` (a name)."""
    return get(MODES[mode], SAMPLINGS[params.sampling], INVARIANTS[params.invariant], NOMINALS[params.nominal],
               params.real_rows)


def of_mem(mem) -> Family:
    """The family of a ``mem`` of :func:`safefilter.cruise.memory.make_mem` (its tick compiled)."""
    return get(*_memory.family_of(mem)).ready()

