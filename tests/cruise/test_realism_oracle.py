"""The prototype of the real robot's rows (tests/cruise/realism_oracle.py) in closed loop on the
simulated real robot: 0 crossings at 20 points per hold where today's filter crosses."""

import numpy as np
import pytest

from safefilter.cruise.params import CruiseParams
from safefilter.names import RELAXED
from safefilter.tools.simulation import simulate, simulate_law
from safefilter.tools.study import StudyConfig, draw_scenario
from tests.cruise.realism_oracle import RealRows

PARAMS = CruiseParams(sampling="exact", alpha1=30.0, T=20.0)
NOISY = StudyConfig(plants=4, params=PARAMS, v_noise=0.002, p_noise=0.002, front_decel=(1.5, 1.5))
HARD = StudyConfig(plants=2, params=PARAMS, front_decel=(1.5, 1.5), front_gap=(2.5, 2.5), front_speed=(0.3, 0.3))


# The simulated plants here keep one delay for the run: the prototype checks that model alone
# (``per_command=False``, a third of the time); tests/cruise/test_real_rows.py compares the
# compiled row with its per-command check.
def _prototype(sc, cp):
    return RealRows(cp, tau2_max=0.05, delay=(0.0, 0.1), front_decel_max=1.5, v0=sc.v0, per_command=False)


@pytest.mark.parametrize("config, i, condition, today", [
    (HARD, 1, "front_braking_pushy", "hocbf"),   # the front brakes at 1.5 m/s^2 inside a hold, u_max pushed
    (NOISY, 1, "command_delay", "robust"),       # 20-100 ms of delay, the front braking, u_max pushed
])
def test_no_crossing_where_today_s_filter_crosses(config, i, condition, today):
    sc = draw_scenario(config, i, condition)
    if not condition.startswith("front_braking"):
        sc = sc.replace(front=draw_scenario(config, i, "front_braking").front)
    cp = config.controller_params("receding")
    before = simulate(sc, mode=today, params=cp, command=cp.u_max)
    assert before.max_c_between > 0.0  # what the prototype is for
    law = _prototype(sc, cp)
    tr = simulate_law(sc, law, cp)
    assert tr.max_c_between <= 0.0
    assert np.all(tr.u_nom == cp.u_max) and np.all(tr.u <= cp.u_max)
    # not stuck: it closes up on the stopped front to within the noise margins
    assert tr.v_f[-1] == 0.0 and tr.c[-1] > -0.01


@pytest.mark.parametrize("condition", ["odometry_latency", "second_pole"])
def test_no_crossing_with_stale_odometry_or_a_second_pole_behind_a_braking_front(condition):
    for i in range(2):
        sc = draw_scenario(NOISY, i, condition).replace(front=draw_scenario(NOISY, i, "front_braking").front)
        cp = NOISY.controller_params("receding")
        tr = simulate_law(sc, _prototype(sc, cp), cp)
        assert tr.max_c_between <= 0.0 and tr.c[-1] > -0.01


def test_u_without_a_stop_is_relaxed_with_a_diagnostic():
    """k*u_min > 0 cannot be safe behind a front that may stop: every row fails, u_min is sent."""
    cp = PARAMS.replace(u_min=0.1, tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)
    law = RealRows(cp, front_decel_max=1.5, v0=0.5)
    u, _, status = law.step(0.0, 0.0, 0.0, 0.5, 4.0, 0.2)
    assert status == RELAXED and u == cp.u_min
    assert "no stop" in law.diagnostic
    with pytest.raises(ValueError, match="front_decel_max"):
        RealRows(cp, front_decel_max=0.0)


def test_the_rows_predict_over_the_delay():
    """100 ms of delay behind a front braking at 1.5 m/s^2 2.5 m ahead, u_max pushed: the rows on
    the state the command will meet hold the line; rows on the state at the tick (delay 0) cross."""
    sc = draw_scenario(HARD, 1, "front_braking_pushy").replace(cmd_delay=0.1)
    cp = HARD.controller_params("receding")
    law = RealRows(cp, delay=(0.0, 0.1), front_decel_max=1.5, v0=sc.v0, per_command=False)
    tr = simulate_law(sc, law, cp)
    assert tr.max_c_between <= 0.0 and law.relaxed == 0
    blind = simulate_law(sc, RealRows(cp, delay=(0.0, 0.0), front_decel_max=1.5, v0=sc.v0, per_command=False), cp)
    assert blind.max_c_between > 0.01


def test_the_rows_hold_behind_a_front_that_brakes_harder_than_the_ego_can():
    """The slowest plant of the box (tau = 0.5) follows a front at 0.6 m/s that brakes at 1.5 m/s^2
    inside a hold; u_max pushed. Braking with u = 0 the ego decelerates at v/tau = 1.2 m/s^2 at most:
    only rows that keep its stopping point behind the front's hold the line (RSS's rule); today's crosses."""
    from safefilter.cruise.params import FrontCar

    cp = HARD.controller_params("receding")
    sc = draw_scenario(HARD, 1, "front_braking_pushy").replace(
        tau_hat=0.5, k_hat=2.0, front=FrontCar(profile="braking", p0=3.0, v0=0.6, t_brake=14.05, decel=1.5))
    assert simulate(sc, mode="robust", params=cp, command=cp.u_max).max_c_between > 0.01
    tr = simulate_law(sc, _prototype(sc, cp), cp)
    assert tr.max_c_between <= 0.0 and tr.c[-1] > -0.01
