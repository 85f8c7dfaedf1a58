"""Set-membership identification of the ego plant ``v' = (k*u - v)/tau`` (docs/design.md, section 6).

Under zero-order hold the speed obeys, exactly, from one sample to the next,

    v_{i+1} = a*v_i + b*u_i,     a = exp(-dt/tau),   b = k*(1 - a),

so the unknown plant is a point ``theta = (a, b)`` of the plane, and each
measured triple ``(v_i, u_i, v_{i+1})`` with speed noise ``|n| <= w`` on both
speeds confines it to the slab

    |v_{i+1} - a*v_i - b*u_i| <= (1 + a)*w

(the residual is ``n_{i+1} - a*n_i``), i.e. to two half-planes, both linear
in ``(a, b)``. The prior box ``tau in [tau_lo, tau_hi]``, ``k in [k_lo,
k_hi]`` maps *exactly* to the quadrilateral

    a_lo <= a <= a_hi,   k_lo*(1 - a) <= b <= k_hi*(1 - a)

(``a`` is increasing in ``tau``, and for fixed ``a`` ``b`` is linear in
``k``). The set of plants consistent with the prior and all data so far is
the intersection: a convex polygon, kept as its vertex list and cut by two
half-planes per sample (Sutherland-Hodgman, each cut adds at most one
vertex). It is empty iff no plant of the prior box explains the data within
the noise bound: the **model is falsified**.

Its bounding box in ``(tau, k)``: ``tau = -dt/log(a)`` is increasing in
``a``, so its range comes from the smallest and largest ``a`` of the
vertices; ``k = b/(1 - a)`` is linear-fractional (its level sets are lines
through ``(1, 0)``, outside the polygon), so its extremes over the polygon are
at vertices too. The box is clipped to the prior box.

The point estimate is the least-squares fit of ``v_{i+1} = a*v_i + b*u_i``
over all samples so far (the running sums of the normal equations), projected
(Euclidean, in ``(a, b)``) onto the polygon; the centroid of the vertices
while the data do not determine both parameters (e.g. a constant speed).

Rounding. The true plant must never be excluded by a rounding error. Every
cut ``n . theta <= d`` is applied as ``n . theta <= d + margin`` with
``margin = 32 ulp * (|n_a| + |n_b|*b_max + |d|)`` (``b_max`` the largest ``b``
of the prior; the terms bound the rounding of evaluating the residual and of
the vertices); the prior quadrilateral is inflated by 32 ulp relative in each
bound, the ``(tau, k)`` box is rounded outwards by 4 ulp before clipping to
the prior box. So the set is a superset of the exact one by ~1e-14 relative,
never a subset.

Capacity. The vertex list has a fixed capacity (``capacity``, default 64):
a cut that would need more vertices is skipped (counted in ``skipped``),
which keeps a superset (never excludes the plant), at the price of learning
nothing from that sample.

Public API (stable; the compiled functions can be called from other numba code)::

    state = new_state(dt, tau_lo, tau_hi, k_lo, k_hi, capacity=64, confirm=1)   # float64 array
    update(state, v, u, v_next, w) -> bool      # cut by one sample; False once empty
    update_many(state, v, u, v_next, w) -> bool # arrays, in order
    reset(state)                                # back to the prior (data forgotten)
    is_empty(state) -> bool
    parameter_box(state) -> (tau_lo, tau_hi, k_lo, k_hi)   # NaN when empty
    estimate(state) -> (tau, k)                 # NaN when empty
    estimate_ab(state) -> (a, b)
    vertices(state) -> (n, 2) array of (a, b)   # a copy, counter-clockwise
    n_samples(state), skipped(state), rejected(state) -> int
    last_rejected(state) -> bool                # the last update dropped its sample
    state_size(capacity=64) -> int              # slots of a state array
    SetMembership(dt, tau_lo, tau_hi, k_lo, k_hi, v_noise_bound=0.0, confirm=1)  # the same as an object

Outliers. A single wild measurement (an odometry glitch far beyond the
noise bound) would empty the set and latch the model as falsified. With
``confirm = N > 1`` a sample that would empty the set is dropped instead
(the set restored, the sample counted in ``rejected``) and the model is
falsified by the N-th such sample, unless ``OUTLIER_MEMORY`` (100)
consistent samples came after the previous one (then the count starts
again). This only helps against
outliers no plant of the set explains; an outlier within reach of the set
still cuts it (it cannot be told from data), and if it cuts the true plant
away, later samples are inconsistent and falsify the model N samples on.
A plant outside the prior is flagged later: N inconsistent samples instead
of one (measured on a plant with tau = 2 outside [0.05, 0.5], N = 3: at
tick 8-53 instead of 4-22, 10 seeds).

Nothing in ``update`` allocates: the state array holds the vertices and a
scratch list of the same capacity. ``update`` with a non-finite value or a
negative noise bound changes nothing and returns the emptiness so far.
"""

from __future__ import annotations


from safefilter.cruise.estimation.set_membership import (
    DEFAULT_CAPACITY,
    SetMembership,
    estimate,
    estimate_ab,
    is_empty,
    last_rejected,
    n_samples,
    new_state,
    parameter_box,
    rejected,
    reset,
    skipped,
    state_size,
    update,
    update_many,
    vertices,
)

__all__ = [
    "DEFAULT_CAPACITY",
    "SetMembership",
    "estimate",
    "estimate_ab",
    "is_empty",
    "last_rejected",
    "n_samples",
    "new_state",
    "parameter_box",
    "rejected",
    "reset",
    "skipped",
    "state_size",
    "update",
    "update_many",
    "vertices",
]
