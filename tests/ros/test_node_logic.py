"""The safety_filter node's ROS-free logic: configuration, arming, watchdog, accel estimate, fallback."""

import math

import numpy as np
import pytest

from safefilter import PAPER, CruiseParams
from safefilter.cruise.filter import CruiseFilter
from safefilter.ros.logic import ERROR, OK, WARN, AccelEstimator, NodeConfig, SafetyLogic

S = 1_000_000_000  # ns per second
DT_NS = int(PAPER.params.dt * S)


# --------------------------------------------------------------------------- configuration
def test_defaults_cover_every_cruise_param_and_round_trip():
    d = NodeConfig.parameter_defaults()
    assert set(CruiseParams.field_names()) <= set(d)
    cfg = NodeConfig.from_values({})
    assert cfg.params == CruiseParams()
    assert NodeConfig.from_values({k: v for k, v in cfg.values().items() if k not in ("tau_lo", "tau_hi", "k_lo", "k_hi")}) == cfg


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"dt": -1.0}, "dt"),
        ({"u_min": 0.5}, "u_min"),  # > u_max = 0.4
        ({"tau": 0.0}, "tau"),
        ({"mode": "fast"}, "mode"),
        ({"backend": "cvxpy"}, "backend"),
        ({"front_accel": "guess"}, "front_accel"),
        ({"input_timeout": 0.0}, "input_timeout"),
        ({"fallback_command": math.nan}, "fallback_command"),
        ({"arm_gap": math.inf}, "arm_gap"),
        ({"alpha1": -1.0}, "alpha1"),
        ({"dt": "abc"}, "dt"),
        ({"no_such_param": 1.0}, "no_such_param"),
    ],
)
def test_bad_values_raise_naming_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        NodeConfig.from_values(changes)
    with pytest.raises(ValueError, match=field):
        NodeConfig().with_changes(changes)


def test_topics_are_startup_only_and_good_changes_apply():
    cfg = NodeConfig()
    with pytest.raises(ValueError, match="cmd_vel_topic"):
        cfg.with_changes({"cmd_vel_topic": "/x"})
    new = cfg.with_changes({"alpha1": 1.0, "u_max": 0.5})
    assert new.params.alpha1 == 1.0 and new.params.u_max == 0.5 and cfg.params.alpha1 == CruiseParams().alpha1
    box = NodeConfig.from_values({"tau_lo": 0.1, "tau_hi": -1.0})
    assert box.params.tau_lo == 0.1 and box.params.tau_hi == box.params.tau


# --------------------------------------------------------------------------- helpers
def _logic(**values):
    return SafetyLogic(NodeConfig.from_values(values))


def _feed(logic, t_ns, p=0.0, v=0.5, p_f=4.0, v_f=0.1, front=True, ego=True):
    if ego:
        logic.on_ego(p, v, t_ns, t_ns)
    if front:
        logic.on_front(p_f, v_f, t_ns, t_ns)


# --------------------------------------------------------------------------- arming
def test_waits_for_arm_then_s_starts_at_the_arm_tick():
    lg = _logic(fallback_command=0.05)
    t = 7 * S  # arbitrary clock offset: s counts from arming, not from the clock's zero
    _feed(lg, t)
    out = lg.tick(t)
    assert (out.u, out.level, out.message, out.armed) == (0.05, OK, "waiting for arm", False)
    lg.request_arm(True)
    ref = CruiseFilter(PAPER.params, mode="hocbf")
    ref.reset(v0=0.5)
    for i in range(5):
        ti = t + (i + 1) * DT_NS
        _feed(lg, ti, p=0.05 * i, v=0.5 + 0.01 * i, p_f=4.0 + 0.01 * i)
        out = lg.tick(ti)
        assert out.armed and out.s == pytest.approx(i * 0.1, abs=1e-12)
        r = ref.step(i * 0.1, 0.05 * i, 0.5 + 0.01 * i, 4.0 + 0.01 * i, 0.1, 0.0)
        assert out.u == r.u and out.values["u_nom"] == r.u_nom and out.values["c"] == r.c
    lg.request_arm(False)
    _feed(lg, t + 10 * DT_NS)
    out = lg.tick(t + 10 * DT_NS)
    assert not out.armed and out.u == 0.05


def test_automatic_arming_when_gap_falls_to_arm_gap():
    lg = _logic(arm_gap=3.0)
    gaps = [3.5, 3.2, 3.01, 3.0, 2.9]
    armed = []
    for i, g in enumerate(gaps):
        _feed(lg, i * DT_NS, p=4.0 - g)
        armed.append(lg.tick(i * DT_NS).armed)
    assert armed == [False, False, False, True, True]
    assert lg.arm_ns == 3 * DT_NS
    # disabled by default: never arms on the gap
    lg = _logic()
    _feed(lg, 0, p=3.9)
    assert not lg.tick(0).armed


# --------------------------------------------------------------------------- watchdog
def test_missing_stale_nonfinite_inputs_give_fallback_and_error_then_recover():
    lg = _logic(input_timeout=0.35, fallback_command=0.0)
    out = lg.tick(0)
    assert out.level == ERROR and out.u == 0.0 and "missing" in out.message
    lg.request_arm(True)
    _feed(lg, 0)
    assert lg.tick(0).level == OK
    # front stops at t = 0; ego keeps coming
    levels = []
    for i in range(1, 7):
        _feed(lg, i * DT_NS, front=False)
        out = lg.tick(i * DT_NS)
        levels.append(out.level)
        if out.level == ERROR:
            assert out.u == 0.0 and "front odometry stale" in out.message
        else:
            assert out.u >= 0.1
    assert levels == [OK, OK, OK, ERROR, ERROR, ERROR]  # age 0.4 > 0.35 at the 4th tick
    _feed(lg, 7 * DT_NS)
    out = lg.tick(7 * DT_NS)
    assert out.level == OK and out.u >= 0.1 and out.armed  # recovered, still armed
    _feed(lg, 8 * DT_NS, v_f=math.nan)
    out = lg.tick(8 * DT_NS)
    assert out.level == ERROR and out.u == 0.0 and "non-finite" in out.message
    _feed(lg, 9 * DT_NS, v=math.inf)
    out = lg.tick(9 * DT_NS)
    assert out.level == ERROR and "ego odometry non-finite" in out.message
    _feed(lg, 10 * DT_NS)
    out = lg.tick(10 * DT_NS)
    assert out.level == OK and math.isfinite(out.u) and out.s == pytest.approx(1.0)


def test_watchdog_measures_age_from_receipt_not_the_header_stamp_and_times_out_strictly_after():
    """The front odometry is stamped by another robot's clock (here 1000 s behind ours): its age is
    the time since *receipt*. An input exactly input_timeout old is still fresh; 1 ns more is stale."""
    timeout_ns = int(0.5 * S)
    lg = _logic(input_timeout=0.5)
    lg.request_arm(True)
    t0 = 2000 * S
    lg.on_ego(0.0, 0.5, t0, t0)
    lg.on_front(4.0, 0.1, t0 - 1000 * S, t0)  # header stamp on the other robot's clock
    assert lg.tick(t0).level == OK
    lg.on_ego(0.0, 0.5, t0 + timeout_ns, t0 + timeout_ns)
    out = lg.tick(t0 + timeout_ns)  # front age == timeout: fresh
    assert out.level == OK and out.values["front_age"] == pytest.approx(0.5)
    lg.on_ego(0.0, 0.5, t0 + timeout_ns + 1, t0 + timeout_ns + 1)
    out = lg.tick(t0 + timeout_ns + 1)
    assert out.level == ERROR and "front odometry stale" in out.message
    # the publish_on = ego watchdog uses the same rule on the ego slot
    assert not lg.ego_timed_out(t0 + timeout_ns + 1 + timeout_ns)
    assert lg.ego_timed_out(t0 + timeout_ns + 1 + timeout_ns + 1)


def test_reconfiguring_while_armed_keeps_s_and_the_plan():
    """A parameter change while armed rebuilds the filter but keeps the arming time and v(0):
    the next command is the new filter's, armed at the same time from the same v(0)."""
    lg = _logic(u_max=0.8)  # room for u_nom above the plan's values: none is clamped
    lg.request_arm(True)
    v_arm = 0.3
    _feed(lg, 0, v=v_arm)
    lg.tick(0)
    for i in range(1, 4):
        _feed(lg, i * DT_NS, p=0.05 * i, v=0.5)
        lg.tick(i * DT_NS)
    new = lg.config.with_changes({"alpha1": 0.8})
    lg.configure(new)
    _feed(lg, 4 * DT_NS, p=0.2, v=0.5)
    out = lg.tick(4 * DT_NS)
    ref = CruiseFilter(new.params, mode="hocbf")
    ref.reset(v0=v_arm)
    r = ref.step(0.4, 0.2, 0.5, 4.0, 0.1, 0.0)
    assert out.armed and out.s == pytest.approx(0.4, abs=1e-12)
    assert out.values["u_nom"] == r.u_nom and out.u == r.u
    # not the plan of a fresh arming at the current speed
    fresh = CruiseFilter(new.params, mode="hocbf")
    fresh.reset(v0=0.5)
    assert fresh.step(0.4, 0.2, 0.5, 4.0, 0.1, 0.0).u_nom != r.u_nom


def test_filter_failure_never_raises_and_gives_the_fallback():
    class Broken:
        def reset(self, v0):
            pass

        def step(self, *a):
            raise RuntimeError("kaputt")

    class NaNFilter(Broken):
        def step(self, *a):
            from safefilter.cruise.filter import StepResult

            return StepResult(math.nan, math.nan, 0, 0.0, 0.0, 0.0)

    for factory, text in ((lambda c: Broken(), "kaputt"), (lambda c: NaNFilter(), "fallback")):
        lg = SafetyLogic(NodeConfig(fallback_command=0.02), filter_factory=factory)
        lg.request_arm(True)
        _feed(lg, 0)
        out = lg.tick(0)
        assert out.u == 0.02 and out.level == ERROR and text in out.message


def test_relaxed_is_a_warning_with_the_slack():
    # ego too close and faster than the front car: no admissible input keeps c'' <= 0 with a big alpha
    lg = _logic(alpha1=5.0, alpha2=5.0)
    lg.request_arm(True)
    _feed(lg, 0, p=3.5, v=0.6, p_f=4.0, v_f=0.0)
    out = lg.tick(0)
    assert out.level == WARN and "RELAXED" in out.message
    assert out.u == PAPER.params.u_min and out.values["slack"] > 0.0


# --------------------------------------------------------------------------- accel estimate
def test_accel_estimate_tracks_a_ramp_and_resets_on_gaps_and_nan():
    est = AccelEstimator(tau=0.2, max_gap=0.5)
    a_true = -0.3
    for i in range(40):
        est.update(1.0 + a_true * i * 0.1, i * DT_NS)
    assert est.value == pytest.approx(a_true, abs=1e-9)
    est.update(math.nan, 40 * DT_NS)
    assert est.value == 0.0
    est.update(1.0, 41 * DT_NS)
    assert est.value == 0.0  # one sample after a reset: no estimate yet
    est.update(1.1, 42 * DT_NS)
    assert est.value == pytest.approx(1.0)
    est.update(1.1, 52 * DT_NS)  # 1 s gap > max_gap: restart
    assert est.value == 0.0
    # a step in a: first-order response with time constant tau
    est = AccelEstimator(tau=0.2, max_gap=0.5)
    v = 0.0
    for i in range(3):
        est.update(v, i * DT_NS)
    vals = []
    for i in range(3, 8):
        v += 0.05  # a = 0.5 from here
        vals.append(est.update(v, i * DT_NS))
    e = math.exp(-0.1 / 0.2)
    np.testing.assert_allclose(vals[:2], [0.5 * (1 - e), 0.5 * (1 - e * e)], rtol=1e-12)


def test_logic_uses_the_estimate_only_when_asked():
    lg = _logic(front_accel="estimate", front_accel_tau=0.1)
    lg.request_arm(True)
    for i in range(30):
        _feed(lg, i * DT_NS, p_f=4.0, v_f=1.0 - 0.02 * i)
        out = lg.tick(i * DT_NS)
    assert out.values["a_f"] == pytest.approx(-0.2, abs=1e-6)
    lg = _logic()
    lg.request_arm(True)
    for i in range(3):
        _feed(lg, i * DT_NS, v_f=1.0 - 0.02 * i)
        out = lg.tick(i * DT_NS)
    assert out.values["a_f"] == 0.0


# --------------------------------------------------------------------------- publish_on, diagnostics rate, executor
def test_publish_on_diagnostics_period_executor_validated_and_startup_only():
    cfg = NodeConfig.from_values({"publish_on": "ego", "diagnostics_period": 0.0, "executor": "events"})
    assert (cfg.publish_on, cfg.diagnostics_period, cfg.executor) == ("ego", 0.0, "events")
    for bad, field in (({"publish_on": "front"}, "publish_on"), ({"executor": "multi"}, "executor"),
                       ({"diagnostics_period": -0.1}, "diagnostics_period"),
                       ({"diagnostics_period": math.inf}, "diagnostics_period")):
        with pytest.raises(ValueError, match=field):
            NodeConfig.from_values(bad)
    with pytest.raises(ValueError, match="start-up"):
        NodeConfig().with_changes({"publish_on": "ego"})
    assert NodeConfig().with_changes({"diagnostics_period": 0.5}).diagnostics_period == 0.5


def test_diagnostics_throttle_publishes_on_change_and_once_per_period():
    from safefilter.ros.logic import DiagnosticsThrottle

    th = DiagnosticsThrottle(1.0)
    due = [th.due(i * DT_NS, OK, "ok") for i in range(25)]  # 2.4 s of ticks
    assert [i for i, d in enumerate(due) if d] == [0, 10, 20]
    assert th.due(25 * DT_NS, ERROR, "front odometry stale: fallback command")  # a change: at once
    assert not th.due(26 * DT_NS, ERROR, "front odometry stale: fallback command")
    assert th.due(27 * DT_NS, ERROR, "ego odometry stale: fallback command")  # message change
    assert th.due(28 * DT_NS, OK, "ok")  # recovery: at once
    assert th.due(5 * DT_NS, OK, "ok")  # clock went backwards (sim restart)
    every = DiagnosticsThrottle(0.0)
    assert all(every.due(i * DT_NS, OK, "ok") for i in range(5))


def test_ego_timed_out_is_the_ego_watchdog():
    logic = _logic(input_timeout=0.3)
    assert logic.ego_timed_out(0)  # missing
    logic.on_ego(0.0, 0.5, 0, 0)
    assert not logic.ego_timed_out(2 * DT_NS)
    assert logic.ego_timed_out(4 * DT_NS)  # 0.4 s > 0.3 s
    logic.on_ego(math.nan, 0.5, 0, 4 * DT_NS)
    assert not logic.ego_timed_out(4 * DT_NS)  # non-finite but arriving: the ego callback reports it


# --------------------------------------------------------------------------- predictive nominal
def test_predictive_nominal_from_the_parameters_and_its_fallbacks_in_the_diagnostics():
    """``nominal: predictive`` (with ``horizon``, ``block``) reaches the filter through the CruiseParams
    fields: the node's commands are those of a CruiseFilter with the same parameters, and the horizon
    problems that fell back to the PMP law are counted in the diagnostics."""
    lg = _logic(nominal="predictive", horizon=12, block=6, u_min=0.0, mode="hocbf")
    assert (lg.config.params.nominal, lg.config.params.horizon, lg.config.params.block) == ("predictive", 12, 6)
    ref = CruiseFilter(PAPER.params.replace(nominal="predictive", horizon=12, block=6, u_min=0.0), mode="hocbf")
    pmp_ref = CruiseFilter(PAPER.params.replace(u_min=0.0, nominal="receding"), mode="hocbf")
    ref.reset(v0=0.5)
    lg.request_arm(True)
    gaps = [3.0, 2.9, 2.8, 0.5, 2.7]  # the fourth tick is inside the margin: no feasible horizon
    for i, gap in enumerate(gaps):
        _feed(lg, i * DT_NS, p=0.1 * i, v=0.5, p_f=0.1 * i + gap)
        out = lg.tick(i * DT_NS)
        r = ref.step(i * 0.1, 0.1 * i, 0.5, 0.1 * i + gap, 0.1, 0.0)
        assert out.u == r.u and out.values["u_nom"] == r.u_nom
        assert out.values["horizon_fallbacks"] == (1 if i >= 3 else 0)
        if i < 3:  # a plan, not the PMP law (which asks for more here)
            assert out.values["u_nom"] < pmp_ref.step(i * 0.1, 0.1 * i, 0.5, 0.1 * i + gap, 0.1, 0.0).u_nom


# --------------------------------------------------------------------------- braking invariant
def test_braking_invariant_from_the_parameters_and_its_fallbacks_in_the_diagnostics():
    """``invariant: braking`` (with ``sampling: exact``) reaches the filter: the node's commands are a
    CruiseFilter's with the same parameters, and ticks that used the lag rows are counted (here the
    paper's U: k*u_min = 0.12 >= v_f = 0.1 for the first ticks, then a front at 0.2 m/s)."""
    lg = _logic(sampling="exact", invariant="braking", alpha1=30.0, mode="hocbf")
    assert lg.config.params.invariant == "braking"
    ref = CruiseFilter(PAPER.params.replace(sampling="exact", invariant="braking", alpha1=30.0), mode="hocbf")
    ref.reset(v0=0.5)
    lg.request_arm(True)
    for i in range(6):
        v_f = 0.1 if i < 3 else 0.2
        _feed(lg, i * DT_NS, p=0.1 * i, v=0.5, p_f=0.1 * i + 1.3, v_f=v_f)
        out = lg.tick(i * DT_NS)
        r = ref.step(i * 0.1, 0.1 * i, 0.5, 0.1 * i + 1.3, v_f, 0.0)
        assert out.u == r.u
        assert out.values["braking_fallbacks"] == min(i + 1, 3) == ref.braking_fallbacks


# --------------------------------------------------------------------------- the real robot's row: the odometry's age
def test_real_rows_get_the_ego_odometry_age_from_its_stamp_and_a_bad_stamp_is_the_fallback():
    """With ``front_decel_max > 0`` the tick's age is now minus the ego odometry's header stamp:
    the command equals a filter told that age; a stamp in the future or older than
    ``odom_latency_max`` is the fallback with an ERROR naming the age, and a good stamp recovers."""
    lg = _logic(preset="real", fallback_command=0.0)
    cfg = lg.config
    ref = CruiseFilter(cfg.params, mode=cfg.mode)
    t = 3 * S
    lg.on_ego(0.0, 0.2, t, t)
    lg.on_front(3.0, 0.2, t, t)
    lg.request_arm(True)
    lg.tick(t)
    ref.reset(v0=0.2)
    ref.step(0.0, 0.0, 0.2, 3.0, 0.2, 0.0)
    ages = [0.04, 0.0, 0.03]
    for i, age in enumerate(ages):
        ti = t + (i + 1) * DT_NS
        stamp = ti - int(round(age * 1e9))
        lg.on_ego(0.02 * (i + 1), 0.2, stamp, ti)
        lg.on_front(3.0 + 0.02 * (i + 1), 0.2, ti, ti)
        out = lg.tick(ti)
        r = ref.step((i + 1) * 0.1, 0.02 * (i + 1), 0.2, 3.0 + 0.02 * (i + 1), 0.2, 0.0, age=(ti - stamp) * 1e-9)
        assert out.u == r.u and out.values["odom_age"] == pytest.approx(age, abs=1e-9)
        assert out.values["real_row"] == ref.real_row == "bound"
    for i, age in enumerate((-0.01, cfg.params.odom_latency_max + 0.01)):
        ti = t + (10 + i) * DT_NS
        lg.on_ego(0.1, 0.2, ti - int(round(age * 1e9)), ti)
        lg.on_front(3.1, 0.2, ti, ti)
        out = lg.tick(ti)
        assert out.u == 0.0 and out.level == ERROR and out.values["real_row"] == "stale"
        assert "ego odometry stamped" in out.message
    ti = t + 12 * DT_NS
    lg.on_ego(0.1, 0.2, ti, ti)
    lg.on_front(3.1, 0.2, ti, ti)
    out = lg.tick(ti)
    assert out.level != ERROR and out.values["real_row"] != "stale"
