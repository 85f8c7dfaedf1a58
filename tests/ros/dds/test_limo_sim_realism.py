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
