"""The real robot's row compiled (safefilter/cruise/real_rows.py, docs/design.md section 10): against
the Python prototype (tests/cruise/realism_oracle.py), the odometry's age, the configuration's
boundaries, the statuses."""

import math

import numpy as np
import pytest

from safefilter import CruiseFilter, CruiseParams
from safefilter.cruise import family
from safefilter.cruise import tick as ck
from safefilter.cruise.params import COMMAND_HISTORY
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED
from tests.cruise.realism_oracle import RealRows

BOX = dict(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)
BASE = CruiseParams(sampling="exact", alpha1=30.0, nominal="receding", u_min=0.0, u_max=0.4,
                    v_noise_bound=0.002, p_noise_bound=0.002, **BOX)
REAL = BASE.replace(front_decel_max=1.5, input_delay_lo=0.0, input_delay_hi=0.1, tau2_max=0.05,
                    odom_latency_max=0.06)
#: The prototype's time step [s]: its margin between grid points is v_max*STEP.
STEP = 0.001


def _with_history(cp, commands, v):
    """A robust filter whose last ticks sent ``commands`` (oldest first), none shown safe yet
    (each tick invalid: a stamp in the future), so the next tick checks its start too."""
    f = CruiseFilter(cp, mode="robust")
    for u in commands:
        assert f.filter_command(0.0, 0.0, v, 100.0, 0.3, 0.0, age=-1.0).status == INVALID_INPUT
        f.record_applied(u)
    return f


def test_the_rows_are_off_by_default_and_their_family_is_apart():
    assert not CruiseParams().real_rows
    assert "real" not in family.of_params(BASE, "robust").name
    assert family.of_params(REAL, "robust").name == "robust/exact/receding/real"
    f = CruiseFilter(BASE, mode="robust")
    f.step(0.0, 0.0, 0.4, 3.0, 0.3, 0.0)
    assert f.real_row == "off"
    # without the real rows an age other than 0 is not understood: invalid input, never an exception
    assert f.step(0.1, 0.0, 0.4, 3.0, 0.3, 0.0, age=0.02).status == INVALID_INPUT
    for age in (np.array([0.0, 0.1]), [0.0], None, math.nan, True):
        assert f.step(0.1, 0.0, 0.4, 3.0, 0.3, 0.0, age=age).status == INVALID_INPUT
        assert f.filter_command(0.3, 0.0, 0.4, 3.0, 0.3, 0.0, age=age).status == INVALID_INPUT
    assert f.step(0.1, 0.0, 0.4, 3.0, 0.3, 0.0, age=np.float64(0.0)).status != INVALID_INPUT


@pytest.mark.parametrize("tau2_max", [0.0, 0.05])
def test_the_compiled_row_is_the_prototype_s_on_the_safe_side(tau2_max):
    """Random states, histories, delay intervals and ages. The compiled bound ``h`` is never above
    the prototype's (which checks its grid of plants and delays exactly on a time grid, minus its
    margin ``v_max*STEP`` between grid points, worth ``v_max*STEP/(k_hi*dt)`` of command), and with
    a first-order plant it is below it by at most ``v_f^2/(2*D)/(k_hi*dt)``: the price of bounding the
    ego by its rest point ``P`` before the front has stopped (docs/design.md 10.3). Where the
    prototype finds the start of the trajectory unsafe (``-inf``), the compiled row says so."""
    rng = np.random.default_rng(17)
    dt, k_hi, decel = BASE.dt, BOX["k_hi"], 1.5
    compared = outside = informative = 0
    for _ in range(60):
        d_lo, d_hi = sorted(rng.choice([0.0, 0.02, 0.05, 0.1], 2))
        age_max = float(rng.choice([0.0, 0.03, 0.06]))
        cp = BASE.replace(front_decel_max=decel, input_delay_lo=d_lo, input_delay_hi=d_hi, odom_latency_max=age_max,
                          tau2_max=tau2_max)
        v = rng.uniform(0.0, 0.6)
        commands = rng.uniform(0.0, 0.4, 8)
        # the prototype's w (second pole) starts at v0 = v: the compiled bound starts from the worst
        f = _with_history(cp, commands, v)
        age = rng.uniform(0.0, age_max)
        gap, v_f = rng.uniform(1.2, 2.0), rng.uniform(0.0, 0.4)
        r = f.filter_command(cp.u_max, 0.0, v, gap, v_f, 0.0, age=age)
        h = f._mem[ck.REAL_BOUND]
        proto = RealRows(cp, tau2_max=tau2_max, delay=(d_lo, d_hi), front_decel_max=decel, tau_points=5,
                         delay_points=3, step=STEP, v0=v)
        t = len(commands) * dt
        proto.sent = [(j * dt, float(u)) for j, u in enumerate(commands)]
        h_proto = float(np.min(proto.rows(t, t - age, 0.0, v, gap, v_f)))
        if h_proto == -math.inf:
            assert f.real_row == "outside" and r.status == RELAXED and r.u == cp.u_min
            outside += 1
            continue
        if f.real_row == "outside":  # the compiled start check is the stricter one: h is below u_min
            assert h < cp.u_min
            outside += 1
            continue
        v_max = max(v, k_hi * cp.u_max) + cp.v_noise_bound
        assert h <= h_proto + v_max * STEP / (k_hi * dt) + 1e-9
        if tau2_max == 0.0:
            assert h_proto - h <= v_f ** 2 / (2 * decel) / (k_hi * dt) + 1e-9
        compared += 1
        informative += abs(h) < 2.0  # within a few U of the commands
        if r.status == OPTIMAL:
            assert r.u <= max(h, cp.u_min) + 1e-12
    assert compared >= 30 and informative >= 20 and outside >= 1


def test_an_older_measurement_gives_a_lower_bound_and_bad_ages_the_fallback():
    f = _with_history(REAL, [0.4] * 6, 0.4)
    bounds = []
    for age in (0.0, 0.03, 0.06):
        f2 = _with_history(REAL, [0.4] * 6, 0.4)
        f2.filter_command(0.4, 0.0, 0.4, 1.6, 0.2, 0.0, age=age)
        bounds.append(f2._mem[ck.REAL_BOUND])
    assert bounds[0] > bounds[1] > bounds[2]  # the ego moved on meanwhile, under commands >= 0
    head = int(f._mem[ck.REAL_HEAD])
    for age in (-1e-3, 0.0601, math.nan, None, "0.01"):
        r = f.filter_command(0.4, 0.0, 0.4, 1.6, 0.2, 0.0, age=age)
        assert r.status == INVALID_INPUT and r.u == REAL.u_min and f.real_row == "stale"
        # the fallback is what the robot was sent: it is in the history
        head = (head + 1) % COMMAND_HISTORY
        assert int(f._mem[ck.REAL_HEAD]) == head and f._mem[ck.REAL_U + head] == REAL.u_min
    assert f.filter_command(0.4, 0.0, 0.4, 1.6, 0.2, 0.0, age=0.06).status != INVALID_INPUT


def test_u_without_a_stop_is_relaxed_with_the_reason():
    """``u_min > 0`` never stops (Lemma C): behind a front that may stop no command is safe."""
    cp = REAL.replace(u_min=0.1)
    f = CruiseFilter(cp, mode="robust")
    for i in range(3):
        r = f.filter_command(0.4, 0.0, 0.3, 50.0, 0.3, 0.0)
        assert r.status == RELAXED and r.u == cp.u_min and f.real_row == "no stop"
        assert r.slack >= BOX["k_hi"] * cp.u_min  # the exact rows' g = xi*k: the slack is g*u_min at least


def test_record_applied_enters_the_prediction():
    lower = _with_history(REAL, [0.0] * 6, 0.2)
    higher = _with_history(REAL, [0.0] * 5 + [0.4], 0.2)
    for f in (lower, higher):
        f.filter_command(0.4, 0.0, 0.2, 1.6, 0.2, 0.0, age=0.03)
    assert higher._mem[ck.REAL_BOUND] < lower._mem[ck.REAL_BOUND]


def test_the_osqp_backend_keeps_the_same_history():
    rng = np.random.default_rng(3)
    a, b = CruiseFilter(REAL, mode="robust"), CruiseFilter(REAL, mode="robust", backend="osqp")
    p, p_f = 0.0, 2.5
    for i in range(40):
        age = rng.uniform(0, 0.06)
        ra = a.filter_command(0.4, p, 0.3, p_f, 0.3 if i < 20 else 0.0, 0.0, age=age)
        rb = b.filter_command(0.4, p, 0.3, p_f, 0.3 if i < 20 else 0.0, 0.0, age=age)
        assert ra.status == rb.status and ra.u == pytest.approx(rb.u, abs=1e-7)
        p += 0.03
        p_f += 0.03 if i < 20 else 0.0
    np.testing.assert_allclose(a._mem[ck.REAL_U:ck.REAL_U + COMMAND_HISTORY], b._mem[ck.REAL_U:ck.REAL_U + COMMAND_HISTORY], atol=1e-7)


@pytest.mark.parametrize("change, field", [
    (dict(input_delay_lo=-0.01), "input_delay_lo"),
    (dict(input_delay_hi=math.nan), "input_delay_hi"),
    (dict(input_delay_lo=0.1, input_delay_hi=0.05), "input_delay_lo"),
    (dict(input_delay_hi=7.0), "input_delay_hi"),  # beyond the 64 ticks of history the tick keeps
    (dict(odom_latency_max=-0.02), "odom_latency_max"),
    (dict(odom_latency_max=math.inf), "odom_latency_max"),
    (dict(tau2_max=-0.01), "tau2_max"),
    (dict(front_decel_max=math.nan), "front_decel_max"),
    (dict(front_decel_max=-1.0), "front_decel_max"),
    (dict(front_decel_max=0.0), "front_decel_max"),  # a delay told without the front's bound
    (dict(u_min=-0.1), "u_min"),
    (dict(tick_jitter_max=-0.001), "tick_jitter_max"),
    (dict(tick_jitter_max=0.05), "tick_jitter_max"),  # dt/2: ticks could meet
    (dict(tick_jitter_max=math.nan), "tick_jitter_max"),
])
def test_bad_values_name_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        REAL.replace(**change)


def test_the_paper_mode_refuses_the_real_rows():
    with pytest.raises(ValueError, match="front_decel_max"):
        CruiseFilter(REAL.replace(tau2_max=0.0, input_delay_hi=0.0, odom_latency_max=0.0), mode="paper")


def test_in_adaptive_mode_the_row_is_on_the_learned_box_unless_the_ticks_jitter():
    """Theorem 5 needs the plant in the row's box at every tick. The adaptive set keeps it under the
    delay told (its slabs take every command possibly in force, Theorem 3'), so the row is on the
    learned box; with jittered ticks the slabs' holds are not ``dt`` long, and the row stays on the
    prior. Fed the same measurements and commands: a jittery learner's row is the robust filter's on
    the prior box, tick for tick; the learner's is looser once its box has shrunk, and never tighter."""
    from safefilter.cruise.plant import zoh_step

    cp = REAL.replace(nominal="receding")
    learner, prior = CruiseFilter(cp, mode="adaptive"), CruiseFilter(cp, mode="robust")
    jittery = CruiseFilter(cp.replace(tick_jitter_max=0.004), mode="adaptive")
    jittery_prior = CruiseFilter(cp.replace(tick_jitter_max=0.004), mode="robust")
    p, v, p_f, dt = 0.0, 0.2, 4.0, cp.dt
    commands = 0.1 + 0.08 * np.sin(np.arange(60) * 0.7)  # rich enough to learn from
    looser = 0
    for i, u in enumerate(commands):
        front = (p_f + 0.3 * i * dt, 0.3, 0.0)
        results = [f.filter_command(float(u), p, v, *front, age=0.0) for f in (learner, prior, jittery, jittery_prior)]
        assert all(r.status == OPTIMAL and r.u == u for r in results)
        bound = [f._mem[ck.REAL_BOUND] for f in (learner, prior, jittery, jittery_prior)]
        assert bound[2] == pytest.approx(bound[3], rel=1e-12, abs=1e-12)
        assert bound[0] >= bound[1] - 1e-12
        looser += bound[0] > bound[1] + 0.01
        p, v = zoh_step(p, v, float(u), dt, 0.1, 1.5)
    tau_lo, tau_hi, k_lo, k_hi = learner.parameter_box()
    assert tau_lo <= 0.1 <= tau_hi < 0.3 and k_lo <= 1.5 <= k_hi and k_hi - k_lo < 0.5, learner.parameter_box()
    assert looser >= 30


def _rest_behind_a_stopped_front(cp, jitter, room=0.12):
    """The box's slowest, strongest plant (first order) sent 0.3 for 8 ticks, then 0.1 with the
    longest delay; that tick ran ``jitter`` late and the tick now runs ``jitter`` early, so the 0.3
    is in force ``2*jitter`` longer than the grid says. Now the row's bound is sent behind a front
    stopped ``room`` beyond the ego's rest point, and the next tick, ``jitter`` late, sends the stop:
    the largest ``c`` the ego comes to rest at, over each command's delay at either end."""
    from safefilter.cruise.true_plant import TruePlant

    dt, tau, k = cp.dt, cp.tau_hi, cp.k_hi
    d_lo, d_hi = cp.input_delay_lo, cp.input_delay_hi
    history, late = [0.3] * 8 + [0.1], [0.0] * 8 + [jitter]
    worst = -math.inf
    for d0 in (d_lo, d_hi):
        for d1 in (d_lo, d_hi):
            f = CruiseFilter(cp, mode="robust")
            plant = TruePlant(tau, k, 0.0, 0.0, 0.0, k * 0.3)
            last = None
            for i, u_nom in enumerate(history):
                t = i * dt + late[i]
                plant.advance(t)
                u = f.filter_command(u_nom, plant.p, plant.v, 1e3, 0.0, 0.0, age=0.0).u
                assert u == u_nom
                plant.cmd_delay = d_lo if last is None or u > last else d_hi  # a rise early, a fall late
                plant.command(t, u)
                last = u
            now = len(history) * dt - jitter
            plant.advance(now)
            p_f = plant.p + tau * plant.v + cp.delta / cp.xi + room
            r = f.filter_command(cp.u_max, plant.p, plant.v, p_f, 0.0, 0.0, age=0.0)
            assert f.real_row == "bound" and r.u == f._mem[ck.REAL_BOUND] and 0.0 < r.u < cp.u_max
            plant.cmd_delay = d0
            plant.command(now, r.u)
            plant.cmd_delay = d1
            plant.command((len(history) + 1) * dt + jitter, 0.0)
            plant.advance(now + 40.0 * tau)
            worst = max(worst, cp.delta - cp.xi * (p_f - plant.p))
    return worst


def test_the_row_told_the_tick_jitter_holds_where_one_not_told_crosses():
    """Ticks 10 ms off their grid (docs/design.md 10.3): the row told ``tick_jitter_max`` keeps the
    ego behind the stopped front whichever end each delay takes, by the noise bounds' 3 mm and no
    more; told none, it crosses by 18 mm."""
    # the shortest delay above 2*jitter: the new command then never waits for the 0.3's late fall
    jittery = REAL.replace(tau2_max=0.0, odom_latency_max=0.0, input_delay_lo=0.03)
    assert -0.0031 < _rest_behind_a_stopped_front(jittery.replace(tick_jitter_max=0.01), 0.01) <= 0.0
    assert _rest_behind_a_stopped_front(jittery, 0.01) > 0.015
    assert _rest_behind_a_stopped_front(jittery, 0.0) <= 0.0  # without the jitter the plain row holds


def _rest_after_a_rise(cp, jitter, room=0.02):
    """A known plant with a second pole, at rest, sent 0.4 after 30 ticks of 0; the tick now runs
    ``2*jitter`` after its grid place relative to that one, so ``w`` (the low-pass of ``k*u``) has
    risen longer than one ``dt``. The row's bound is sent behind a front stopped ``room`` beyond the
    rest point, then the stop a ``dt`` later: the ``c`` the ego comes to rest at."""
    from safefilter.cruise.true_plant import TruePlant

    dt = cp.dt
    f = CruiseFilter(cp, mode="robust")
    plant = TruePlant(cp.tau_hi, cp.k_hi, cp.tau2_max, 0.0, 0.0, 0.0)
    for i, u_nom in enumerate([0.0] * 30 + [0.4]):
        plant.advance(i * dt)
        assert f.filter_command(u_nom, plant.p, plant.v, plant.p + 1e3, 0.0, 0.0, age=0.0).u == u_nom
        plant.command(i * dt, u_nom)
    now = 31 * dt + 2 * jitter
    plant.advance(now)
    _, w, v = plant.x
    p_f = plant.p + cp.tau2_max * v + cp.tau_hi * w + cp.delta / cp.xi + room
    r = f.filter_command(cp.u_max, plant.p, plant.v, p_f, 0.0, 0.0, age=0.0)
    assert f.real_row == "bound" and r.u == pytest.approx(f._mem[ck.REAL_BOUND], rel=1e-12) and 0.0 < r.u < cp.u_max
    plant.command(now, r.u)
    plant.command(now + dt, 0.0)
    plant.advance(now + 40.0)
    return cp.delta - cp.xi * (p_f - plant.p)


def test_the_second_pole_s_bound_widens_with_the_jitter():
    """The bound on ``w`` follows it over a tick spacing of ``dt + 2J`` when told the jitter: the ego
    rests behind the line (3 mm); the same row with that bound over ``dt`` alone crosses (+3.6 mm,
    planted in real_rows._w_bound's call; the lead's and the stop's widening kept)."""
    known = REAL.replace(tau=0.3, k=1.5, tau_lo=0.3, tau_hi=0.3, k_lo=1.5, k_hi=1.5, input_delay_hi=0.0,
                         odom_latency_max=0.0, v_noise_bound=0.0, p_noise_bound=0.0)
    assert _rest_after_a_rise(known.replace(tick_jitter_max=0.01), 0.01) <= 0.0
    assert _rest_after_a_rise(known, 0.01) > 0.0  # told none
    assert _rest_after_a_rise(known, 0.0) <= 0.0


def test_the_plan_starts_from_the_ego_carried_over_the_odometry_s_age():
    """The nominal plan is given the ego where it is at the tick (the stamp's position carried at its
    speed over the age), not where the odometry saw it: a first tick with odometry 0.05 s old plans as
    one with fresh odometry 0.05*v further on."""
    cp = REAL.replace(nominal="predictive", horizon=16, block=16, graded_blocks=1, horizon_rows="rate")
    p, v, age = 0.3, 0.35, 0.05
    stale = CruiseFilter(cp, mode="adaptive").step(0.0, p, v, 2.5, 0.2, 0.0, age=age)
    fresh = CruiseFilter(cp, mode="adaptive").step(0.0, p + v * age, v, 2.5, 0.2, 0.0, age=0.0)
    unmoved = CruiseFilter(cp, mode="adaptive").step(0.0, p, v, 2.5, 0.2, 0.0, age=0.0)
    assert stale.u_nom == fresh.u_nom and stale.u_nom != unmoved.u_nom
