"""The adaptive set under a command delay and stale odometry (docs/design.md 6.1, Theorem 3'):
with the real robot's rows on, each sample's slab takes every command possibly in force over its
hold, so the true first-order plant stays in the learned box at every tick for every delay of the
interval told and every constant odometry age; odometry whose ages jump (its own rate) gives no
sample. The real row may then use the learned box (docs/design.md 10.3)."""

import math

import numpy as np
import pytest

from safefilter import CruiseFilter
from safefilter.core import INVALID_INPUT, OPTIMAL
from safefilter.cruise.estimation import set_membership as sm
from safefilter.cruise.params import FrontCar, Scenario
from safefilter.cruise.presets import preset
from safefilter.tools.simulation import simulate

#: The ``real`` preset's filter (adaptive on the prior box [0.05, 0.5] x [0.8, 2.0], a delay of
#: 0-0.1 s, odometry up to 0.06 s old), told no disturbance: only the slabs keep the plant.
PARAMS, MODE = preset("real", v_disturbance_bound=0.0, falsify_recovery="stop", T=12.0, v_noise_bound=0.002,
                      p_noise_bound=0.002)
RUNS = 8


def _runs(condition, seed):
    rng = np.random.default_rng(seed)
    for i in range(RUNS):
        tau, k = rng.uniform(0.05, 0.5), rng.uniform(0.8, 2.0)
        front = FrontCar(profile="constant", p0=rng.uniform(1.5, 3.0), v0=rng.uniform(0.05, 0.3))
        extra = {name: rng.uniform(*span) for name, span in condition.items()}
        yield Scenario(params=PARAMS, tau_hat=tau, k_hat=k, p0=0.0, v0=0.3, front=front, v_noise=0.002,
                       p_noise=0.002, seed=int(rng.integers(2**62)), name=f"delayed-{i}", **extra)


def _box_holds_the_plant(tr, tau, k):
    lo_tau, hi_tau, lo_k, hi_k = tr.box[:, 0], tr.box[:, 1], tr.box[:, 2], tr.box[:, 3]
    return bool(np.all((lo_tau <= tau) & (tau <= hi_tau) & (lo_k <= k) & (k <= hi_k)))


@pytest.mark.parametrize("condition", [
    dict(cmd_delay=(0.02, 0.1)),  # not a multiple of dt: the hold is split
    dict(odom_latency=(0.02, 0.06)),
    dict(tau2=(0.01, 0.05)),
    dict(cmd_delay=(0.0, 0.1), tau2=(0.0, 0.05), odom_latency=(0.0, 0.06)),
], ids=["delay", "latency", "second_pole", "all"])
def test_the_learned_box_holds_the_delayed_plant_at_every_tick(condition):
    shrunk = 0
    for sc in _runs(condition, seed=17):
        tr = simulate(sc, mode=MODE, params=PARAMS)
        assert not tr.falsified, sc
        assert _box_holds_the_plant(tr, sc.tau_hat, sc.k_hat), sc
        assert tr.max_c <= 0.0 and tr.max_c_between <= 0.0, sc
        tau_lo, tau_hi, k_lo, k_hi = tr.box[-1]
        shrunk += (k_hi - k_lo) < 0.3
    assert shrunk >= RUNS // 2  # it learns: the box is not the prior's


@pytest.mark.parametrize("condition, told", [
    (dict(cmd_delay=(0.02, 0.1)), dict(input_delay_hi=0.0, tau2_max=0.0)),
    (dict(tau2=(0.02, 0.05)), dict(input_delay_hi=0.0, tau2_max=0.0)),
], ids=["delay", "second_pole"])
def test_the_slabs_told_neither_lose_the_plant(condition, told):
    """The same runs, the filter told no delay and no second pole (its slabs take the command of
    the tick): the set loses the plant, so the test above can fail."""
    lost = 0
    for sc in _runs(condition, seed=17):
        tr = simulate(sc, mode=MODE, params=PARAMS.replace(**told))
        lost += tr.falsified or not _box_holds_the_plant(tr, sc.tau_hat, sc.k_hat)
    assert lost >= RUNS // 2


def test_the_second_pole_alone_is_covered_by_the_filtered_command():
    """Told a second pole and no delay, the slabs take the bound on the filtered command: the plant
    of a 20-50 ms second pole stays in the box at every tick."""
    for sc in _runs(dict(tau2=(0.02, 0.05)), seed=17):
        tr = simulate(sc, mode=MODE, params=PARAMS.replace(input_delay_hi=0.0))
        assert not tr.falsified and _box_holds_the_plant(tr, sc.tau_hat, sc.k_hat), sc


def test_odometry_whose_age_jumps_gives_no_sample():
    """Two ticks' stamps are ``dt`` apart only when their ages agree: odometry at 50 Hz read by a
    20 Hz tick has ages that jump by 10-20 ms, and the set is not cut (a slab over the wrong interval
    could lose the plant); odometry of a constant age is learned from."""
    def samples(ages):
        f = CruiseFilter(PARAMS, mode=MODE)
        for i, age in enumerate(ages):  # a plant with k = 1.5 cruising at 0.3 m/s on u = 0.2
            r = f.filter_command(0.2, 0.3 * i * PARAMS.dt, 0.3, 3.0 + 0.3 * i * PARAMS.dt, 0.3, 0.0, age=age)
            assert r.status == OPTIMAL and r.u == 0.2
        assert f.learned_samples == sm.n_samples(f._estimator())
        return f.learned_samples, f.skipped_samples, f.parameter_box()

    taken, skipped, box = samples([0.02, 0.04, 0.02, 0.03, 0.01, 0.04, 0.02, 0.035])
    assert (taken, skipped) == (0, 7) and box == pytest.approx((0.05, 0.5, 0.8, 2.0), rel=1e-9)
    taken, skipped, box = samples([0.03] * 8)
    assert (taken, skipped) == (7, 0) and box[3] - box[2] < 0.25  # the prior: 1.2
    # a stale age is the fallback (real_row "stale"), not a sample skipped for its stamp
    f = CruiseFilter(PARAMS, mode=MODE)
    f.filter_command(0.2, 0.0, 0.3, 3.0, 0.3, 0.0, age=0.03)
    for stale in (math.nan, -0.01, 0.5):
        r = f.filter_command(0.2, 0.0, 0.3, 3.0, 0.3, 0.0, age=stale)
        assert r.status == INVALID_INPUT and f.real_row == "stale" and f.skipped_samples == 0
