"""The real robot's plant (command delay, second pole) and simulate() on it: against solve_ivp."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from safefilter import PAPER, FrontCar, simulate
from safefilter.cruise.params import Scenario
from safefilter.cruise.plant import front_trajectory, step_cost, zoh_step
from safefilter.cruise.true_plant import TruePlant
from safefilter.tools.simulation import FINE, rollout

Q, R, V_REF = 1.0, 0.5, 0.6


def _reference(tau, k, tau2, delay, v0, commands, t_end, times):
    """solve_ivp of [p, w, v, cost] with the command in force switched at send time + delay."""
    switches = [(-math.inf, v0 / k)] + [(t + delay, u) for t, u in commands]

    def u_at(t):
        return [u for ts, u in switches if ts <= t][-1]

    # integrate piece by piece so that no step straddles a switch
    cuts = sorted({0.0, t_end, *(ts for ts, _ in switches[1:] if 0.0 < ts < t_end), *times})
    y = np.array([0.0, v0, v0, 0.0])
    out = {}
    for a, b in zip(cuts[:-1], cuts[1:]):
        u = u_at(a)

        def g(t, z, u=u):
            w_dot = (k * u - z[1]) / tau
            v_dot = (z[1] - z[2]) / tau2 if tau2 > 0.0 else (k * u - z[2]) / tau
            return [z[2], w_dot, v_dot, Q * (z[2] - V_REF) ** 2 + R * v_dot * v_dot]

        y = solve_ivp(g, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        out[b] = y.copy()
    return out


@pytest.mark.parametrize("tau, k, tau2, delay", [(0.1, 1.4, 0.03, 0.047), (0.3, 0.9, 0.01, 0.1), (0.05, 2.0, 0.05, 0.0),
                                                 (0.2, 1.2, 0.0, 0.063)])
def test_true_plant_matches_solve_ivp(tau, k, tau2, delay):
    """Delayed, second-order plant (and the cost) against an independent integrator, at times
    that are not the switch times (a delay that is not a multiple of dt splits the hold)."""
    rng = np.random.default_rng(4)
    dt = 0.1
    commands = [(i * dt, float(u)) for i, u in enumerate(rng.uniform(0.0, 0.4, 12))]
    times = [0.013 + 0.097 * j for j in range(12)]
    ref = _reference(tau, k, tau2, delay, 0.5, commands, 1.2, times)
    plant = TruePlant(tau, k, tau2, delay, 0.0, 0.5, Q, R, V_REF)
    events = sorted([(t, "cmd", u) for t, u in commands] + [(t, "look", None) for t in times], key=lambda e: (e[0], e[1] == "look"))
    for t, kind, u in events:
        plant.advance(t)
        if kind == "cmd":
            plant.command(t, u)
        else:
            np.testing.assert_allclose([plant.p, plant.w, plant.v], ref[t][:3], rtol=1e-9, atol=1e-11)
            assert plant.cost == pytest.approx(ref[t][3], rel=1e-8, abs=1e-11)


def test_true_plant_first_order_without_delay_is_the_closed_form():
    plant = TruePlant(0.1, 1.4, 0.0, 0.0, 0.0, 0.5, Q, R, V_REF)
    p, v, cost = 0.0, 0.5, 0.0
    for i, u in enumerate([0.3, 0.0, 0.4, 0.1]):
        plant.command(0.1 * i, u)
        plant.advance(0.1 * (i + 1))
        cost += step_cost(v, u, 0.1, 0.1, 1.4, Q, R, V_REF)
        p, v = zoh_step(p, v, u, 0.1, 0.1, 1.4)
        assert (plant.p, plant.v) == pytest.approx((p, v), rel=1e-13, abs=1e-15)
    assert plant.cost == pytest.approx(cost, rel=1e-12)


def test_a_delayed_command_has_no_effect_before_it_is_in_force():
    """Until t + delay the robot keeps cruising on the command it had (v0/k): v stays v0."""
    plant = TruePlant(0.1, 1.4, 0.02, 0.08, 0.0, 0.5)
    plant.command(0.0, 0.0)
    plant.advance(0.08)
    assert plant.v == pytest.approx(0.5, abs=1e-14) and plant.p == pytest.approx(0.04, abs=1e-14)
    plant.advance(0.1)
    assert plant.v < 0.5 - 1e-4


@pytest.mark.parametrize("field, value", [("cmd_delay", -0.01), ("tau2", math.nan), ("odom_latency", -1.0),
                                          ("odom_rate", math.inf), ("odom_jitter", -0.1), ("tau2", 1e-6)])
def test_bad_realism_fields_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PAPER.replace(**{field: value})


def test_bad_command_names_the_field():
    with pytest.raises(ValueError, match="command"):
        simulate(PAPER, command="fast")


REAL = PAPER.replace(cmd_delay=0.047, tau2=0.03, odom_latency=0.04, odom_rate=33.0, odom_jitter=0.01,
                     front=FrontCar(profile="braking", p0=4.0, v0=0.3, t_brake=3.0, decel=0.8))


def test_simulate_on_the_true_plant_is_the_plant_under_the_commands_sent():
    """The sampled states, the cost and c at FINE points per hold are those of the true plant
    driven by the run's own commands (solve_ivp), and the odometry the filter got is the
    state at its stamp, stamped latency .. latency + jitter + 1/rate before the tick."""
    tr = simulate(REAL, mode="robust")
    n = tr.u.size
    dt = REAL.params.dt
    commands = [(i * dt, float(u)) for i, u in enumerate(tr.u)]
    stamps = [float(s) for s in tr.odom_stamp if s > 0.0]
    fine = [float(t) for t in tr.t_fine[1:]]
    ref = _reference(REAL.tau_hat, REAL.k_hat, REAL.tau2, REAL.cmd_delay, REAL.v0, commands, n * dt, fine + stamps)
    p_ref = np.array([0.0] + [ref[t][0] for t in fine])
    np.testing.assert_allclose(tr.p, p_ref[::FINE], atol=1e-10)
    pf_fine, _, _ = front_trajectory(REAL.front, tr.t_fine)
    np.testing.assert_allclose(tr.c_fine, tr.params.delta - tr.params.xi * (pf_fine - p_ref), atol=1e-10)
    cost = ref[n * dt][3] + tr.params.h * (ref[n * dt][2] - tr.params.v_ref) ** 2
    assert tr.J_act == pytest.approx(cost, rel=1e-8)
    age = tr.t - tr.odom_stamp
    assert np.all(age >= REAL.odom_latency - 1e-12)
    assert np.all(age <= REAL.odom_latency + REAL.odom_jitter + 1.0 / REAL.odom_rate + 1e-12)
    for i in range(n):
        s = float(tr.odom_stamp[i])
        p_at = REAL.p0 + REAL.v0 * s if s <= 0.0 else ref[s][0]
        assert tr.p_meas[i] == pytest.approx(p_at, abs=1e-10)


def test_external_command_is_filtered_and_pushes():
    """``command=u_max``: the nominal is u_max every tick, and the filter still brakes when it must."""
    sc = PAPER.replace(front=FrontCar(profile="braking", p0=3.0, v0=0.3, t_brake=2.0, decel=1.0),
                       params=PAPER.params.replace(u_min=0.0))
    tr = simulate(sc, mode="hocbf", command=sc.params.u_max)
    assert np.all(tr.u_nom == sc.params.u_max)
    assert np.min(tr.u) < sc.params.u_max - 0.1


def test_zero_conditions_reproduce_the_paper_plant():
    """The true-plant path with conditions of 1e-10 s agrees with the closed-form path (same noise)."""
    base = PAPER.replace(v_noise=0.01, seed=3)
    a = simulate(base, mode="hocbf")
    b = simulate(base.replace(odom_latency=1e-10, cmd_delay=1e-10), mode="hocbf")
    assert not base.realistic and base.replace(odom_latency=1e-10).realistic
    np.testing.assert_allclose(b.p, a.p, atol=1e-8)
    np.testing.assert_allclose(b.c_fine, a.c_fine, atol=1e-8)
    assert b.J_act == pytest.approx(a.J_act, rel=1e-8)


def test_rollout_on_a_delayed_plant_waits_for_the_delay():
    sc = PAPER.replace(cmd_delay=0.25)
    p, v, _ = rollout(sc, np.zeros(10))
    np.testing.assert_allclose(v[:3], 0.5, atol=1e-14)  # t = 0, 0.1, 0.2 < 0.25
    assert v[3] < 0.5
    assert isinstance(sc, Scenario)
