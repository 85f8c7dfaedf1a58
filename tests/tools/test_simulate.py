"""Plant (exact ZOH, exact step cost), front car, simulate(): against independent integrators."""

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.linalg import expm

from safefilter import PAPER, CruiseParams, FrontCar, simulate
from safefilter.core import OPTIMAL, RELAXED
from safefilter.cruise.plant import front_state, step_cost, step_cost_matrix, zoh_matrices, zoh_step
from safefilter.tools.simulation import rollout

CASES = [  # (p, v, u, dt, tau, k)
    (0.0, 0.5, 0.4, 0.1, 0.1, 1.4),
    (1.3, 0.2, 0.1, 0.1, 0.3, 1.2),
    (-2.0, 0.9, 0.0, 0.05, 2.0, 0.7),
    (0.5, -0.3, 1.0, 3.0, 0.1, 1.0),  # dt >> tau
]


def _ode(tau, k, u, q=0.0, r=0.0, v_ref=0.0):
    def f(t, y):
        a = (k * u - y[1]) / tau
        return [y[1], a, q * (y[1] - v_ref) ** 2 + r * a * a]

    return f


def _augmented_expm(p, v, u, dt, tau, k):
    """State after the hold from expm of [[A, B], [0, 0]]*dt (independent of the closed form)."""
    m = np.array([[0.0, 1.0, 0.0], [0.0, -1.0 / tau, k / tau], [0.0, 0.0, 0.0]])
    return expm(m * dt) @ np.array([p, v, u])


@pytest.mark.parametrize("p, v, u, dt, tau, k", CASES)
def test_zoh_step_matches_solve_ivp_and_expm(p, v, u, dt, tau, k):
    sol = solve_ivp(_ode(tau, k, u), (0.0, dt), [p, v, 0.0], method="DOP853", rtol=1e-13, atol=1e-14)
    p1, v1 = zoh_step(p, v, u, dt, tau, k)
    assert p1 == pytest.approx(sol.y[0, -1], rel=1e-11, abs=1e-13)
    assert v1 == pytest.approx(sol.y[1, -1], rel=1e-11, abs=1e-13)
    ref = _augmented_expm(p, v, u, dt, tau, k)
    assert p1 == pytest.approx(ref[0], rel=1e-13, abs=1e-15)
    assert v1 == pytest.approx(ref[1], rel=1e-13, abs=1e-15)
    A, B = zoh_matrices(dt, tau, k)
    np.testing.assert_allclose(A @ [p, v] + B * u, ref[:2], rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("x", [1e-12, 1e-9, 1e-6, 1e-3, 9.99e-3, 1.001e-2, 0.5, 5.0])
def test_zoh_step_is_accurate_to_a_few_ulps_for_any_dt_over_tau(x):
    """Against the exact solution in rational arithmetic (exp(-x) by its Taylor series):
    no loss of digits for tiny ``dt/tau`` (where ``1 - exp(-x)`` would cancel)."""
    tau, k, u, p, v = 0.2, 1.3, 0.9, 0.7, 0.1
    dt = x * tau
    F = [Fraction(z) for z in (tau, k, u, p, v, dt)]
    tau_f, k_f, u_f, p_f, v_f, dt_f = F
    xf = dt_f / tau_f
    e = sum((-xf) ** n / math.factorial(n) for n in range(80))  # exp(-x), |error| < x^80/80!
    d = v_f - k_f * u_f
    v_exact = k_f * u_f + d * e
    p_exact = p_f + k_f * u_f * dt_f + d * tau_f * (1 - e)
    p1, v1 = zoh_step(p, v, u, dt, tau, k)
    assert abs(Fraction(p1) - p_exact) <= 4 * math.ulp(p1)
    assert abs(Fraction(v1) - v_exact) <= 4 * math.ulp(v1)
    # the displacement beyond v*dt is O(x^2); with p = 0 it is kept to full relative precision
    p0_1, _ = zoh_step(0.0, v, u, dt, tau, k)
    lag_exact = float(p_exact - p_f - v_f * dt_f)
    lag = p0_1 - v * dt
    assert abs(lag - lag_exact) <= 4 * math.ulp(p0_1) + 4 * math.ulp(v * dt)


def test_zoh_step_broadcasts_over_arrays():
    u = np.linspace(0.0, 0.4, 5)
    p1, v1 = zoh_step(0.0, 0.5, u, 0.1, 0.1, 1.4)
    for i, ui in enumerate(u):
        assert (p1[i], v1[i]) == pytest.approx(zoh_step(0.0, 0.5, float(ui), 0.1, 0.1, 1.4), rel=1e-15)


@pytest.mark.parametrize("p, v, u, dt, tau, k", CASES)
def test_step_cost_matches_quadrature(p, v, u, dt, tau, k):
    q, r, v_ref = 1.0, 0.5, 0.6
    sol = solve_ivp(_ode(tau, k, u, q, r, v_ref), (0.0, dt), [p, v, 0.0], method="DOP853", rtol=1e-13, atol=1e-15)
    got = step_cost(v, u, dt, tau, k, q, r, v_ref)
    assert got == pytest.approx(sol.y[2, -1], rel=1e-10, abs=1e-14)
    # and against adaptive quadrature of the closed-form trajectory's integrand
    dense = solve_ivp(_ode(tau, k, u), (0.0, dt), [p, v, 0.0], method="DOP853", rtol=1e-13, atol=1e-14,
                      dense_output=True)

    def integrand(t):
        vt = dense.sol(t)[1]
        return q * (vt - v_ref) ** 2 + r * ((k * u - vt) / tau) ** 2

    assert got == pytest.approx(quad(integrand, 0.0, dt, epsabs=1e-14, epsrel=1e-12, limit=200)[0], rel=1e-9)
    M = step_cost_matrix(dt, tau, k, q, r, v_ref)
    z = np.array([v, u, 1.0])
    assert z @ M @ z == pytest.approx(got, rel=1e-12, abs=1e-15)


def test_rollout_cost_matches_one_long_integration():
    rng = np.random.default_rng(3)
    u = rng.uniform(0.1, 0.4, 30)
    cp = PAPER.params.replace(T=3.0)
    p, v, J = rollout(PAPER, u, cp)
    y = np.array([PAPER.p0, PAPER.v0, 0.0])
    for ui in u:
        sol = solve_ivp(_ode(PAPER.tau_hat, PAPER.k_hat, ui, cp.q, cp.r, cp.v_ref), (0.0, cp.dt), y,
                        method="DOP853", rtol=1e-13, atol=1e-15)
        y = sol.y[:, -1]
    assert (p[-1], v[-1]) == pytest.approx((y[0], y[1]), rel=1e-10)
    assert J == pytest.approx(y[2] + cp.h * (y[1] - cp.v_ref) ** 2, rel=1e-10)


@pytest.mark.parametrize("profile", ["constant", "braking", "stop_and_go"])
def test_front_state_is_a_consistent_motion(profile):
    """p_f' = v_f and v_f' = a_f, checked by quadrature across every breakpoint."""
    front = FrontCar(profile=profile, p0=4.0, v0=0.3, t_brake=2.0, decel=0.2, stop_duration=1.5)
    ts = np.linspace(0.0, 12.0, 97)
    pts = [2.0, 3.5, 5.0, 6.5]
    for t0, t1 in zip(ts[:-1], ts[1:]):
        p0, v0, _ = front_state(front, t0)
        p1, v1, _ = front_state(front, t1)
        assert p1 - p0 == pytest.approx(quad(lambda s: front_state(front, s)[1], t0, t1, points=pts)[0], abs=1e-12)
        assert v1 - v0 == pytest.approx(quad(lambda s: front_state(front, s)[2], t0, t1, points=pts)[0], abs=1e-12)
        assert v1 >= 0.0


def test_front_state_braking_and_stop_and_go_by_hand():
    v0, dec, tb, stop = 0.3, 0.2, 2.0, 1.5
    br = FrontCar(profile="braking", p0=4.0, v0=v0, t_brake=tb, decel=dec)
    stop_p = 4.0 + v0 * tb + v0**2 / (2 * dec)  # distance to stop from v0 at dec
    assert front_state(br, 100.0) == pytest.approx((stop_p, 0.0, 0.0))
    assert front_state(br, tb)[2] == -dec  # right-continuous: the braking has begun
    sg = FrontCar(profile="stop_and_go", p0=4.0, v0=v0, t_brake=tb, decel=dec, stop_duration=stop)
    t_go = tb + v0 / dec + stop
    assert front_state(sg, t_go - 1e-9)[1] == 0.0
    assert front_state(sg, t_go)[2] == dec
    t_cruise = t_go + v0 / dec
    assert front_state(sg, t_cruise + 2.0) == pytest.approx((stop_p + v0**2 / (2 * dec) + 2.0 * v0, v0, 0.0))


def test_trajectory_lengths_and_state_consistency():
    tr = simulate(PAPER, mode="hocbf")
    n = round(PAPER.params.T / PAPER.params.dt)
    for name in ("t", "p", "v", "p_f", "v_f", "a_f", "c", "c_dot"):
        assert getattr(tr, name).shape == (n + 1,), name
    for name in ("u_nom", "u", "status", "slack"):
        assert getattr(tr, name).shape == (n,), name
    assert tr.t[-1] == pytest.approx(PAPER.params.T)
    # the recorded states are the exact plant response to the recorded commands
    p, v, J = rollout(PAPER, tr.u)
    np.testing.assert_allclose(tr.p, p, rtol=0, atol=1e-14)
    np.testing.assert_allclose(tr.v, v, rtol=0, atol=1e-14)
    assert tr.J_act == pytest.approx(J, rel=1e-14)
    assert np.all((tr.u >= PAPER.params.u_min) & (tr.u <= PAPER.params.u_max))


def test_paper_mode_reproduces_the_control_input_figure():
    """Both runs saturate at u_max, switch near 6.5-6.7 s to u_min, and agree on >= 95% of the ticks."""
    cp = PAPER.params
    opt = simulate(PAPER, mode="paper", controller=(0.1, 1.4))
    mb = simulate(PAPER, mode="paper", controller=(0.3, 1.2))
    for tr in (opt, mb):
        t_sw = tr.first_tick(tr.c >= 0.0)
        assert t_sw is not None and 6.5 - 1e-9 <= t_sw <= 6.7 + 1e-9, t_sw
        ticks = tr.t[:-1]
        before = (ticks >= 1.0) & (ticks < t_sw)
        after = ticks >= t_sw
        assert np.all(tr.u[before] == cp.u_max)
        assert np.all(tr.u[after] == cp.u_min)
        # after the switch U forces u above the constrained arc: the law is infeasible there
        assert np.all(tr.status[after] == RELAXED) and np.all(tr.status[ticks < t_sw] == OPTIMAL)
    assert np.all(mb.u[mb.t[:-1] < 6.5] == cp.u_max)
    share = np.mean(opt.u == mb.u)
    assert share >= 0.95, share


def test_backends_agree_in_closed_loop():
    cp = PAPER.params.replace(u_min=0.0, alpha1=0.5, alpha2=0.5, tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4)
    sc = PAPER.replace(params=cp)
    for mode in ("hocbf", "robust"):
        a = simulate(sc, mode=mode, backend="numba")
        b = simulate(sc, mode=mode, backend="osqp")
        np.testing.assert_allclose(a.u, b.u, atol=1e-6)
        np.testing.assert_array_equal(a.status, b.status)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(mode="pid"), "mode"),
        (dict(backend="cvxpy"), "backend"),
        (dict(controller=(0.3,)), "controller"),
        (dict(controller=(-0.3, 1.2)), "controller"),
        (dict(controller=(0.3, 0.0)), "controller"),
        (dict(controller=(0.3, float("nan"))), "controller"),
        (dict(controller="ab"), "controller"),
        (dict(params={"tau": 0.3}), "params"),
        (dict(params=CruiseParams(T=0.04, dt=0.1)), "T"),
    ],
)
def test_bad_arguments_raise_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        simulate(PAPER, **kwargs)


@pytest.mark.parametrize(
    "change, field",
    [(dict(tau=-0.3), "tau"), (dict(dt=0.0), "dt"), (dict(u_min=0.5, u_max=0.4), "u_min"), (dict(k=0.0), "k")],
)
def test_bad_params_raise_value_error_naming_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        simulate(PAPER.replace(params=PAPER.params.replace(**change)))


def test_bad_scenario_raises():
    with pytest.raises(ValueError, match="scenario"):
        simulate(PAPER.params)
    with pytest.raises(ValueError, match="tau_hat"):
        simulate(PAPER.replace(tau_hat=-0.1))


@pytest.mark.parametrize("latency, stale", [(0.05, False), (0.08, True)])
def test_simulate_tells_the_real_robot_s_row_the_odometry_s_age(latency, stale):
    """With the real robot's row (preset ``real``, ``odom_latency_max = 0.06``) the simulation
    passes the odometry's age (tick time minus stamp) as the node does: 50 ms old odometry is
    accepted and the run stays behind the line; 80 ms old is the fallback (INVALID_INPUT) at
    every tick after the first messages arrive."""
    from safefilter.cruise.presets import preset
    from safefilter.names import INVALID_INPUT

    chosen = preset("real", T=3.0)
    sc = PAPER.replace(params=chosen.params, tau_hat=0.3, k_hat=1.2, v0=0.2, odom_latency=latency,
                       front=FrontCar(p0=3.0, v0=0.2))
    tr = simulate(sc, mode=chosen.mode, params=chosen.params)
    invalid = np.asarray(tr.status[5:]) == INVALID_INPUT
    assert invalid.all() if stale else not invalid.any()
    assert tr.max_c <= 0.0 and tr.max_c_between <= 0.0
