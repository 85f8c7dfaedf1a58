"""The process-disturbance bound in the set-membership slabs, and the falsification recovery
(docs/design.md 6.1, 6.4): the set level (safefilter.cruise.estimation) and the parameters."""

import math

import numpy as np
import pytest

from safefilter import CruiseParams
from safefilter.cruise.estimation import SetMembership
from safefilter.cruise.estimation.set_membership import RECOVERY_GROWTH, RECOVERY_MIN_BOUND

DT = 0.1
PRIOR = (0.05, 0.5, 0.8, 2.0)
W_NOISE = 0.002


def _inside(vertices, a, b):
    """Whether ``(a, b)`` is in the counter-clockwise convex polygon (on an edge counts)."""
    n = len(vertices)
    for i in range(n):
        (a0, b0), (a1, b1) = vertices[i], vertices[(i + 1) % n]
        if (a1 - a0) * (b - b0) - (b1 - b0) * (a - a0) < -1e-15:
            return False
    return True


def _disturbed(tau, k, w, n, seed):
    """A first-order plant with an additive disturbance uniform in [-w, w] each hold, and noisy speeds:
    ``(v_meas, u)``, ``v_meas`` of length ``n + 1``. The disturbance's sign follows the command's change
    half the time, so it is not a zero-mean jitter the set would average out."""
    rng = np.random.default_rng(seed)
    a = math.exp(-DT / tau)
    b = k * (1.0 - a)
    u = np.repeat(rng.uniform(0.0, 0.4, n // 5 + 1), 5)[:n]
    v = np.empty(n + 1)
    v[0] = 0.3
    for i in range(n):
        e = rng.uniform(-w, w)
        if i % 2 and i > 0:
            e = math.copysign(w, u[i] - u[i - 1]) if u[i] != u[i - 1] else e
        v[i + 1] = a * v[i] + b * u[i] + e
    return v + rng.uniform(-W_NOISE, W_NOISE, n + 1), u, (a, b)


PLANTS = [(0.05, 0.8), (0.05, 2.0), (0.5, 0.8), (0.5, 2.0), (0.2, 1.3), (0.1, 1.7)]


@pytest.mark.parametrize("tau, k", PLANTS)
def test_the_slabs_with_the_bound_hold_the_true_plant_of_a_disturbed_system(tau, k):
    w = 0.01
    v, u, (a, b) = _disturbed(tau, k, w, 300, seed=int(100 * tau + 10 * k))
    told = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE, disturbance=w)
    for i in range(u.size):
        assert told.update(v[i], u[i], v[i + 1]), f"falsified at sample {i}"
        assert _inside(told.vertices, a, b), f"the true plant left the set at sample {i}"
    tau_lo, tau_hi, k_lo, k_hi = told.box
    assert tau_lo <= tau <= tau_hi and k_lo <= k <= k_hi
    assert told.rejected == 0 and told.recoveries == 0
    # the same data told only the noise bound: no plant of the prior explains them (so the test can fail)
    noise_only = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE)
    assert not noise_only.update_many(v[:-1], u, v[1:])


def test_the_bound_needed_at_a_falsification_covers_the_data_up_to_it():
    """``disturbance_needed``: a plant of the set explains every sample so far within it, so the data up
    to the falsifying sample, told that bound, are consistent."""
    v, u, _ = _disturbed(0.2, 1.3, 0.01, 300, seed=3)
    stop = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE)
    last = next(i for i in range(u.size) if not stop.update(v[i], u[i], v[i + 1]))
    needed = stop.disturbance_needed
    assert needed > 0.0 and stop.falsified and stop.recoveries == 0  # "stop": it latches
    covered = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE, disturbance=needed * (1.0 + 1e-9))
    assert covered.update_many(v[:last], u[:last], v[1:last + 1])
    assert covered.update(v[last], u[last], v[last + 1])


def test_a_recovery_restarts_from_the_prior_box_with_a_larger_bound():
    v, u, _ = _disturbed(0.2, 1.3, 0.01, 300, seed=3)
    relearn = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE, recover=True, disturbance_max=1.0)
    stop = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE)
    for i in range(u.size):
        if not stop.update(v[i], u[i], v[i + 1]):
            break
        assert relearn.update(v[i], u[i], v[i + 1])
    # the sample that falsifies "stop" makes "relearn" recover: the set is the prior box again
    assert relearn.update(v[i], u[i], v[i + 1]) and not relearn.falsified
    assert relearn.recoveries == 1 and relearn.rejected == 1
    assert relearn.box == pytest.approx(PRIOR, rel=1e-12)
    assert relearn.n_samples == 0  # what was learned under the old bound is forgotten
    assert relearn.disturbance_needed == pytest.approx(stop.disturbance_needed)
    assert relearn.disturbance == pytest.approx(max(RECOVERY_GROWTH * stop.disturbance_needed, RECOVERY_MIN_BOUND))
    relearn.reset()  # reset_model: the configured bound again, the count kept
    assert relearn.disturbance == 0.0 and relearn.recoveries == 1


def test_recoveries_are_finitely_many_and_then_the_true_plant_stays_in_the_set():
    """Each recovery at least doubles the bound (from RECOVERY_MIN_BOUND), and a bound >= the true one
    is never falsified: at most 1 + ceil(log2(w/RECOVERY_MIN_BOUND)) recoveries."""
    w = 0.01
    v, u, (a, b) = _disturbed(0.3, 1.1, w, 2000, seed=5)
    relearn = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE, recover=True, disturbance_max=1.0)
    last_recovery = -1
    for i in range(u.size):
        before = relearn.recoveries
        assert relearn.update(v[i], u[i], v[i + 1])
        if relearn.recoveries > before:
            last_recovery = i
    assert 1 <= relearn.recoveries <= 1 + math.ceil(math.log2(w / RECOVERY_MIN_BOUND))
    assert last_recovery < u.size // 2  # (they come early, while the bound is small)
    assert _inside(relearn.vertices, a, b)


def test_beyond_the_cap_a_falsification_stops_for_good():
    """A plant far outside the prior (k = 3: v = 3*u at rest, no k <= 2 comes near) needs a bound above
    the cap: relearn falsifies as stop does, and says what bound the data needed."""
    v, u, _ = _disturbed(0.2, 3.0, 0.0, 200, seed=1)
    relearn = SetMembership(DT, *PRIOR, v_noise_bound=W_NOISE, recover=True, disturbance_max=0.05)
    assert not relearn.update_many(v[:-1], u, v[1:])
    assert relearn.falsified and relearn.disturbance <= 0.05 and relearn.disturbance_needed > 0.05 / RECOVERY_GROWTH


@pytest.mark.parametrize("name, value", [("v_disturbance_bound", -1e-3), ("v_disturbance_bound", math.nan),
                                         ("v_disturbance_bound", math.inf), ("v_disturbance_max", 0.0),
                                         ("v_disturbance_max", -0.1), ("v_disturbance_max", math.nan),
                                         ("falsify_recovery", "reset")])
def test_bad_disturbance_parameters_name_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        CruiseParams(**{name: value})


def test_defaults_are_the_old_behaviour():
    params = CruiseParams()
    assert params.v_disturbance_bound == 0.0 and params.falsify_recovery == "stop"
