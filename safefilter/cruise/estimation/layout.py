"""The state array of the set-membership estimator (:mod:`safefilter.cruise.estimation.set_membership`).

One float64 array: a header (the slots below), then the polygon's vertices ``a`` and ``b``
(``capacity`` each, counter-clockwise), then a scratch list of ``capacity + 1`` vertices that a cut
writes into (:mod:`safefilter.cruise.estimation.polygon`).
"""

DEFAULT_CAPACITY = 64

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


def state_size(capacity=DEFAULT_CAPACITY) -> int:
    """Slots of a state array: the header, the vertices and the scratch list."""
    return HEADER + 4 * capacity + 2
