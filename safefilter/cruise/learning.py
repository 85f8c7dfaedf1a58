"""The adaptive mode's learning stage of the tick and the estimator's state in ``mem``.

Each tick first cuts the set-membership polygon (:mod:`safefilter.cruise.estimation`)
with the last hold ``(v_prev, u_prev, v)``, then hands the set's ``(tau, k)`` box
to the rows and its point estimate to the nominal law (docs/design.md, section 6).
"""

import math

from safefilter._numba import kernel, kernel_inline
from safefilter.cruise.estimation import set_membership as _sm
from safefilter.cruise.memory import (
    ESTIMATOR,
    ESTIMATOR_SIZE,
    K,
    MODE,
    MODE_ADAPTIVE,
    PREV_U,
    PREV_V,
    PREV_VALID,
    SAMPLE_REJECTED,
    TAU,
    VERTEX_K,
    VERTEX_TAU,
)


@kernel
def learn(mem, v, w_v, u_lo, u_hi):
    """Cut the set with the last hold, then read it: ``(valid, tau, k, tau_lo, tau_hi, k_lo, k_hi)``.

    ``[u_lo, u_hi]`` holds the commands in force over the hold (``PREV_U`` twice when the command
    acts at the tick; :func:`safefilter.cruise.real_rows.held_commands` under a delay); NaN: this
    tick's speed starts a sample but ends none.

    Not valid once the set is empty (falsified: the fallback until :func:`reset_model`; with
    ``falsify_recovery="relearn"`` the set restarts from the prior box instead, and this tick is valid)
    or when this tick's sample is dropped (an outlier, ``SAMPLE_REJECTED`` set, until
    ``falsify_after`` of them falsify the model): either way this tick sends the fallback."""
    est = mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE]
    if _sm.is_empty(est):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if mem[PREV_VALID] != 0.0 and not math.isnan(u_lo):
        if not _sm.update_hull(est, mem[PREV_V], mem[PREV_U], u_lo, u_hi, v, w_v):
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if _sm.last_rejected(est):
            mem[SAMPLE_REJECTED] = 1.0
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    mem[PREV_V] = v
    mem[PREV_VALID] = 0.0  # until record() gives the command of this tick
    tau_lo, tau_hi, k_lo, k_hi = _sm.parameter_box(est)
    tau, k_model = _sm.estimate(est)
    return True, tau, k_model, tau_lo, tau_hi, k_lo, k_hi


@kernel
def reset_model(mem):
    """Adaptive mode: back to the prior set and the configured disturbance bound (what was learned is
    forgotten, a falsification cleared)."""
    _sm.restart(mem[ESTIMATOR:ESTIMATOR + ESTIMATOR_SIZE])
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
