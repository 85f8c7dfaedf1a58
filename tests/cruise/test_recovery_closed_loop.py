"""The learned mode on the simulated real robot (docs/realism.md): a disturbance bound keeps the plant
unfalsified, and a falsified model recovers and keeps the robot safe and moving (docs/design.md 6.4).

The study's plants and conditions (safefilter.tools.study), the recommended setup (preset
``learned``: adaptive, exact rows, the predictive plan) with the noise bounds told and
``falsify_after = 3``; ``c`` at the samples and 20 points per hold."""

import math

import numpy as np
import pytest

from safefilter import CruiseFilter, FrontCar, preset
from safefilter.cruise.plant import zoh_step
from safefilter.tools.identify import Run
from safefilter.tools.identify.report import real_robot_bounds
from safefilter.tools.simulation import simulate
from safefilter.tools.study import STUCK_SPEED, StudyConfig, draw_scenario

NOISE = 0.002
CONDITIONS = ("command_delay", "second_pole", "odometry_latency")
PLANTS = 4
LEARNED, _ = preset("learned", falsify_after=3)
CONFIG = StudyConfig(plants=PLANTS, v_noise=NOISE, p_noise=NOISE, modes=("adaptive",), nominals=("predictive",),
                     params=LEARNED)
PRIOR = (CONFIG.tau_range[0], CONFIG.tau_range[1], CONFIG.k_range[0], CONFIG.k_range[1])


def _params(sc, **changes):
    return CONFIG.controller_params("predictive", (sc.tau_hat, sc.k_hat), "adaptive").replace(**changes)


def _runs():
    return [(i, condition, draw_scenario(CONFIG, i, condition)) for condition in CONDITIONS for i in range(PLANTS)]


def _identified_bound(sc, seed):
    """``safefilter identify --bounds`` on a recorded run of the same robot: staircase commands on a
    free road (another run than the one the filter then drives)."""
    levels = np.random.default_rng(seed).uniform(0.0, 0.4, 60)
    recorded = sc.replace(params=sc.params.replace(T=30.0), front=FrontCar(profile="constant", p0=50.0, v0=0.5),
                          seed=seed)
    tr = simulate(recorded, mode="robust", params=recorded.params.replace(sampling="exact"),
                  command=lambda t: float(levels[int(t / 0.5) % 60]))
    run = Run(tr.t, tr.v_meas, np.append(tr.u, np.nan), np.ones(tr.u.size, bool), tr.params.dt, "simulated")
    return real_robot_bounds(run, NOISE, PRIOR)["v_disturbance_bound"]


def test_with_the_identified_disturbance_bound_the_real_plant_is_never_falsified():
    told_noise, told_bound = [], []
    for i, condition, sc in _runs():
        w = _identified_bound(sc, seed=1000 + i)
        assert w > 0.0, (condition, i, w)
        stop = dict(falsify_recovery="stop")
        told_noise.append(simulate(sc, mode="adaptive", params=_params(sc, **stop)).falsified)
        tr = simulate(sc, mode="adaptive", params=_params(sc, v_disturbance_bound=w, **stop))
        told_bound.append(tr.falsified)
        assert not tr.falsified, f"{condition} plant {i}: falsified with the identified bound {w:.4g}"
        assert tr.max_c_between <= 0.0
    # told the noise bound only, most of the same runs falsify (the baseline of docs/realism.md)
    assert sum(told_noise) >= len(told_noise) // 2, told_noise
    assert not any(told_bound)


def test_a_falsified_model_recovers_and_the_robot_stays_safe_and_moving():
    recovered = 0
    for i, condition, sc in _runs():
        stop = simulate(sc, mode="adaptive", params=_params(sc, falsify_recovery="stop"))
        tr = simulate(sc, mode="adaptive", params=_params(sc, falsify_recovery="relearn"))
        where = f"{condition} plant {i}"
        assert tr.max_c <= 0.0 and tr.max_c_between <= 0.0, where  # at samples and 20 points per hold
        assert not tr.falsified, where
        if stop.falsified:
            recovered += 1
            assert tr.recoveries >= 1, where
        # free road ahead (a constant front): not stopped at the end, and the fallback only briefly
        assert tr.v[-1] > STUCK_SPEED, where
        fallback = np.count_nonzero(tr.status == 2) / tr.u.size
        assert fallback <= 0.05, (where, fallback)
        assert tr.J_act <= stop.J_act * (1.0 + 1e-9) or not stop.falsified, where
    assert recovered >= len(CONDITIONS) * PLANTS // 2  # (so the recovery was exercised)


def test_the_rows_after_a_recovery_are_the_robust_rows_of_the_prior_box():
    """At the tick of a recovery the set is the prior box again: the rows are those ``robust`` computes
    on the prior box at the same measurement, safe for every plant of it (Theorem 2), whatever the
    data before were."""
    params = LEARNED.replace(tau=0.3, k=1.2, u_min=0.0, v_noise_bound=NOISE, p_noise_bound=NOISE, v_disturbance_max=1.0)
    learner = CruiseFilter(params, mode="adaptive")
    plant = (0.1, 1.4)
    p, v, u_prev, p_f, v_f = 0.0, 0.5, 0.5 / plant[1], 4.0, 0.2
    rng = np.random.default_rng(0)
    seen = 0
    for i in range(150):
        meas = (p + rng.uniform(-NOISE, NOISE), v + rng.uniform(-NOISE, NOISE), p_f, v_f, 0.0)
        r = learner.step(i * 0.1, *meas)
        if learner.model_recoveries > seen:
            seen = learner.model_recoveries
            assert r.status != 2
            assert learner.parameter_box() == pytest.approx(PRIOR, rel=1e-12)
            robust = CruiseFilter(params, mode="robust")
            robust.step(i * 0.1, *meas)
            (g, h), (g_r, h_r) = learner.rows, robust.rows
            order, order_r = np.lexsort((h, g)), np.lexsort((h_r, g_r))
            np.testing.assert_allclose(g[order], g_r[order_r], rtol=1e-12)
            np.testing.assert_allclose(h[order], h_r[order_r], rtol=1e-12, atol=1e-12)
        # the command in force one tick late: a 100 ms delay the first-order model does not have
        p, v = zoh_step(p, v, u_prev, 0.1, *plant)
        u_prev = r.u
        p_f += v_f * 0.1
    assert seen >= 1, "the delayed plant must falsify the model at least once"
    assert math.isfinite(learner.v_disturbance_bound) and learner.v_disturbance_bound > 0.0
