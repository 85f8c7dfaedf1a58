"""Set-membership identification of the ego plant ``v' = (k*u - v)/tau`` (docs/design.md, section 6).

Under zero-order hold ``v_{i+1} = a*v_i + b*u_i`` exactly (``a = exp(-dt/tau)``, ``b = k*(1 - a)``);
each sample with speed noise ``|n| <= w`` confines ``(a, b)`` to a slab, the prior box maps exactly
to a quadrilateral, and their intersection, a convex polygon of fixed capacity cut with margins
that never exclude the true plant, is the set of plants consistent with the data. Empty: the model
is falsified (with ``confirm > 1`` the first outliers are dropped instead).

Public API (the compiled functions can be called from other numba code)::

    state = new_state(dt, tau_lo, tau_hi, k_lo, k_hi, capacity=64, confirm=1, disturbance=0.0,
                      recover=False, disturbance_max=inf)
    update(state, v, u, v_next, w) -> bool;  update_many(...);  reset(state);  restart(state);  is_empty(state)
    update_hull(state, v, u, u_lo, u_hi, v_next, w) -> bool   # u sent, the commands in force in [u_lo, u_hi]
    recoveries(state), disturbance(state), disturbance_needed(state)   # the recovery of docs/design.md 6.4
    parameter_box(state) -> (tau_lo, tau_hi, k_lo, k_hi);  estimate(state) -> (tau, k)
    SetMembership(dt, tau_lo, tau_hi, k_lo, k_hi, v_noise_bound=0.0, confirm=1)   # as an object

The geometry, the rounding margins, capacity and outliers: docs/cruise.md ("Implementation notes").
"""

from __future__ import annotations


from safefilter.cruise.estimation.set_membership import (
    DEFAULT_CAPACITY,
    SetMembership,
    disturbance,
    disturbance_needed,
    estimate,
    estimate_ab,
    is_empty,
    last_rejected,
    n_samples,
    new_state,
    parameter_box,
    recoveries,
    rejected,
    reset,
    restart,
    skipped,
    state_size,
    update,
    update_hull,
    update_many,
    vertices,
)

__all__ = [
    "DEFAULT_CAPACITY",
    "SetMembership",
    "disturbance",
    "disturbance_needed",
    "estimate",
    "estimate_ab",
    "is_empty",
    "last_rejected",
    "n_samples",
    "new_state",
    "parameter_box",
    "recoveries",
    "rejected",
    "reset",
    "restart",
    "skipped",
    "state_size",
    "update",
    "update_hull",
    "update_many",
    "vertices",
]
