"""``safefilter identify --bounds``: the command delay, the disturbance bound and the odometry timing,
tested on simulated runs of the real robot (safefilter.cruise.true_plant) and on a held-out run."""

import math

import numpy as np
import pytest
import yaml

from safefilter import PAPER, FrontCar
from safefilter.tools.identify import Run, main
from safefilter.tools.identify.bounds import MARGIN, disturbance_bound, fit_delay, odometry_timing
from safefilter.tools.identify.report import real_robot_bounds
from safefilter.tools.simulation import simulate

PRIOR = (0.05, 0.5, 0.8, 2.0)
PARAMS = PAPER.params.replace(T=30.0, u_min=0.0, tau_lo=PRIOR[0], tau_hi=PRIOR[1], k_lo=PRIOR[2], k_hi=PRIOR[3])
FAR = FrontCar(profile="constant", p0=50.0, v0=0.5)  # free road: the commands are the staircase's


def _staircase(seed):
    levels = np.random.default_rng(seed).uniform(0.0, 0.4, 60)
    return lambda t: float(levels[int(t / 0.5) % 60])


def _run(tr):
    return Run(tr.t, tr.v_meas, np.append(tr.u, np.nan), np.ones(tr.u.size, bool), tr.params.dt, "simulated")


def _recorded(seed, **real):
    sc = PAPER.replace(params=PARAMS, tau_hat=0.2, k_hat=1.3, front=FAR, seed=seed, **real)
    return simulate(sc, mode="robust", command=_staircase(seed))


def test_the_delay_is_found_on_the_grid_and_the_plant_with_it():
    """0.065 s is not a multiple of dt: the hold is split, and the fit must split it too."""
    fit = fit_delay(_run(_recorded(1, cmd_delay=0.065)))
    assert fit.delay == pytest.approx(0.065, abs=1e-12)
    assert fit.tau == pytest.approx(0.2, rel=1e-4) and fit.k == pytest.approx(1.3, rel=1e-4)
    assert fit.rms[np.argmin(np.abs(fit.grid - 0.065))] < 1e-6 < np.min(np.abs(fit.rms[np.abs(fit.grid - 0.065) > 0.004]))


def test_no_disturbance_is_needed_by_the_model_s_own_plant_and_some_by_a_delayed_one():
    plain = _run(_recorded(1, v_noise=0.002))
    assert disturbance_bound(plain, 0.002, PRIOR) <= 1e-9  # the true plant is in the set
    delayed = _run(_recorded(1, v_noise=0.002, cmd_delay=0.06))
    assert disturbance_bound(delayed, 0.002, PRIOR) > 0.01


def test_bounds_from_one_run_keep_a_held_out_run_of_the_same_robot_unfalsified():
    """Identified on a recorded run (staircase commands), used on another: the learned filter's own
    closed loop, other noise, a front it follows. Told only the noise bound it is falsified; told
    the identified bound it is not."""
    real = dict(cmd_delay=0.06, tau2=0.02, v_noise=0.002)
    train = _run(_recorded(1, **real))
    bounds = real_robot_bounds(train, 0.002, PRIOR)
    assert 0.06 <= bounds["input_delay"] <= MARGIN * 0.1
    held_out = _run(_recorded(2, **real))
    assert disturbance_bound(held_out, 0.002, PRIOR) <= bounds["v_disturbance_bound"]
    sc = PAPER.replace(params=PARAMS.replace(T=20.0), tau_hat=0.2, k_hat=1.3, seed=7,
                       front=FrontCar(profile="constant", p0=3.0, v0=0.15), **real)
    learned = dict(sampling="exact", alpha1=30.0, falsify_after=3, p_noise_bound=0.0)
    told_noise = simulate(sc, mode="adaptive", params=sc.params.replace(v_noise_bound=0.002, **learned))
    assert told_noise.falsified
    told_bounds = simulate(sc, mode="adaptive",
                           params=sc.params.replace(v_noise_bound=bounds["v_noise_bound_equivalent"], **learned))
    assert not told_bounds.falsified
    # the same through the filter's own parameter: the noise bound as it is, the disturbance on top
    told_disturbance = simulate(sc, mode="adaptive", params=sc.params.replace(
        v_noise_bound=bounds["v_noise_bound"], v_disturbance_bound=bounds["v_disturbance_bound"], **learned))
    assert not told_disturbance.falsified and told_disturbance.recoveries == 0


def test_odometry_latency_and_jitter_from_stamps():
    rng = np.random.default_rng(0)
    stamp = np.arange(300) / 30.0
    receipt = stamp + 0.04 + rng.uniform(0.0, 0.01, stamp.size)
    timing = odometry_timing(stamp, receipt)
    assert 0.04 <= timing["odom_latency_median"] <= 0.05
    assert 0.049 <= timing["odom_latency_max"] <= 0.05
    assert 0.009 <= timing["odom_jitter"] <= 0.01
    assert timing["odom_period"] == pytest.approx(1.0 / 30.0)


def test_identify_writes_the_bounds_into_identified_yaml(tmp_path):
    tr = _recorded(1, cmd_delay=0.06, v_noise=0.002)
    n = tr.u.size
    path = tmp_path / "run.npz"
    np.savez(path, t=tr.t, p=tr.p, v=tr.v, p_f=tr.p_f, v_f=tr.v_f, u=np.append(tr.u, np.nan),
             missed=np.zeros(n + 1, bool), p_meas=tr.p_meas, v_meas=tr.v_meas, nonfinite=np.zeros(n + 1, bool))
    rc = main([str(path), "--out", str(tmp_path / "out"), "--noise-bound", "0.002", "--bounds",
               "--prior", *map(str, PRIOR)])
    assert rc == 0
    doc = yaml.safe_load((tmp_path / "out" / "identified.yaml").read_text())
    found = doc["identified_bounds"]
    assert found["input_delay"] == pytest.approx(MARGIN * 0.06)
    assert found["v_disturbance_bound"] > 0.0 and math.isfinite(found["v_noise_bound_equivalent"])
    params = doc["safety_filter"]["ros__parameters"]
    assert set(params) == {"tau", "k", "tau_lo", "tau_hi", "k_lo", "k_hi", "v_noise_bound", "v_disturbance_bound"}
    # under the node's parameter names: they load straight into the node
    assert params["v_disturbance_bound"] == found["v_disturbance_bound"] and params["v_noise_bound"] == 0.002
    from safefilter.ros.config import NodeConfig

    cfg = NodeConfig.from_values({"mode": "adaptive", "sampling": "exact", **params})
    assert cfg.params.v_disturbance_bound == params["v_disturbance_bound"]
    assert params["tau_lo"] <= params["tau_hi"] and params["k_lo"] <= params["k_hi"]  # the set was not empty
