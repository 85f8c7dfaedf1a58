"""The node as a drop-in filter, without ROS: external nominal, scan front source, publish-before-arm,
run-time active flag, clock jumps (safefilter.ros.inputs and SafetyLogic)."""

import math

import numpy as np
import pytest

from safefilter import PAPER
from safefilter.cruise.filter import CruiseFilter
from safefilter.ros.inputs import InputSlot, NominalSlot, RateEstimator, ScanFront, ScanWindow
from safefilter.ros.logic import ERROR, OK, WARN, NodeConfig, SafetyLogic

S = 1_000_000_000
DT_NS = int(PAPER.params.dt * S)


def _scan(ranges, angle_min=-math.pi, n=None, range_min=0.1, range_max=12.0):
    ranges = np.asarray(ranges, dtype=float)
    n = ranges.size if n is None else n
    return (angle_min, 2.0 * math.pi / n, range_min, range_max, ranges)


def _ranges_with(n, beams: dict, fill=math.inf):
    """``n`` beams over [-pi, pi) (beam n/2 straight ahead) with ``{offset from ahead: range}``."""
    r = np.full(n, fill)
    for k, value in beams.items():
        r[n // 2 + k] = value
    return r


# --------------------------------------------------------------------------- scan window
def test_scan_window_nearest_valid_return_ahead_only():
    n = 360  # 1 degree per beam
    w = ScanWindow(half_angle=math.radians(5.5))
    # a closer return 10 degrees off the axis is outside the window; 3 degrees off is inside
    r = _ranges_with(n, {0: 4.0, 3: 3.9, -10: 1.0, 10: 0.5})
    assert w.nearest(*_scan(r)) == (3.9, None)
    # invalid returns are skipped: NaN, below range_min, above range_max
    r = _ranges_with(n, {0: 4.0, 1: math.nan, 2: 0.05, -2: 20.0})
    assert w.nearest(*_scan(r)) == (4.0, None)
    # nothing valid ahead, an empty scan, a broken geometry: no gap, and why
    assert math.isnan(w.nearest(*_scan(_ranges_with(n, {-10: 1.0})))[0])
    assert w.nearest(*_scan(_ranges_with(n, {-10: 1.0})))[1] == "no valid return ahead"
    assert w.nearest(-math.pi, 0.01, 0.1, 12.0, np.zeros(0))[1] == "empty"
    assert "invalid" in w.nearest(math.nan, 0.01, 0.1, 12.0, np.ones(10))[1]
    assert "invalid" in w.nearest(-math.pi, 0.0, 0.1, 12.0, np.ones(10))[1]


def test_scan_window_wraps_a_scan_over_zero_to_two_pi():
    n = 360
    w = ScanWindow(half_angle=math.radians(2.5))
    r = np.full(n, math.inf)
    r[0], r[358], r[180] = 4.0, 3.5, 0.3  # ahead, 2 degrees right, behind
    assert w.nearest(0.0, 2.0 * math.pi / n, 0.1, 12.0, r) == (3.5, None)


# --------------------------------------------------------------------------- scan front
def test_scan_front_gap_is_range_plus_offset_and_speed_exact_while_the_ego_accelerates():
    """Front at constant 0.1 m/s, ego accelerating hard: the estimate (rate of p + gap) is exact
    from the second scan on; 'ego speed + low-passed gap rate' would lag the ego's acceleration."""
    offset, n = 0.161, 360
    front = ScanFront(half_angle=0.1, offset=offset, speed_tau=0.3, max_gap=0.5)
    v_f, dt = 0.1, 0.1
    p, v = 0.0, 0.5
    lagging = RateEstimator(0.3, 0.5)  # the naive estimate, for contrast
    worst_ours = worst_naive = 0.0
    for i in range(30):
        t_ns = i * DT_NS
        gap = 4.0 + v_f * i * dt - p
        front.update(_scan(_ranges_with(n, {0: gap - offset})), t_ns, t_ns, p, v, t_ns)
        assert front.gap == pytest.approx(gap, abs=1e-12)
        lagging.update(gap, t_ns)
        if i >= 1:
            worst_ours = max(worst_ours, abs(front.v_f - v_f))
            worst_naive = max(worst_naive, abs(v + lagging.value - v_f))
        a = 2.0 if i < 10 else -2.0  # the ego accelerates, then brakes
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
    assert worst_ours < 1e-9
    assert worst_naive > 0.1  # what the docstring's design choice avoids


def test_scan_front_extrapolates_the_ego_to_the_scan_stamp_and_reports_problems():
    front = ScanFront(half_angle=0.1, offset=0.0, speed_tau=0.2, max_gap=0.5)
    n = 360
    assert front.problem(0, 0.5) == "missing"
    # odometry stamped 0-60 ms before each scan, differently each time: p(t_scan) = p + v*lag
    v, v_f = 0.4, 0.1
    for i, lag in enumerate((0.0, 0.06, 0.02)):
        t = i * 0.1
        p_odom = v * (t - lag)
        gap = 3.0 + v_f * t - v * t
        front.update(_scan(_ranges_with(n, {0: gap})), i * DT_NS, i * DT_NS, p_odom, v, i * DT_NS - int(lag * S))
    assert front.v_f == pytest.approx(v_f, abs=1e-12)
    assert front.problem(2 * DT_NS, 0.5) is None
    assert front.problem(2 * DT_NS + 600_000_000, 0.5) == "stale"
    # a scan with nothing ahead: no gap, and the speed estimate restarts
    front.update(_scan(np.full(n, math.inf)), 3 * DT_NS, 3 * DT_NS, 0.0, v, 3 * DT_NS)
    assert front.problem(3 * DT_NS, 0.5) == "no valid return ahead" and math.isnan(front.gap)
    front.update(_scan(_ranges_with(n, {0: 3.0})), 4 * DT_NS, 4 * DT_NS, 0.0, v, 4 * DT_NS)
    assert front.problem(4 * DT_NS, 0.5) == "no speed estimate yet"
    # no ego odometry (NaN): a gap but no speed
    front.clear()
    front.update(_scan(_ranges_with(n, {0: 3.0})), 0, 0, math.nan, math.nan, 0)
    front.update(_scan(_ranges_with(n, {0: 3.0})), DT_NS, DT_NS, math.nan, math.nan, 0)
    assert front.gap == 3.0 and front.problem(DT_NS, 0.5) == "no speed estimate yet"


def test_nominal_slot_refuses_a_non_finite_field():
    slot = NominalSlot()
    assert slot.problem(0, 0.5) == "missing"
    slot.update(0.3, object(), 0, 0, finite=False)  # e.g. angular.z = NaN
    assert slot.problem(0, 0.5) == "non-finite"
    slot.update(math.nan, object(), 0, 0, finite=True)
    assert slot.problem(0, 0.5) == "non-finite"
    slot.update(0.3, object(), 0, 0, finite=True)
    assert slot.problem(0, 0.5) is None and slot.problem(600_000_000, 0.5) == "stale"


# --------------------------------------------------------------------------- the logic
def _logic(**values):
    return SafetyLogic(NodeConfig.from_values(values))


def _feed(lg, t_ns, p=0.0, v=0.5, p_f=4.0, v_f=0.1):
    lg.on_ego(p, v, t_ns, t_ns)
    lg.on_front(p_f, v_f, t_ns, t_ns)


def test_external_nominal_is_filtered_by_filter_command_and_passed_through():
    lg = _logic(nominal_cmd_topic="/nominal", input_timeout=0.35)
    ref = CruiseFilter(PAPER.params, mode="hocbf")
    msg = object()  # the node's message: passed back untouched for the other fields
    lg.request_arm(True)
    # the nominal asks for more than U allows, and closes on a front robot 1.3 m ahead
    for i in range(5):
        t = i * DT_NS
        p, v, p_f = 0.02 * i, 0.5, 1.3 + 0.01 * i
        _feed(lg, t, p=p, v=v, p_f=p_f)
        lg.on_nominal(0.9, msg, t, t)
        out = lg.tick(t)
        r = ref.filter_command(0.9, p, v, p_f, 0.1, 0.0)
        assert out.armed and out.publish and out.nominal is msg
        assert out.u == r.u and out.values["u_nom"] == r.u_nom == PAPER.params.u_max
        assert out.u < r.u_nom  # the constraint acts
        assert out.level == OK and out.message == "constraint active"
    # the nominal stops: fallback + ERROR once stale, nothing passed through; then recovery
    levels = []
    for i in range(5, 10):
        t = i * DT_NS
        _feed(lg, t)
        out = lg.tick(t)
        levels.append(out.level)
        if out.level == ERROR:
            assert out.u == 0.0 and out.nominal is None and out.publish
            assert "nominal command stale" in out.message
    assert levels == [OK, OK, OK, ERROR, ERROR]  # last nominal at 0.4 s, timeout 0.35 s
    lg.on_nominal(0.2, msg, 10 * DT_NS, 10 * DT_NS)
    _feed(lg, 10 * DT_NS)
    out = lg.tick(10 * DT_NS)
    assert out.level == OK and out.u == 0.2 and out.nominal is msg


def test_nominal_timeout_watchdog_and_publish_on_nominal_needs_a_topic():
    lg = _logic(nominal_cmd_topic="/nominal", publish_on="nominal", input_timeout=0.3)
    assert lg.nominal_timed_out(0)
    lg.on_nominal(0.2, None, 0, 0)
    assert not lg.nominal_timed_out(290_000_000) and lg.nominal_timed_out(310_000_000)
    with pytest.raises(ValueError, match="nominal_cmd_topic"):
        NodeConfig.from_values({"publish_on": "nominal"})


def test_publish_before_arm_false_is_silent_until_armed_then_publishes_every_tick():
    lg = _logic(publish_before_arm=False, input_timeout=0.25)
    published = []
    for i in range(3):  # inputs missing, then waiting for arm: nothing goes out
        if i:
            _feed(lg, i * DT_NS)
        published.append(lg.tick(i * DT_NS).publish)
    assert published == [False, False, False]
    lg.request_arm(True)
    outs = []
    for i in range(3, 10):  # armed; the front odometry stops after 4: fallback ticks are published too
        t = i * DT_NS
        lg.on_ego(0.0, 0.5, t, t)
        if i <= 4:
            lg.on_front(4.0, 0.1, t, t)
        outs.append(lg.tick(t))
    assert all(o.publish for o in outs)
    assert outs[0].level == OK and outs[-1].level == ERROR and outs[-1].u == 0.0
    lg.request_arm(False)
    assert not lg.tick(10 * DT_NS).publish
    # the default publishes the fallback before arming
    assert _logic().tick(0).publish


def test_inactive_passes_the_nominal_through_unfiltered_with_a_warning():
    lg = _logic(nominal_cmd_topic="/nominal")
    lg.request_arm(True)
    _feed(lg, 0, p_f=1.3)
    lg.on_nominal(0.9, "msg", 0, 0)
    assert lg.tick(0).u < 0.4  # filtered: the constraint acts
    lg.configure(lg.config.with_changes({"active": False}))
    assert lg.armed  # a run-time change keeps the run
    _feed(lg, DT_NS, p_f=1.3)
    lg.on_nominal(0.9, "msg", DT_NS, DT_NS)
    out = lg.tick(DT_NS)
    assert (out.u, out.level, out.message, out.nominal) == (0.9, WARN, "filter inactive", "msg")
    # bad input still gives the fallback (the runs with and without the filter differ only in the projection)
    out = lg.tick(DT_NS + S)
    assert out.level == ERROR and out.u == 0.0
    # the built-in law: its own nominal, unfiltered
    lg = _logic(active=False)
    lg.request_arm(True)
    _feed(lg, 0, p_f=1.3)
    out = lg.tick(0)
    assert out.level == WARN and out.u == out.values["u_nom"] == PAPER.params.u_max


def test_clock_jump_back_drops_inputs_disarms_and_recovers_when_armed_again():
    lg = _logic()
    lg.request_arm(True)
    for i in range(20):
        _feed(lg, 100 * S + i * DT_NS)
        out = lg.tick(100 * S + i * DT_NS)
    assert out.armed and out.s == pytest.approx(1.9)
    # the simulator restarts: its clock begins at 0 again
    out = lg.tick(0)
    assert not out.armed and out.level == ERROR and "ego odometry missing" in out.message
    assert out.values["clock_jumps"] == 1 and math.isfinite(out.u) and out.u == 0.0
    _feed(lg, DT_NS)
    out = lg.tick(DT_NS)
    assert not out.armed and out.message == "waiting for arm"
    lg.request_arm(True)
    _feed(lg, 2 * DT_NS)
    out = lg.tick(2 * DT_NS)
    assert out.armed and out.s == 0.0 and out.level == OK
    # the node's jump callback does the same before any tick
    lg.on_clock_jump()
    assert not lg.armed and lg.ego.received_ns is None and lg.front.received_ns is None


def test_scan_front_source_in_the_logic():
    n = 360
    lg = _logic(front_source="scan", scan_offset=0.2, input_timeout=0.35)
    lg.request_arm(True)
    out = lg.tick(0)
    assert out.level == ERROR and "front scan missing" in out.message
    for i in range(3):
        t = i * DT_NS
        p = 0.05 * i
        lg.on_ego(p, 0.5, t, t)
        lg.on_front(99.0, 9.0, t, t)  # ignored: the scan is the front source
        gap = 4.0 + 0.01 * i - p
        lg.on_scan(_scan(_ranges_with(n, {0: gap - 0.2})), t, t)
        out = lg.tick(t)
    assert out.level == OK and out.armed
    assert out.values["gap"] == pytest.approx(gap, abs=1e-12) and out.values["v_f"] == pytest.approx(0.1, abs=1e-9)
    ref = CruiseFilter(PAPER.params, mode="hocbf")
    ref.reset(v0=0.5)
    assert out.u == ref.step(out.s, p, 0.5, p + out.values["gap"], out.values["v_f"], 0.0).u
    # a run-time change that does not touch the scan keeps its speed estimate (no fallback tick)
    lg.configure(lg.config.with_changes({"active": False}))
    lg.on_ego(p, 0.5, 2 * DT_NS + 1, 2 * DT_NS + 1)
    assert lg.tick(2 * DT_NS + 1).level == WARN
    # a scan with nothing ahead is bad input
    lg.on_scan(_scan(np.full(n, math.inf)), 3 * DT_NS, 3 * DT_NS)
    out = lg.tick(3 * DT_NS)
    assert out.level == ERROR and "front scan no valid return ahead" in out.message and out.u == 0.0


# --------------------------------------------------------------------------- clock jumps and the scan front
@pytest.mark.parametrize("slot", ["odometry", "nominal", "scan"])
def test_a_negative_age_never_counts_as_fresh(slot):
    """Received at 10 s and read at an earlier time (the clock went back): stale, whatever the timeout."""
    t = 10 * S
    if slot == "odometry":
        s = InputSlot()
        s.update(1.0, 0.5, t, t)
    elif slot == "nominal":
        s = NominalSlot()
        s.update(0.3, object(), t, t, finite=True)
    else:
        s = ScanFront(half_angle=0.1, offset=0.0, speed_tau=0.2, max_gap=0.5)
        for i in (-1, 0):  # two scans: a gap and a speed estimate
            s.update(_scan(_ranges_with(360, {0: 3.0})), t + i * DT_NS, t + i * DT_NS, 0.0, 0.0, t + i * DT_NS)
    assert s.problem(t, 0.5) is None and s.problem(t + DT_NS, 0.5) is None  # fresh on its own time line
    for now in (t - 1, t - DT_NS, t - 5 * S, 0):
        assert s.age(now) < 0.0
        assert s.problem(now, 0.5) == "stale" and s.problem(now, 1e9) == "stale", now


def test_inputs_received_before_a_backward_jump_no_tick_saw_are_stale_and_the_watchdogs_fire():
    """The clock goes back between the receipt and the first tick (no earlier tick, no jump callback):
    the slots keep their receipt times, and the tick must not take them for fresh."""
    lg = _logic(nominal_cmd_topic="/nominal", input_timeout=0.5)
    lg.request_arm(True)
    t = 100 * S
    _feed(lg, t)
    lg.on_nominal(0.3, "msg", t, t)
    out = lg.tick(t - 2 * S)
    assert out.level == ERROR and out.u == 0.0 and not out.armed
    for name in ("ego odometry stale", "front odometry stale", "nominal command stale"):
        assert name in out.message
    assert lg.ego_timed_out(t - 1) and lg.nominal_timed_out(t - 1)
    assert not lg.ego_timed_out(t) and not lg.nominal_timed_out(t)


@pytest.mark.parametrize("jump", ["tick", "callback"])
def test_scan_front_over_a_backward_clock_jump_gives_the_fallback_until_a_fresh_scan_arrives(jump):
    """Scans at 10-12 s, then the clock goes back to 9 s (a simulator restart) and only the ego odometry
    comes: every tick is the fallback, also once the clock passes the old scans' receipt times again
    (their age would read 0..input_timeout there), until fresh scans give a gap and a front speed."""
    n, timeout, offset = 360, 0.35, 0.2
    lg = _logic(front_source="scan", scan_offset=offset, input_timeout=timeout, fallback_command=0.03)
    lg.request_arm(True)

    def feed(t, scan=True, gap=2.0):
        lg.on_ego(0.0, 0.3, t, t)
        if scan:
            lg.on_scan(_scan(_ranges_with(n, {0: gap - offset})), t, t)

    t_old = 10 * S
    for i in range(21):  # the old front drives away at 0.1 m/s; the new one stands
        feed(t_old + i * DT_NS, gap=2.0 + 0.01 * i)
        out = lg.tick(t_old + i * DT_NS)
    assert out.armed and out.level == OK and out.u > 0.03
    t_jump = 9 * S
    if jump == "callback":
        lg.on_clock_jump()
    outs = []
    for i in range(40):  # 9.0 .. 12.9 s: past the last old scan (12.0 s) + input_timeout
        t = t_jump + i * DT_NS
        feed(t, scan=False)
        lg.request_arm(True)
        outs.append(lg.tick(t))
    assert outs[0].values["clock_jumps"] == 1
    for out in outs:
        assert out.level == ERROR and out.u == 0.03 and not out.armed, (out.values["front_age"], out.message)
        assert "front scan missing" in out.message
    # fresh scans: the first gives a gap but no speed yet, the second both
    t = t_jump + 40 * DT_NS
    feed(t)
    out = lg.tick(t)
    assert out.level == ERROR and "front scan no speed estimate yet" in out.message and out.u == 0.03
    feed(t + DT_NS)
    out = lg.tick(t + DT_NS)
    assert out.level == OK and out.armed and out.s == 0.0 and out.values["front_age"] == 0.0
    assert out.values["gap"] == pytest.approx(2.0, abs=1e-12) and out.values["v_f"] == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------- the nominal message
def test_every_command_made_from_the_nominal_passes_it_through_and_every_fallback_is_the_nodes_own():
    """OK, constraint active, RELAXED, filter inactive: the command carries the nominal message (the node
    copies its other fields, angular.z above all). Every fallback (bad input, a filter rejection, a falsified
    model, before arming) carries none: a zero command but linear.x = fallback_command (README)."""
    msg = object()
    outs = {}

    def tick(lg, t, p=0.0, v=0.5, p_f=4.0, v_f=0.1, u=0.2, nominal=True, finite=True):
        _feed(lg, t, p=p, v=v, p_f=p_f, v_f=v_f)
        if nominal:
            lg.on_nominal(u, msg, t, t, finite)
        return lg.tick(t)

    lg = _logic(nominal_cmd_topic="/nominal", alpha1=5.0, alpha2=5.0, fallback_command=0.02)
    outs["waiting for arm"] = tick(lg, 0)
    lg.request_arm(True)
    outs["ok"] = tick(lg, DT_NS)
    outs["constraint active"] = tick(lg, 2 * DT_NS, p_f=1.13, u=0.4)
    outs["RELAXED"] = tick(lg, 3 * DT_NS, p=3.5, v=0.6, p_f=4.0, v_f=0.0)
    outs["nominal non-finite"] = tick(lg, 4 * DT_NS, finite=False)
    outs["nominal stale"] = tick(lg, 10 * DT_NS, nominal=False)
    outs["filter rejected"] = tick(lg, 11 * DT_NS, p=-1e308, p_f=1e308)
    lg.configure(lg.config.with_changes({"active": False}))
    outs["filter inactive"] = tick(lg, 12 * DT_NS, p=3.5, v=0.6, p_f=4.0, v_f=0.0, u=0.3)
    ad = _logic(nominal_cmd_topic="/nominal", mode="adaptive", fallback_command=0.02)
    ad.request_arm(True)
    tick(ad, 0)
    outs["model falsified"] = tick(ad, DT_NS, v=5.0)  # no plant of the prior box reaches 5 m/s in one hold
    passed = ("ok", "constraint active", "RELAXED", "filter inactive")
    for name, out in outs.items():
        assert out.publish, name
        if name in passed:
            assert out.nominal is msg and out.level in (OK, WARN), (name, out.message)
        else:
            assert out.nominal is None and out.u == 0.02 and out.level in (OK, ERROR), (name, out.message)
    assert outs["ok"].message == "ok" and outs["constraint active"].message == "constraint active"
    assert outs["RELAXED"].level == WARN and "RELAXED" in outs["RELAXED"].message
    assert outs["RELAXED"].u == PAPER.params.u_min
    assert outs["filter inactive"].message == "filter inactive" and outs["filter inactive"].u == 0.3
    assert "filter rejected the input" in outs["filter rejected"].message
    assert "plant model falsified" in outs["model falsified"].message
    assert outs["waiting for arm"].message == "waiting for arm"

@pytest.mark.parametrize(
    "values, field",
    [
        ({"front_source": "radar"}, "front_source"),
        ({"scan_half_angle": 0.0}, "scan_half_angle"),
        ({"scan_half_angle": 4.0}, "scan_half_angle"),
        ({"scan_offset": math.nan}, "scan_offset"),
        ({"front_speed_tau": 0.0}, "front_speed_tau"),
        ({"publish_before_arm": 1}, "publish_before_arm"),
        ({"active": "yes"}, "active"),
        ({"arm_transient_local": 0.0}, "arm_transient_local"),
        ({"scan_topic": ""}, "scan_topic"),
        ({"base_frame_id": 3}, "base_frame_id"),
    ],
)
def test_new_parameters_are_validated(values, field):
    with pytest.raises(ValueError, match=field):
        NodeConfig.from_values(values)


def test_startup_only_drop_in_parameters():
    cfg = NodeConfig()
    for name, value in (("nominal_cmd_topic", "/x"), ("front_source", "scan"), ("arm_transient_local", True),
                        ("enable_stamped_cmd_vel", True)):
        with pytest.raises(ValueError, match="start-up"):
            cfg.with_changes({name: value})
    new = cfg.with_changes({"active": False, "publish_before_arm": False, "scan_offset": 0.3})
    assert (new.active, new.publish_before_arm, new.scan_offset) == (False, False, 0.3)
