"""safety_filter and limo-sim as two processes over real DDS (loopback, private domain), under sim time.

Every run records the node's bag (record_path), so the bag path is exercised too.
"""

import math

import numpy as np
import pytest
from helpers import closed_loop, domain

from safefilter import PAPER
from safefilter.ros.logic import ERROR
from safefilter.tools.simulation import simulate

DOMAIN = domain(61)
DT = PAPER.params.dt

# Tolerance of the tick-by-tick comparison with simulate(): every number
# crosses DDS as a CDR float64 unchanged and the plant is the same closed
# form; the only difference is the node's time base s = (t_tick - t_arm) in
# integer nanoseconds of the ROS clock, vs i*dt in simulate (|ds| <= 1e-9 s,
# and |du/ds| < 1/s here). 1e-9 also catches an off-by-one-tick shift, which
# moves u by ~1e-2 on the unconstrained arc.
TOL = 1e-9


def _armed_ticks(bag):
    a = bag["armed"]
    return {k: (v[a] if isinstance(v, np.ndarray) and v.shape == a.shape else v) for k, v in bag.items()}


@pytest.mark.parametrize("mode", ["hocbf", "paper"])
def test_paper_scenario_matches_simulate_tick_by_tick(tmp_path, mode):
    n = int(round(PAPER.params.T / DT))
    bag, log = closed_loop(tmp_path, DOMAIN, {"mode": mode}, {"duration": PAPER.params.T})
    ref = simulate(PAPER, mode=mode, controller=(PAPER.params.tau, PAPER.params.k))

    # the emulator's record: commands it received and the plant states it produced
    assert len(log["t"]) == n + 1
    assert not log["missed"].any(), "a tick went by without a fresh command"
    np.testing.assert_allclose(log["u"][:n], ref.u, rtol=0, atol=TOL)
    np.testing.assert_allclose(log["p"], ref.p, rtol=0, atol=TOL)
    np.testing.assert_allclose(log["v"], ref.v, rtol=0, atol=TOL)
    np.testing.assert_allclose(log["p_f"], ref.p_f, rtol=0, atol=TOL)

    # the node's record: one command per tick, the time base, the stamps of the inputs used
    assert len(bag["cmd_u"]) == len(bag["diag_t"])
    np.testing.assert_array_equal(bag["cmd_u"], bag["u"])
    arm = _armed_ticks(bag)
    assert len(arm["s"]) >= n
    np.testing.assert_allclose(arm["s"][:n], ref.t[:n], rtol=0, atol=TOL)
    np.testing.assert_allclose(arm["u"][:n], ref.u, rtol=0, atol=TOL)
    np.testing.assert_allclose(arm["u_nom"][:n], ref.u_nom, rtol=0, atol=TOL)
    np.testing.assert_allclose(arm["c"][:n], ref.c[:n], rtol=0, atol=TOL)
    # each tick used the odometry of the state at that tick (not the previous one)
    np.testing.assert_allclose(arm["ego_stamp"], arm["diag_t"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(arm["front_stamp"], arm["diag_t"], rtol=0, atol=1e-9)
    assert np.all(np.isfinite(bag["cmd_u"]))

    if mode == "hocbf":
        from safefilter.tools.plot import plot_main

        out = tmp_path / "fig"
        assert plot_main([str(tmp_path / "run_bag"), "--out", str(out)]) == 0
        import matplotlib.image as mpimg

        for name in ("control_inputs.png", "positions.png"):
            img = mpimg.imread(out / name)
            assert img.shape[0] > 100 and img.shape[1] > 100
            assert float(np.std(img[..., :3])) > 0.01, f"{name} is blank"


def test_automatic_arming_at_arm_gap(tmp_path):
    arm_gap, creep = 3.5, 0.3
    bag, _ = closed_loop(
        tmp_path,
        DOMAIN,
        {"arm_gap": arm_gap, "fallback_command": creep},
        {"duration": 3.0, "arm": False},
    )
    armed = bag["armed"]
    assert armed.any(), "never armed"
    k = int(np.flatnonzero(armed)[0])
    assert armed[k:].all()
    assert k > 10, "armed during the frozen pre-roll, before the gap closed"
    before = slice(0, k)
    assert np.all(bag["gap"][before] > arm_gap)
    assert np.all(bag["u"][before] == creep)
    assert all(m == "waiting for arm" for m in bag["message"][:k])
    assert bag["gap"][k] <= arm_gap
    assert bag["s"][k] == 0.0
    np.testing.assert_allclose(np.diff(bag["s"][k:]), DT, atol=1e-9)
    u = bag["u"][k:]
    assert np.all((u >= PAPER.params.u_min) & (u <= PAPER.params.u_max))


def test_watchdog_dropout_and_nan_fallback_then_recovery(tmp_path):
    timeout, fallback = 0.35, 0.0
    bag, log = closed_loop(
        tmp_path,
        DOMAIN,
        {"input_timeout": timeout, "fallback_command": fallback},
        {
            "duration": 5.0,
            "front_drop_start": 1.0,
            "front_drop_end": 2.0,
            "front_nan_start": 3.0,
            "front_nan_end": 3.5,
        },
    )
    assert np.all(np.isfinite(bag["cmd_u"])) and np.all(np.isfinite(log["u"][:-1]))
    armed = np.flatnonzero(bag["armed"])
    t0 = bag["diag_t"][armed[0]]  # scenario t = 0
    k = np.round((bag["diag_t"] - t0) / DT).astype(int)  # scenario tick index
    err = bag["level"] == ERROR
    sel = (k >= 0) & (k < 50)
    # before the dropout: fine
    assert not err[(k >= 0) & (k < 10)].any()
    # dropout [1.0, 2.0): last front message stamped 0.9 -> ERROR within input_timeout + one tick
    first_err = int(k[sel & err & (k < 20)].min())
    assert 10 <= first_err <= int(math.floor((0.9 + timeout + DT) / DT + 1e-9))
    gap_ticks = sel & (k >= first_err) & (k < 20)
    assert err[gap_ticks].all()
    assert np.all(bag["u"][gap_ticks] == fallback) and np.all(bag["cmd_u"][gap_ticks] == fallback)
    assert all("front odometry stale" in bag["message"][i] for i in np.flatnonzero(gap_ticks))
    # messages back at 2.0: recovered (the filter commands again)
    back = sel & (k >= 20) & (k < 30)
    assert not err[back].any()
    assert np.all(bag["u"][back] >= PAPER.params.u_min)
    # NaN speed in [3.0, 3.5): ERROR + fallback on exactly those ticks, then recovery
    nan_ticks = sel & (k >= 30) & (k < 35)
    assert err[nan_ticks].all() and np.all(bag["cmd_u"][nan_ticks] == fallback)
    assert all("non-finite" in bag["message"][i] for i in np.flatnonzero(nan_ticks))
    after = sel & (k >= 35)
    assert after.sum() >= 10 and not err[after].any()
    assert np.all(bag["u"][after] >= PAPER.params.u_min)


@pytest.mark.parametrize("executor", ["single_threaded", "events"])
def test_publish_on_ego_one_command_per_odometry_stale_front_fallback_throttled_diagnostics(tmp_path, executor):
    """publish_on: ego, default diagnostics_period (1 s): a command computed in each ego odometry's
    callback; the front dropout still gives ERROR + fallback within input_timeout + one tick, and
    recovery; /diagnostics only on changes and once per period. Under both executors."""
    timeout, fallback = 0.35, 0.0
    bag, log = closed_loop(
        tmp_path,
        DOMAIN,
        {"publish_on": "ego", "input_timeout": timeout, "fallback_command": fallback, "diagnostics_period": 1.0,
         "executor": executor},
        # the clock before the odometry: the node's receipt times are the odometry's tick
        {"duration": 4.0, "front_drop_start": 1.0, "front_drop_end": 2.0, "clock_first": True},
    )
    assert not log["missed"].any(), "a tick went by without a command"
    ego_t, cmd_t, cmd_u = bag["ego_t"], bag["cmd_t"], bag["cmd_u"]
    assert len(ego_t) >= 40
    # one command per ego odometry, recorded at the node-clock time of the odometry (in its callback;
    # two odometries may share a clock value when /clock is processed after the next odometry)
    t_cmd, n_cmd = np.unique(cmd_t, return_counts=True)
    t_ego, n_ego = np.unique(ego_t, return_counts=True)
    np.testing.assert_array_equal(t_cmd, t_ego)
    np.testing.assert_array_equal(n_cmd, n_ego)
    # diagnostics are throttled (the level/message changes a few times only)
    assert 3 <= len(bag["diag_t"]) < len(cmd_t) // 3
    # the front dropout: the gap in the front odometry's receipt times
    gaps = np.flatnonzero(np.diff(bag["front_t"]) > 0.5)
    assert len(gaps) == 1
    last, back = bag["front_t"][gaps[0]], bag["front_t"][gaps[0] + 1]
    err = (bag["level"] == ERROR) & np.array(["front odometry stale" in m for m in bag["message"]])
    first_err = bag["diag_t"][err].min()
    assert last + timeout < first_err <= last + timeout + DT + 1e-6
    during = (cmd_t >= first_err) & (cmd_t < back)
    assert during.sum() >= 5 and np.all(cmd_u[during] == fallback)
    before = (cmd_t > bag["diag_t"][bag["armed"]].min()) & (cmd_t < last)
    assert before.sum() >= 5 and np.all(cmd_u[before] >= PAPER.params.u_min)
    # recovery reported at once (a level change), and the filter commands again
    ok_after = bag["diag_t"][(bag["level"] != ERROR) & (bag["diag_t"] > first_err)]
    assert len(ok_after) and ok_after.min() <= back + DT + 1e-6
    after = cmd_t > back + DT + 1e-6
    assert after.sum() >= 10 and np.all(cmd_u[after] >= PAPER.params.u_min)


def test_predictive_nominal_over_dds_matches_simulate(tmp_path):
    """``nominal: predictive`` set as a node parameter: the node plans the horizon QP each tick and the
    two-process loop reproduces simulate() with the same parameters tick by tick."""
    n = int(round(PAPER.params.T / DT))
    bag, log = closed_loop(tmp_path, DOMAIN, {"mode": "hocbf", "nominal": "predictive", "horizon": 12, "block": 6},
                           {"duration": PAPER.params.T})
    params = PAPER.params.replace(nominal="predictive", horizon=12, block=6)
    ref = simulate(PAPER, mode="hocbf", params=params)
    assert not log["missed"].any()
    np.testing.assert_allclose(log["u"][:n], ref.u, rtol=0, atol=TOL)
    np.testing.assert_allclose(log["p"], ref.p, rtol=0, atol=TOL)
    arm = _armed_ticks(bag)
    np.testing.assert_allclose(arm["u_nom"][:n], ref.u_nom, rtol=0, atol=TOL)
    # the plan, not the PMP arc: the PMP nominal asks for u_max over the first seconds here
    pmp = simulate(PAPER, mode="hocbf", params=PAPER.params)
    assert np.max(np.abs(ref.u_nom[:20] - pmp.u_nom[:20])) > 0.01
