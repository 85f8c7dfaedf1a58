"""limo-sim as the real robot (command delay, second pole, stale odometry) against simulate(), over real DDS."""

import numpy as np
import pytest
from helpers import closed_loop, domain

from safefilter import PAPER
from safefilter.tools.simulation import simulate

DOMAIN = domain(73)
DT = PAPER.params.dt
TOL = 1e-9  # as in test_ros_closed_loop: CDR float64 unchanged, the time base to 1 ns


@pytest.mark.parametrize("real", [dict(cmd_delay=0.047, tau2=0.03, odom_latency=0.04),
                                  dict(cmd_delay=0.02, odom_latency=0.025, odom_rate=30.0)])
def test_delayed_second_order_robot_with_stale_odometry_matches_simulate(tmp_path, real):
    duration = 3.0
    n = int(round(duration / DT))
    bag, log = closed_loop(tmp_path, DOMAIN, {"mode": "hocbf"}, {"duration": duration, **real})
    ref = simulate(PAPER.replace(**real), mode="hocbf", controller=(PAPER.params.tau, PAPER.params.k))
    assert not log["missed"].any()
    np.testing.assert_allclose(log["u"][:n], ref.u[:n], rtol=0, atol=TOL)
    np.testing.assert_allclose(log["p"], ref.p[: n + 1], rtol=0, atol=TOL)
    np.testing.assert_allclose(log["v"], ref.v[: n + 1], rtol=0, atol=TOL)
    armed = bag["armed"]
    # the node was given the odometry simulate's filter was given, stamped so
    t0 = bag["diag_t"][armed][0]
    np.testing.assert_allclose(bag["ego_stamp"][armed][:n] - t0, ref.odom_stamp[:n], rtol=0, atol=1e-9)
    assert np.all(bag["diag_t"][armed][:n] - bag["ego_stamp"][armed][:n] >= real["odom_latency"] - 1e-9)


@pytest.mark.parametrize("odom_latency,fallback", [(0.05, False), (0.08, True)])
def test_the_real_preset_over_dds_keeps_the_gap_behind_a_braking_front(tmp_path, odom_latency, fallback):
    """The node on ``preset: real`` (the real robot's row, fed the odometry's age from its header stamp)
    behind limo-sim as a delayed, second-order robot with stale odometry, following a front that brakes
    at 1.2 m/s^2 to a stop: the true gap stays above delta/xi at every tick, and the node sends no
    fallback while the odometry is within odom_latency_max (0.06 s). Odometry older than that is the
    fallback at every armed tick, with the diagnostic that says why. (The node estimates a_f from the
    front's odometry, simulate() is given it, so their commands differ while the front brakes.)"""
    from safefilter.cruise.params import FrontCar
    from safefilter.cruise.presets import preset

    params, _ = preset("real")
    front = FrontCar(profile="braking", p0=2.0, v0=0.3, t_brake=3.0, decel=1.2, stop_duration=100.0)
    sim = {"duration": 12.0, "cmd_delay": 0.06, "tau2": 0.03, "odom_latency": odom_latency,
           "front_profile": front.profile, "front_p0": front.p0, "front_v0": front.v0, "front_t_brake": front.t_brake,
           "front_decel": front.decel, "front_stop_duration": front.stop_duration}
    bag, log = closed_loop(tmp_path, DOMAIN, {"preset": "real"}, sim)
    assert not log["missed"].any()
    c = params.delta - params.xi * (log["p_f"] - log["p"])
    assert np.max(c) <= 0.0, np.max(c)
    armed = bag["armed"]
    assert armed.sum() >= 100
    stale = np.array(["odometry stamped" in m for m in np.array(bag["message"], dtype=object)[armed]])
    levels = bag["level"][armed]
    if fallback:
        assert stale.all() and (levels == 2).all()
        assert np.max(np.abs(bag["u"][armed])) == 0.0  # the fallback: the stop (u_min = 0)
    else:
        assert not stale.any() and (levels < 2).all()
        assert log["p"][-1] > 1.0  # it drove, up to the stopped front
