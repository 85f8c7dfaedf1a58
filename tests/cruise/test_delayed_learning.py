"""The adaptive set under a command delay and stale odometry (docs/design.md 6.1, Theorem 3'):
with the real robot's rows on, each sample's slab takes every command possibly in force over its
hold, so the true first-order plant stays in the learned box at every tick for every delay of the
interval told and every odometry age, constant or jittering by a few ms (the slab widened by the
skew); odometry whose ages jump by more (its own rate) gives no sample. The real row may then use
the learned box (docs/design.md 10.3)."""

import math

import numpy as np
import pytest

from safefilter import CruiseFilter
from safefilter.core import INVALID_INPUT, OPTIMAL
from safefilter.cruise.estimation import set_membership as sm
from safefilter.cruise.params import FrontCar, Scenario
from safefilter.cruise.presets import preset
from safefilter.tools.simulation import simulate
from tests.cruise.test_estimation import inside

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
    # each stamp 1-2 ms off its place: two ticks' ages differ, the slab is widened by the skew
    dict(cmd_delay=(0.0, 0.1), odom_latency=(0.02, 0.05), odom_jitter=(0.001, 0.002)),
], ids=["delay", "latency", "second_pole", "all", "stamp_jitter"])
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
    """Two ticks' stamps are ``dt`` apart when their ages agree: odometry whose ages jump by 10-20 ms
    (its own rate) does not cut the set (a slab widened by such a skew would hold nothing);
    odometry of a constant age, or of ages within ``TIMING_TOLERANCE`` (a timer's jitter), is
    learned from."""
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
    taken, skipped, jittered = samples([0.03, 0.0305, 0.0298, 0.0302, 0.0301, 0.0296, 0.03, 0.0304])
    assert (taken, skipped) == (7, 0) and box[3] - box[2] < jittered[3] - jittered[2] < 1.2  # wider, not the prior
    assert jittered[2] <= 1.5 <= jittered[3]
    # a stale age is the fallback (real_row "stale"), not a sample skipped for its stamp
    f = CruiseFilter(PARAMS, mode=MODE)
    f.filter_command(0.2, 0.0, 0.3, 3.0, 0.3, 0.0, age=0.03)
    for stale in (math.nan, -0.01, 0.5):
        r = f.filter_command(0.2, 0.0, 0.3, 3.0, 0.3, 0.0, age=stale)
        assert r.status == INVALID_INPUT and f.real_row == "stale" and f.skipped_samples == 0


def test_a_skewed_stamp_widens_the_slab_by_the_plants_rate():
    """Ages 1.9 ms apart (within ``TIMING_TOLERANCE``): the stamps are ``dt`` +- 1.9 ms apart, and a
    fast plant stepping between commands moves by up to ``1.9 ms * |v'|`` more or less
    than over ``dt``, several times the noise bound. The slab is widened by that (the prior box's
    ``|v'|`` bound), so the exact plant stays in the learned box at every tick, and it is learned.
    Told no delay, no second pole and a small noise bound (the speeds are exact), so that where the
    commands possibly in force (the last two: an age > 0) agree, the skew is what the slab must
    cover."""
    tau, k, dt = 0.3, 1.5, PARAMS.dt
    f = CruiseFilter(PARAMS.replace(input_delay_hi=0.0, tau2_max=0.0, v_noise_bound=1e-4), mode=MODE)
    speeds, commands = [0.3], []  # the speed at each tick; the command in force from each tick on

    def speed(s):  # the exact first-order response; before 0 the robot cruises at 0.3 m/s
        if s < 0.0:
            return 0.3
        j = min(int(s / dt), len(commands) - 1)
        return k * commands[j] + (speeds[j] - k * commands[j]) * math.exp(-(s - j * dt) / tau)

    for i in range(40):
        age = 0.0019 * (i % 2)
        commands.append(0.0)  # a placeholder: the command of this tick, once known, acts after the stamp
        v = speed(i * dt - age) if i else 0.3
        r = f.filter_command(0.4 if (i // 3) % 2 == 0 else 0.05, 0.3 * i * dt, v, 100.0, 0.3, 0.0, age=age)
        assert r.status == OPTIMAL
        commands[i] = r.u
        speeds.append(k * r.u + (speeds[i] - k * r.u) * math.exp(-dt / tau))
        assert inside(sm.vertices(f._estimator()), (math.exp(-dt / tau), k * -math.expm1(-dt / tau))), i
    tau_lo, tau_hi, k_lo, k_hi = f.parameter_box()
    assert f.learned_samples == 39 and f.skipped_samples == 0
    assert k_hi - k_lo < 1.0 and tau_hi - tau_lo < 0.3  # learned: the prior is 1.2 and 0.45 wide
