"""The compiled set-membership polygon in ``theta = (a, b)``; see :mod:`safefilter.cruise.estimation`.

State layout (one float64 array, :func:`new_state`): a header (slots below),
then the vertices ``a`` and ``b`` (``capacity`` each, counter-clockwise),
then a scratch list of ``capacity + 1`` vertices the clipping writes into.
"""

from __future__ import annotations

import math

import numpy as np

from safefilter._numba import kernel

DEFAULT_CAPACITY = 64

_EPS = 2.220446049250313e-16
# Outward margin of every cut, in ulps of the terms of n . theta - d (module docstring).
_CUT_ULPS = 32.0
# Relative inflation of the prior quadrilateral and outward rounding of the (tau, k) box.
_PRIOR_ULPS = 32.0
_BOX_ULPS = 4.0
# Below this relative determinant the normal equations do not determine (a, b).
_LS_CONDITION = 1e-10

# header slots
N_VERT = 0  # vertices of the polygon; 0 = empty (model falsified)
CAPACITY = 1
DT = 2
PRIOR = 3  # 4 slots: tau_lo, tau_hi, k_lo, k_hi
B_MAX = 7  # the largest b of the prior (scale of the cut margin)
S_VV = 8  # least-squares sums: v*v, v*u, u*u, v*v_next, u*v_next
S_VU = 9
S_UU = 10
S_VY = 11
S_UY = 12
N_SAMPLES = 13
SKIPPED = 14  # cuts skipped for lack of capacity
BOX = 15  # 4 slots: the (tau, k) box of the polygon, clipped to the prior
EST_AB = 19  # 2 slots: the point estimate (a, b)
EST_TAU_K = 21  # 2 slots: the same as (tau, k)
CONFIRM = 23  # inconsistent samples that falsify the model (1: the first one does)
REJECT_RUN = 24  # inconsistent samples so far, none OUTLIER_MEMORY consistent ones after the last
REJECTED = 25  # inconsistent samples dropped since the last reset
LAST_REJECTED = 26  # 1.0 when the last update dropped its sample
CONSISTENT_RUN = 27  # consistent samples since the last inconsistent one
# --- the process-disturbance bound and the falsification recovery (docs/design.md 6.4) ---
W_DIST = 28  # the disturbance bound in use: |v+ - a*v - b*u| <= W_DIST on top of the noise
W_DIST_CONFIG = 29  # the configured bound (restart() returns to it)
W_DIST_MAX = 30  # the largest bound a recovery may grow to; beyond it the model is falsified
RECOVER = 31  # 1.0: a falsification restarts from the prior with a larger bound (0.0: it latches)
RECOVERIES = 32  # recoveries since new_state
W_NEEDED = 33  # at the last falsification: the bound with which a plant of the set explained the data
NEED_RUN = 34  # the largest bound the inconsistent samples since the last restart needed
LAST_RECOVERED = 35  # 1.0 when the last update recovered from a falsification
HEADER = 36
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


def state_size(capacity=DEFAULT_CAPACITY) -> int:
    """Slots of a state array: the header, the vertices and the scratch list."""
    return HEADER + 4 * capacity + 2


@kernel
def restart(state):
    """:func:`reset`, and the disturbance bound back to the configured one."""
    state[W_DIST] = state[W_DIST_CONFIG]
    reset(state)


@kernel
def reset(state):
    """Back to the prior quadrilateral; the data seen so far are forgotten (the disturbance bound,
    the recovery count and the last needed bound are kept)."""
    cap = int(state[CAPACITY])
    dt = state[DT]
    tau_lo, tau_hi, k_lo, k_hi = state[PRIOR], state[PRIOR + 1], state[PRIOR + 2], state[PRIOR + 3]
    one_minus_a_lo = -math.expm1(-dt / tau_lo)  # 1 - a without cancellation
    one_minus_a_hi = -math.expm1(-dt / tau_hi)
    # Inflate along the edges: a outwards by a few ulps, the slanted edges
    # b = k*(1 - a) evaluated at the moved a and then shifted outwards by a few
    # ulps of the largest b (scaling the vertices would tilt those edges inwards).
    a_lo = math.exp(-dt / tau_lo)
    a_hi = math.exp(-dt / tau_hi)
    da_lo = _PRIOR_ULPS * _EPS * a_lo
    da_hi = _PRIOR_ULPS * _EPS * a_hi
    b_max = k_hi * (one_minus_a_lo + da_lo)
    db = _PRIOR_ULPS * _EPS * b_max
    A = HEADER
    B = HEADER + cap
    # counter-clockwise: bottom edge b = k_lo*(1 - a) left to right, then the top edge back
    state[A + 0], state[B + 0] = a_lo - da_lo, k_lo * (one_minus_a_lo + da_lo) - db
    state[A + 1], state[B + 1] = a_hi + da_hi, k_lo * (one_minus_a_hi - da_hi) - db
    state[A + 2], state[B + 2] = a_hi + da_hi, k_hi * (one_minus_a_hi - da_hi) + db
    state[A + 3], state[B + 3] = a_lo - da_lo, k_hi * (one_minus_a_lo + da_lo) + db
    state[N_VERT] = 4.0
    state[B_MAX] = b_max + db
    for j in range(S_VV, N_SAMPLES + 2):  # LS sums, sample and skip counters
        state[j] = 0.0
    state[REJECT_RUN] = 0.0
    state[REJECTED] = 0.0
    state[LAST_REJECTED] = 0.0
    state[CONSISTENT_RUN] = 0.0
    state[NEED_RUN] = 0.0
    state[LAST_RECOVERED] = 0.0
    _refresh(state)


@kernel
def _needed(state, n, v, u, v_next, w):
    """The least bound with which some plant of the first ``n`` vertices explains ``(v, u, v_next)``.

    Called when the sample's slab misses the polygon: the convex polygon then lies on one side
    of the slab, where ``|v_next - a*v - b*u| - (1 + a)*w`` is affine, so its least value over the
    polygon is at a vertex, and that vertex's plant explains the earlier data within ``W_DIST``."""
    cap = int(state[CAPACITY])
    A = HEADER
    B = HEADER + cap
    best = math.inf
    for i in range(n):
        a = state[A + i]
        need = abs(v_next - a * v - state[B + i] * u) - (1.0 + a) * w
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
def _cut(state, na, nb, d):
    """Clip the polygon by ``na*a + nb*b <= d`` (plus the rounding margin). Returns True if it changed."""
    n = int(state[N_VERT])
    if n == 0:
        return False
    cap = int(state[CAPACITY])
    A = HEADER
    B = HEADER + cap
    SA = HEADER + 2 * cap
    SB = SA + cap + 1
    d = d + _CUT_ULPS * _EPS * (abs(na) + abs(nb) * state[B_MAX] + abs(d))
    inside = True
    for i in range(n):
        if na * state[A + i] + nb * state[B + i] > d:
            inside = False
            break
    if inside:  # the usual case once the set is small: nothing to do
        return False
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ai, bi, aj, bj = state[A + i], state[B + i], state[A + j], state[B + j]
        fi = na * ai + nb * bi - d
        fj = na * aj + nb * bj - d
        if fi <= 0.0:
            if m <= cap:
                state[SA + m] = ai
                state[SB + m] = bi
            m += 1
        if (fi < 0.0 and fj > 0.0) or (fi > 0.0 and fj < 0.0):
            t = fi / (fi - fj)
            if m <= cap:
                state[SA + m] = ai + t * (aj - ai)
                state[SB + m] = bi + t * (bj - bi)
            m += 1
    if m > cap:  # keep the larger polygon: a superset never excludes the plant
        state[SKIPPED] += 1.0
        return False
    # m == 0 (the set is empty) leaves the vertex list untouched: update() relies on it
    for i in range(m):
        state[A + i] = state[SA + i]
        state[B + i] = state[SB + i]
    state[N_VERT] = float(m)
    return True


@kernel
def _project(state, a, b):
    """The point of the polygon nearest ``(a, b)`` (Euclidean)."""
    n = int(state[N_VERT])
    cap = int(state[CAPACITY])
    A = HEADER
    B = HEADER + cap
    inside = n >= 3
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        cross = (state[A + j] - state[A + i]) * (b - state[B + i]) - (state[B + j] - state[B + i]) * (a - state[A + i])
        if cross < 0.0:
            inside = False
            break
    if inside:
        return a, b
    best = math.inf
    pa, pb = state[A], state[B]
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ea = state[A + j] - state[A + i]
        eb = state[B + j] - state[B + i]
        length2 = ea * ea + eb * eb
        t = 0.0
        if length2 > 0.0:
            t = ((a - state[A + i]) * ea + (b - state[B + i]) * eb) / length2
            t = min(max(t, 0.0), 1.0)
        qa = state[A + i] + t * ea
        qb = state[B + i] + t * eb
        dist2 = (qa - a) * (qa - a) + (qb - b) * (qb - b)
        if dist2 < best:
            best = dist2
            pa, pb = qa, qb
    return pa, pb


@kernel
def _refresh(state, polygon_changed=True):
    """Recompute the (tau, k) box (when the polygon changed) and the point estimate."""
    n = int(state[N_VERT])
    if n == 0:
        for j in range(BOX, EST_TAU_K + 2):  # box and estimate
            state[j] = math.nan
        return
    cap = int(state[CAPACITY])
    dt = state[DT]
    A = HEADER
    B = HEADER + cap
    if polygon_changed:
        a_min = math.inf
        a_max = -math.inf
        k_min = math.inf
        k_max = -math.inf
        for i in range(n):
            a = state[A + i]
            b = state[B + i]
            a_min = min(a_min, a)
            a_max = max(a_max, a)
            kk = b / (1.0 - a)
            k_min = min(k_min, kk)
            k_max = max(k_max, kk)
        down = 1.0 - _BOX_ULPS * _EPS
        up = 1.0 + _BOX_ULPS * _EPS
        tau_lo = -dt / math.log(a_min) * down if a_min > 0.0 else 0.0
        tau_hi = -dt / math.log(a_max) * up if a_max < 1.0 else math.inf
        k_min *= down
        k_max *= up
        p_tau_lo, p_tau_hi, p_k_lo, p_k_hi = state[PRIOR], state[PRIOR + 1], state[PRIOR + 2], state[PRIOR + 3]
        # the true plant is in the prior box, so the prior bounds are valid bounds too
        tau_hi = min(tau_hi, p_tau_hi)
        tau_lo = min(max(tau_lo, p_tau_lo), tau_hi)
        k_max = min(k_max, p_k_hi)
        k_min = min(max(k_min, p_k_lo), k_max)
        state[BOX] = tau_lo
        state[BOX + 1] = tau_hi
        state[BOX + 2] = k_min
        state[BOX + 3] = k_max
    tau_lo, tau_hi, k_min, k_max = state[BOX], state[BOX + 1], state[BOX + 2], state[BOX + 3]
    # point estimate: least squares, else the vertex centroid, projected onto the polygon
    s_vv, s_vu, s_uu = state[S_VV], state[S_VU], state[S_UU]
    det = s_vv * s_uu - s_vu * s_vu
    if state[N_SAMPLES] >= 2.0 and det > _LS_CONDITION * s_vv * s_uu and math.isfinite(det):
        a = (s_uu * state[S_VY] - s_vu * state[S_UY]) / det
        b = (s_vv * state[S_UY] - s_vu * state[S_VY]) / det
    else:
        a = 0.0
        b = 0.0
        for i in range(n):
            a += state[A + i]
            b += state[B + i]
        a /= n
        b /= n
    a, b = _project(state, a, b)
    state[EST_AB] = a
    state[EST_AB + 1] = b
    tau = -dt / math.log(a) if 0.0 < a < 1.0 else tau_hi
    k = b / (1.0 - a) if a < 1.0 else k_max
    state[EST_TAU_K] = min(max(tau, tau_lo), tau_hi)
    state[EST_TAU_K + 1] = min(max(k, k_min), k_max)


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
    if state[N_VERT] == 0.0:
        return False
    state[LAST_REJECTED] = 0.0
    state[LAST_RECOVERED] = 0.0
    if not (math.isfinite(v) and math.isfinite(u) and math.isfinite(v_next) and math.isfinite(w)) or w < 0.0:
        return True
    n = int(state[N_VERT])
    # the slab's half-width in v: the noise's w on each end, the disturbance bound once (design.md 6.1)
    half = w + state[W_DIST]
    # v_next - a*v - b*u <= (1 + a)*w + W_DIST   and   v_next - a*v - b*u >= -(1 + a)*w - W_DIST
    changed = _cut(state, -(v + w), -u, half - v_next)
    shrunk = changed and state[N_VERT] > 0.0  # the vertex list was rewritten
    n_list = n  # the vertices the emptying cut (if any) acted on
    if state[N_VERT] > 0.0:
        n_list = int(state[N_VERT])
        changed = _cut(state, v - w, u, v_next + half) or changed
    if state[N_VERT] == 0.0:
        state[NEED_RUN] = max(state[NEED_RUN], _needed(state, n_list, v, u, v_next, w))
        state[REJECTED] += 1.0
        state[REJECT_RUN] += 1.0
        state[CONSISTENT_RUN] = 0.0
        state[LAST_REJECTED] = 1.0
        # A cut that empties the set leaves the vertex list as it was, so when the first cut
        # did not change it either, the set before this sample is still there. (The second
        # cut cannot empty what the first one shrank: the first one's new edge lies inside
        # the slab. Should rounding ever do it, the model is falsified: the safe side.)
        if state[REJECT_RUN] < state[CONFIRM] and not shrunk:
            state[N_VERT] = float(n)
            return True
        if _recover(state):  # the prior box again, a larger bound: this sample is dropped
            return True
        _refresh(state)  # falsified: box and estimate NaN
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
    _refresh(state, changed)
    return state[N_VERT] > 0.0


@kernel
def update_many(state, v, u, v_next, w):
    """:func:`update` over arrays of samples, in order. Returns True while non-empty."""
    for i in range(v.shape[0]):
        if not update(state, v[i], u[i], v_next[i], w):
            return False
    return state[N_VERT] > 0.0


@kernel
def is_empty(state):
    """True once no plant of the prior box explains the data: the model is falsified."""
    return state[N_VERT] == 0.0


@kernel
def last_rejected(state):
    """True when the last :func:`update` dropped its sample as inconsistent (not yet falsified)."""
    return state[LAST_REJECTED] != 0.0


@kernel
def parameter_box(state):
    """``(tau_lo, tau_hi, k_lo, k_hi)`` bounding the set (NaN when empty)."""
    return state[BOX], state[BOX + 1], state[BOX + 2], state[BOX + 3]


@kernel
def estimate(state):
    """The point estimate ``(tau, k)``: least squares projected into the set (NaN when empty)."""
    return state[EST_TAU_K], state[EST_TAU_K + 1]


@kernel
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
