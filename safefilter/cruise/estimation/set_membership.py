"""The compiled set-membership estimator in ``theta = (a, b)``; see :mod:`safefilter.cruise.estimation`.

One float64 array holds it (:func:`new_state`; the slots: :mod:`safefilter.cruise.estimation.layout`):
each sample's slab cuts the polygon of :mod:`safefilter.cruise.estimation.polygon`; a sample that
would empty it is an outlier until ``confirm`` of them falsify the model, and a falsification
restarts from the prior with a larger disturbance bound when ``recover`` is set.
"""

from __future__ import annotations

import math

import numpy as np

from safefilter._numba import kernel, kernel_inline
from safefilter.cruise.estimation.layout import (
    BOX,
    CAPACITY,
    CONFIRM,
    CONSISTENT_RUN,
    DEFAULT_CAPACITY,
    DT,
    EST_AB,
    EST_TAU_K,
    HEADER,
    LAST_RECOVERED,
    LAST_REJECTED,
    NEED_RUN,
    N_SAMPLES,
    N_VERT,
    PRIOR,
    RECOVER,
    RECOVERIES,
    REJECTED,
    REJECT_RUN,
    SKIPPED,
    S_UU,
    S_UY,
    S_VU,
    S_VV,
    S_VY,
    W_DIST,
    W_DIST_CONFIG,
    W_DIST_MAX,
    W_NEEDED,
    state_size,
)
from safefilter.cruise.estimation.polygon import cut, prior_quadrilateral, refresh

#: Consistent samples after which earlier inconsistent ones are forgotten (10 s at 10 Hz).
OUTLIER_MEMORY = 100
#: A recovery sets the bound to this times the one that would have covered the data (at least
#: doubling it, so recoveries are finitely many below W_DIST_MAX), and to at least RECOVERY_MIN_BOUND.
RECOVERY_GROWTH = 2.0
RECOVERY_MIN_BOUND = 1e-3


def new_state(dt, tau_lo, tau_hi, k_lo, k_hi, capacity=DEFAULT_CAPACITY, confirm=1, disturbance=0.0,
              recover=False, disturbance_max=math.inf) -> np.ndarray:
    """A state array holding the prior quadrilateral of the box ``[tau_lo, tau_hi] x [k_lo, k_hi]``.

    ``dt`` [s] is the sample time of the data. ``confirm``: the number of
    inconsistent samples (no plant of the set explains them) that falsify
    the model, counted until ``OUTLIER_MEMORY`` consistent samples follow
    one; the ones before are dropped and the set kept (1: the first
    inconsistent sample falsifies). Raises ``ValueError`` naming the
    argument for a non-positive or non-finite value, an empty box, a
    capacity below 4 or a ``confirm`` below 1.

    ``disturbance`` [m/s per hold]: a process-disturbance bound, ``|v+ - a*v - b*u| <= disturbance``
    for the true speeds, added to every slab's half-width (``>= 0``). ``recover``: a falsification
    restarts from the prior box with the bound enlarged (:func:`update`), up to ``disturbance_max``
    (``> 0``, may be ``inf``), instead of latching.
    """
    values = {"dt": dt, "tau_lo": tau_lo, "tau_hi": tau_hi, "k_lo": k_lo, "k_hi": k_hi}
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ValueError(f"{name} must be a real number, got {value!r}")
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    if tau_lo > tau_hi:
        raise ValueError(f"tau_lo must be <= tau_hi, got {tau_lo!r} > {tau_hi!r}")
    if k_lo > k_hi:
        raise ValueError(f"k_lo must be <= k_hi, got {k_lo!r} > {k_hi!r}")
    capacity = int(capacity)
    if capacity < 4:
        raise ValueError(f"capacity must be >= 4, got {capacity!r}")
    if isinstance(confirm, bool) or not isinstance(confirm, (int, np.integer)) or confirm < 1:
        raise ValueError(f"confirm must be an integer >= 1, got {confirm!r}")
    if isinstance(disturbance, bool) or not math.isfinite(float(disturbance)) or disturbance < 0.0:
        raise ValueError(f"disturbance must be finite and >= 0, got {disturbance!r}")
    if isinstance(disturbance_max, bool) or math.isnan(float(disturbance_max)) or disturbance_max <= 0.0:
        raise ValueError(f"disturbance_max must be > 0, got {disturbance_max!r}")
    state = np.zeros(state_size(capacity))
    state[W_DIST] = state[W_DIST_CONFIG] = float(disturbance)
    state[W_DIST_MAX] = float(disturbance_max)
    state[RECOVER] = 1.0 if recover else 0.0
    state[CAPACITY] = capacity
    state[CONFIRM] = confirm
    state[DT] = dt
    state[PRIOR:PRIOR + 4] = (tau_lo, tau_hi, k_lo, k_hi)
    reset(state)
    return state


@kernel
def restart(state):
    """:func:`reset`, and the disturbance bound back to the configured one."""
    state[W_DIST] = state[W_DIST_CONFIG]
    reset(state)


@kernel
def reset(state):
    """Back to the prior quadrilateral; the data seen so far are forgotten (the disturbance bound,
    the recovery count and the last needed bound are kept)."""
    prior_quadrilateral(state)
    for j in range(S_VV, N_SAMPLES + 2):  # LS sums, sample and skip counters
        state[j] = 0.0
    state[REJECT_RUN] = 0.0
    state[REJECTED] = 0.0
    state[LAST_REJECTED] = 0.0
    state[CONSISTENT_RUN] = 0.0
    state[NEED_RUN] = 0.0
    state[LAST_RECOVERED] = 0.0
    refresh(state, 1.0)


@kernel_inline
def _needed(state, n, v, u_lo, u_hi, v_next, w):
    """The least bound with which some plant of the first ``n`` vertices explains ``(v, u, v_next)``
    for some ``u`` in ``[u_lo, u_hi]`` (the commands possibly in force over the hold).

    Called when the sample's slab misses the polygon: the convex polygon then lies on one side
    of the slab, where the residual beyond ``(1 + a)*w`` is affine, so its least value over the
    polygon is at a vertex, and that vertex's plant explains the earlier data within ``W_DIST``."""
    cap = int(state[CAPACITY])
    A = HEADER
    B = HEADER + cap
    best = math.inf
    for i in range(n):
        a = state[A + i]
        b = state[B + i]
        # b >= 0: the command most in the sample's favour is u_hi above the slab, u_lo below it
        need = max(v_next - a * v - b * u_hi, a * v + b * u_lo - v_next) - (1.0 + a) * w
        best = min(best, need)
    return max(best, state[W_DIST])


@kernel
def _recover(state):
    """After a falsification: the bound that would have covered the data (``W_NEEDED``), and with
    ``RECOVER`` the prior box again with the bound enlarged to ``RECOVERY_GROWTH`` times it (at least
    ``RECOVERY_MIN_BOUND``, at most ``W_DIST_MAX``). Returns True if it recovered; False: falsified."""
    needed = max(state[NEED_RUN], state[W_DIST])
    state[W_NEEDED] = needed
    if state[RECOVER] == 0.0 or not (state[W_DIST] < state[W_DIST_MAX]):
        return False
    bound = min(max(RECOVERY_GROWTH * needed, RECOVERY_MIN_BOUND), state[W_DIST_MAX])
    if not (bound > state[W_DIST]):  # (NaN data are refused before; kept for rounding's sake)
        return False
    rejected = state[REJECTED]
    state[W_DIST] = bound
    state[RECOVERIES] += 1.0
    reset(state)
    state[REJECTED] = rejected  # counted since the last reset_model, not since the last recovery
    state[LAST_RECOVERED] = 1.0
    return True


@kernel
def update(state, v, u, v_next, w):
    """Cut the set with one sample: speed ``v`` [m/s], command ``u`` held for ``dt``, next speed ``v_next``.

    ``w`` [m/s] bounds the noise of each measured speed. Returns True while
    the set is non-empty. Non-finite values or ``w < 0`` change nothing.

    A sample no plant of the set explains (the cuts would empty it) falsifies
    the model only as the ``confirm``-th such sample (:func:`new_state`);
    before that it is dropped: the set is restored, the sample counted
    (:func:`rejected`) and :func:`last_rejected` is True until the next
    update. A sample that shrinks the set without emptying it is taken.
    """
    return update_hull(state, v, u, u, u, v_next, w)


@kernel
def update_hull(state, v, u, u_lo, u_hi, v_next, w):
    """:func:`update` for a hold over which the command in force is not one known ``u`` but some
    commands in ``[u_lo, u_hi]`` (a command delay splits the hold; docs/design.md 6.1); ``u``, the
    command sent, stays the point estimate's regressor.

    The first-order plant's response over the hold is ``a*v + b*u_bar`` with ``u_bar`` a weighted
    mean of the commands in force (weights >= 0 summing to 1), so ``u_bar`` is in the interval,
    and the plants explaining the sample for some such ``u_bar`` are again two half-planes
    (``b >= 0``): the upper one with ``u_hi``, the lower one with ``u_lo``. ``u_lo == u_hi`` is
    :func:`update` to the bit."""
    if state[N_VERT] == 0.0:
        return False
    state[LAST_REJECTED] = 0.0
    state[LAST_RECOVERED] = 0.0
    if not (math.isfinite(v) and math.isfinite(u) and math.isfinite(u_lo) and math.isfinite(u_hi)
            and math.isfinite(v_next) and math.isfinite(w)) or w < 0.0 or u_lo > u_hi:
        return True
    n = int(state[N_VERT])
    # the slab's half-width in v: the noise's w on each end, the disturbance bound once (design.md 6.1)
    half = w + state[W_DIST]
    # v_next - a*v - b*u_hi <= (1 + a)*w + W_DIST   and   v_next - a*v - b*u_lo >= -(1 + a)*w - W_DIST
    changed = cut(state, -(v + w), -u_hi, half - v_next)
    shrunk = changed and state[N_VERT] > 0.0  # the vertex list was rewritten
    n_list = n  # the vertices the emptying cut (if any) acted on
    if state[N_VERT] > 0.0:
        n_list = int(state[N_VERT])
        changed = cut(state, v - w, u_lo, v_next + half) or changed
    if state[N_VERT] == 0.0:
        state[NEED_RUN] = max(state[NEED_RUN], _needed(state, n_list, v, u_lo, u_hi, v_next, w))
        state[REJECTED] += 1.0
        state[REJECT_RUN] += 1.0
        state[CONSISTENT_RUN] = 0.0
        state[LAST_REJECTED] = 1.0
        # A cut that empties the set leaves the vertex list as it was, so when the first cut
        # did not change it either, the set before this sample is still there. (The second
        # cut cannot empty what the first one shrank: the first one's new edge lies inside
        # the slab: u_lo <= u_hi and (1 + a)*w >= -(1 + a)*w. Should rounding ever do it, the
        # model is falsified: the safe side.)
        if state[REJECT_RUN] < state[CONFIRM] and not shrunk:
            state[N_VERT] = float(n)
            return True
        if _recover(state):  # the prior box again, a larger bound: this sample is dropped
            return True
        refresh(state, 1.0)  # falsified: box and estimate NaN
        return False
    state[CONSISTENT_RUN] += 1.0
    if state[CONSISTENT_RUN] >= OUTLIER_MEMORY:
        state[REJECT_RUN] = 0.0
    state[S_VV] += v * v
    state[S_VU] += v * u
    state[S_UU] += u * u
    state[S_VY] += v * v_next
    state[S_UY] += u * v_next
    state[N_SAMPLES] += 1.0
    refresh(state, 1.0 if changed else 0.0)
    return state[N_VERT] > 0.0


@kernel
def update_many(state, v, u, v_next, w):
    """:func:`update` over arrays of samples, in order. Returns True while non-empty."""
    for i in range(v.shape[0]):
        if not update(state, v[i], u[i], v_next[i], w):
            return False
    return state[N_VERT] > 0.0


@kernel_inline
def is_empty(state):
    """True once no plant of the prior box explains the data: the model is falsified."""
    return state[N_VERT] == 0.0


@kernel_inline
def last_rejected(state):
    """True when the last :func:`update` dropped its sample as inconsistent (not yet falsified)."""
    return state[LAST_REJECTED] != 0.0


@kernel_inline
def parameter_box(state):
    """``(tau_lo, tau_hi, k_lo, k_hi)`` bounding the set (NaN when empty)."""
    return state[BOX], state[BOX + 1], state[BOX + 2], state[BOX + 3]


@kernel_inline
def prior_box(state):
    """``(tau_lo, tau_hi, k_lo, k_hi)`` of the prior: the box the set starts from and restarts at."""
    return state[PRIOR], state[PRIOR + 1], state[PRIOR + 2], state[PRIOR + 3]


@kernel_inline
def estimate(state):
    """The point estimate ``(tau, k)``: least squares projected into the set (NaN when empty)."""
    return state[EST_TAU_K], state[EST_TAU_K + 1]


@kernel_inline
def estimate_ab(state):
    """The point estimate as ``(a, b)``."""
    return state[EST_AB], state[EST_AB + 1]


def vertices(state) -> np.ndarray:
    """A copy of the polygon's vertices, shape ``(n, 2)``, columns ``(a, b)``, counter-clockwise."""
    n = int(state[N_VERT])
    cap = int(state[CAPACITY])
    return np.column_stack((state[HEADER:HEADER + n], state[HEADER + cap:HEADER + cap + n]))


def n_samples(state) -> int:
    """Samples used so far."""
    return int(state[N_SAMPLES])


def skipped(state) -> int:
    """Cuts skipped because the vertex list was full (the set is then a superset)."""
    return int(state[SKIPPED])


def rejected(state) -> int:
    """Inconsistent samples dropped since the last reset (:func:`update`)."""
    return int(state[REJECTED])


def recoveries(state) -> int:
    """Falsifications recovered from (the prior box again with a larger bound) since :func:`new_state`."""
    return int(state[RECOVERIES])


def disturbance(state) -> float:
    """The disturbance bound the slabs use now [m/s per hold]."""
    return float(state[W_DIST])


def disturbance_needed(state) -> float:
    """At the last falsification (recovered or not): the bound [m/s per hold] with which a plant of the
    set explained every sample since the last restart (0.0 before any falsification)."""
    return float(state[W_NEEDED])


class SetMembership:
    """The set of plants ``(tau, k)`` of the prior box consistent with the data, as an object.

    ``SetMembership(dt, tau_lo, tau_hi, k_lo, k_hi, v_noise_bound=0.0, confirm=1, disturbance=0.0,
    recover=False, disturbance_max=inf)``;
    ``update(v, u, v_next)`` (floats) or ``update_many(v, u, v_next)``
    (arrays) cut it; ``box``, ``estimate``, ``falsified``, ``vertices``,
    ``reset()`` read or re-arm it. ``state`` is the underlying array, for
    compiled callers.
    """

    def __init__(self, dt, tau_lo, tau_hi, k_lo, k_hi, v_noise_bound=0.0, capacity=DEFAULT_CAPACITY, confirm=1,
                 disturbance=0.0, recover=False, disturbance_max=math.inf):
        if isinstance(v_noise_bound, bool) or not math.isfinite(float(v_noise_bound)) or v_noise_bound < 0.0:
            raise ValueError(f"v_noise_bound must be finite and >= 0, got {v_noise_bound!r}")
        self.state = new_state(dt, tau_lo, tau_hi, k_lo, k_hi, capacity, confirm, disturbance, recover,
                               disturbance_max)
        self.v_noise_bound = float(v_noise_bound)

    def update(self, v, u, v_next) -> bool:
        return bool(update(self.state, float(v), float(u), float(v_next), self.v_noise_bound))

    def update_many(self, v, u, v_next) -> bool:
        v, u, v_next = (np.ascontiguousarray(x, dtype=float) for x in (v, u, v_next))
        if not (v.shape == u.shape == v_next.shape and v.ndim == 1):
            raise ValueError(f"v, u, v_next must be 1-D arrays of one length, got {v.shape}, {u.shape}, {v_next.shape}")
        return bool(update_many(self.state, v, u, v_next, self.v_noise_bound))

    def reset(self) -> None:
        restart(self.state)

    @property
    def falsified(self) -> bool:
        return bool(is_empty(self.state))

    @property
    def box(self) -> tuple[float, float, float, float]:
        return tuple(float(x) for x in parameter_box(self.state))

    @property
    def estimate(self) -> tuple[float, float]:
        return tuple(float(x) for x in estimate(self.state))

    @property
    def vertices(self) -> np.ndarray:
        return vertices(self.state)

    @property
    def n_samples(self) -> int:
        return n_samples(self.state)

    @property
    def skipped(self) -> int:
        return skipped(self.state)

    @property
    def rejected(self) -> int:
        return rejected(self.state)

    @property
    def recoveries(self) -> int:
        return recoveries(self.state)

    @property
    def disturbance(self) -> float:
        return disturbance(self.state)

    @property
    def disturbance_needed(self) -> float:
        return disturbance_needed(self.state)
