"""The node dropped into a stack with the paper's conventions, over real DDS (wall clock, loopback).

The test process plays the paper's stack: default QoS everywhere (reliable, volatile, depth 10),
one volatile arm on /limo_1/pmp after the node is up, a nominal Twist (or TwistStamped) with an
angular.z, odometry of a constant state, and a twist_mux-like consumer of /limo_1/pmp_vel.
"""

import time

import numpy as np
import pytest
from helpers import domain, participant, start, stop, wait_for

from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool

from safefilter import PAPER
from safefilter.cruise.filter import CruiseFilter
from safefilter.ros.node import ARM_QOS

DOMAIN = domain(63)
DT = PAPER.params.dt
EGO = (0.0, 0.5)  # p, v
FRONT = (1.3, 0.1)  # close: the constraint acts on the nominal below
U_NOMINAL, ANGULAR_Z = 0.38, 0.25
FRAME = "limo_1/base_footprint"


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "paper_stack")


class Stack:
    """The paper's side of the wire: odometry and the nominal at 20 Hz (while ``send_nominal``),
    the filter's commands and diagnostics recorded with their wall-clock receipt times."""

    def __init__(self, node, ex, stamped: bool):
        self.node, self.ex, self.stamped = node, ex, stamped
        qos = QoSProfile(depth=10)  # rclpy's default: reliable, volatile
        self.ego_pub = node.create_publisher(Odometry, "/limo_1/odometry/filtered", qos)
        self.front_pub = node.create_publisher(Odometry, "/limo_2/odometry/filtered", qos)
        kind = TwistStamped if stamped else Twist
        self.nominal_pub = node.create_publisher(kind, "/limo_1/pmp_nominal", qos)
        self.arm_pub = node.create_publisher(Bool, "/limo_1/pmp", qos)
        self.cmds, self.diags = [], []
        self.cmd_sub = node.create_subscription(kind, "/limo_1/pmp_vel", self._on_cmd, qos)
        self.diag_sub = node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 100)
        self.send_nominal = True
        self.front = FRONT
        self.timer = node.create_timer(0.05, self._send)

    def _on_cmd(self, msg):
        self.cmds.append((time.monotonic(), msg))

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == "safety_filter":
                self.diags.append((time.monotonic(), st.level[0], st.message, {kv.key: kv.value for kv in st.values}))

    def _odom(self, p, v):
        m = Odometry()
        m.header.stamp = self.node.get_clock().now().to_msg()
        m.pose.pose.position.x, m.twist.twist.linear.x = p, v
        return m

    def _send(self):
        self.ego_pub.publish(self._odom(*EGO))
        self.front_pub.publish(self._odom(*self.front))
        if self.send_nominal:
            t = Twist()
            t.linear.x, t.linear.y, t.angular.z = U_NOMINAL, 0.01, ANGULAR_Z
            if self.stamped:
                m = TwistStamped()
                m.header.stamp = self.node.get_clock().now().to_msg()
                m.header.frame_id = FRAME
                m.twist = t
                t = m
            self.nominal_pub.publish(t)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def spin_until(self, pred, timeout):
        return wait_for(lambda: (self.ex.spin_once(timeout_sec=0.01), pred())[1], timeout, interval=0.0)

    def close(self):
        self.node.destroy_timer(self.timer)
        for pub in (self.ego_pub, self.front_pub, self.nominal_pub, self.arm_pub):
            self.node.destroy_publisher(pub)
        self.node.destroy_subscription(self.cmd_sub)
        self.node.destroy_subscription(self.diag_sub)


def _twist(msg):
    return msg.twist if hasattr(msg, "twist") else msg


def _expected_u():
    f = CruiseFilter(PAPER.params, mode="hocbf")
    f.reset(v0=EGO[1])
    r = f.filter_command(U_NOMINAL, EGO[0], EGO[1], FRONT[0], FRONT[1], 0.0)
    assert r.u < U_NOMINAL - 0.01, "the state must make the constraint act"
    return r.u


def _rate(cmds):
    t = np.array([c[0] for c in cmds])
    return (len(t) - 1) / (t[-1] - t[0])


@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_paper_stack_client_nothing_before_arm_filtered_nominal_fallback_recovery(ros, tmp_path, stamped):
    node, ex = ros
    params = {
        "nominal_cmd_topic": "/limo_1/pmp_nominal",
        "cmd_vel_topic": "/limo_1/pmp_vel",
        "arm_topic": "/limo_1/pmp",
        "publish_before_arm": False,
        "input_timeout": 0.3,
        "diagnostics_period": 0.0,
        "enable_stamped_cmd_vel": stamped,
        "base_frame_id": "limo_1/base_link",
    }
    proc = start("safefilter.ros.node", params, DOMAIN, tmp_path / "node.log")
    stack = Stack(node, ex, stamped)
    log = lambda: (tmp_path / "node.log").read_text()  # noqa: E731
    try:
        assert stack.spin_until(lambda: stack.arm_pub.get_subscription_count() > 0
                                and stack.cmd_sub.get_publisher_count() > 0 and len(stack.diags) >= 5, 30.0), log()
        # inputs flow, not armed: the node publishes nothing (twist_mux's lower priority drives)
        stack.spin(1.0)
        assert stack.cmds == []
        assert stack.diags[-1][2] == "waiting for arm"
        # one volatile arm, default QoS, as the paper's stack sends it
        stack.arm_pub.publish(Bool(data=True))
        assert stack.spin_until(lambda: len(stack.cmds) >= 21, 10.0), log()
        armed = stack.cmds[1:]  # (the first may have been published before our clock's window)
        assert 8.0 < _rate(armed) < 12.5, f"{_rate(armed)} commands/s, not 1/dt"
        expected = _expected_u()
        for _, msg in armed:
            tw = _twist(msg)
            assert tw.linear.x == expected  # exactly CruiseFilter.filter_command on that state
            assert tw.angular.z == ANGULAR_Z and tw.linear.y == 0.01  # the rest passes through
            if stamped:
                assert msg.header.frame_id == FRAME and (msg.header.stamp.sec, msg.header.stamp.nanosec) != (0, 0)
        # the nominal stops: the output keeps coming at 1/dt, fallback with ERROR
        stack.send_nominal = False
        t_stop = time.monotonic()
        stack.spin(1.5)
        late = [(t, m) for t, m in stack.cmds if t > t_stop + 0.3 + 2 * DT]
        assert len(late) >= 8 and 8.0 < _rate(late) < 12.5
        for _, msg in late:
            tw = _twist(msg)
            assert tw.linear.x == 0.0 and tw.angular.z == 0.0 and tw.linear.y == 0.0
            if stamped:
                assert msg.header.frame_id == "limo_1/base_link"  # the fallback is the node's own
        errors = [d for d in stack.diags if d[0] > t_stop + 0.3 + 2 * DT]
        assert errors and all(lv == 2 and "nominal command stale" in m for _, lv, m, _ in errors)
        # the nominal returns: filtered again
        stack.send_nominal = True
        t_back = time.monotonic()
        assert stack.spin_until(lambda: sum(t > t_back + 0.3 for t, _ in stack.cmds) >= 5, 5.0)
        back = [m for t, m in stack.cmds if t > t_back + 0.3]
        assert all(_twist(m).linear.x == expected and _twist(m).angular.z == ANGULAR_Z for m in back)

        client = AsyncParameterClient(node, "safety_filter")
        assert client.wait_for_services(timeout_sec=10.0)

        def set_parameters(**values):
            fut = client.set_parameters([Parameter(name, value=value) for name, value in values.items()])
            ex.spin_until_future_complete(fut, timeout_sec=10.0)
            assert all(r.successful for r in fut.result().results)

        # RELAXED (the front stopped 0.5 m ahead, large gains: no admissible command keeps the row):
        # u_min with a WARN, and the nominal's other fields still pass through
        set_parameters(alpha1=5.0, alpha2=5.0)
        stack.front = (0.5, 0.0)
        t_rel = time.monotonic()
        assert stack.spin_until(lambda: sum(t > t_rel + 0.3 for t, _ in stack.cmds) >= 5, 5.0)
        relaxed = [m for t, m in stack.cmds if t > t_rel + 0.3]
        for msg in relaxed:
            tw = _twist(msg)
            assert tw.linear.x == PAPER.params.u_min and tw.angular.z == ANGULAR_Z and tw.linear.y == 0.01
            if stamped:
                assert msg.header.frame_id == FRAME
        warned = [d for d in stack.diags if d[0] > t_rel + 0.3]
        assert warned and all(lv == 1 and m.startswith("RELAXED") for _, lv, m, _ in warned)
        set_parameters(alpha1=PAPER.params.alpha1, alpha2=PAPER.params.alpha2)
        stack.front = FRONT

        # run time: active false passes the nominal through unfiltered with a WARN
        set_parameters(active=False)
        t_off = time.monotonic()
        assert stack.spin_until(lambda: sum(t > t_off + 0.3 for t, _ in stack.cmds) >= 5, 5.0)
        off = [m for t, m in stack.cmds if t > t_off + 0.3]
        assert all(_twist(m).linear.x == U_NOMINAL and _twist(m).angular.z == ANGULAR_Z for m in off)
        inactive = [d for d in stack.diags if d[0] > t_off + 0.3]
        assert inactive and all(lv == 1 and m == "filter inactive" for _, lv, m, _ in inactive)
        # disarm: silent again
        stack.arm_pub.publish(Bool(data=False))
        # from the first diagnostics that report the disarm on (a fixed wait raced a loaded machine)
        assert stack.spin_until(lambda: stack.diags[-1][3].get("armed") == "False", 5.0)
        stack.spin(0.2)  # a command already in flight
        n = len(stack.cmds)
        stack.spin(0.8)
        assert len(stack.cmds) == n, "published after the disarm with publish_before_arm false"
        assert proc.poll() is None, "node died"
    finally:
        stack.close()
        rc = stop(proc)
    assert rc == 0, log()


def _armed_within(stack, seconds) -> bool:
    return stack.spin_until(lambda: any(d[3].get("armed") == "True" for d in stack.diags[-3:]), seconds)


@pytest.mark.parametrize("transient_local", [False, True], ids=["volatile-sub", "transient-local-sub"])
def test_arm_subscription_qos_against_volatile_and_transient_local_publishers(ros, tmp_path, transient_local):
    """Default (volatile) subscription: armed by a volatile and by a transient-local publisher.
    arm_transient_local: armed by a transient-local publisher, not matched by a volatile one
    (DDS refuses the pair; the README says so). The latched arm before start: test_ros_params_arm."""
    node, ex = ros
    params = {"diagnostics_period": 0.0, "arm_transient_local": transient_local, "nominal_cmd_topic": "/limo_1/pmp_nominal"}
    proc = start("safefilter.ros.node", params, DOMAIN, tmp_path / "node.log")
    stack = Stack(node, ex, stamped=False)
    latched = node.create_publisher(Bool, "/limo_1/safety_filter/arm", ARM_QOS)
    volatile = node.create_publisher(Bool, "/limo_1/safety_filter/arm", QoSProfile(depth=10))
    try:
        assert stack.spin_until(lambda: latched.get_subscription_count() > 0 and len(stack.diags) >= 3, 30.0)
        # volatile publisher
        volatile.publish(Bool(data=True))
        armed_by_volatile = _armed_within(stack, 3.0)
        assert armed_by_volatile == (not transient_local)
        assert volatile.get_subscription_count() == (0 if transient_local else 1)
        latched.publish(Bool(data=False))
        assert stack.spin_until(lambda: stack.diags[-1][3].get("armed") == "False", 3.0)
        # transient-local publisher
        latched.publish(Bool(data=True))
        assert _armed_within(stack, 3.0)
    finally:
        node.destroy_publisher(latched)
        node.destroy_publisher(volatile)
        stack.close()
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()


def test_stamped_built_in_law_uses_node_clock_and_base_frame_id(ros, tmp_path):
    node, ex = ros
    params = {"enable_stamped_cmd_vel": True, "base_frame_id": "limo_1/base_link", "arm_gap": 100.0,
              "cmd_vel_topic": "/limo_1/pmp_vel"}
    proc = start("safefilter.ros.node", params, DOMAIN, tmp_path / "node.log")
    stack = Stack(node, ex, stamped=True)
    try:
        assert stack.spin_until(lambda: sum(_twist(m).linear.x > 0.0 for _, m in stack.cmds) >= 5, 30.0)
        now = node.get_clock().now().nanoseconds * 1e-9
        for _, m in [c for c in stack.cmds if _twist(c[1]).linear.x > 0.0][-5:]:
            assert m.header.frame_id == "limo_1/base_link"
            stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            assert now - 2.0 < stamp <= now  # the node's (wall) clock, not zero
            assert _twist(m).angular.z == 0.0
    finally:
        stack.close()
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()


def test_publish_on_nominal_one_command_per_nominal_then_timer_fallback(ros, tmp_path):
    """publish_on: nominal: a filtered command per nominal received (none from the timer while they
    flow); when they stop, the 1/dt timer publishes the fallback with ERROR."""
    node, ex = ros
    params = {"nominal_cmd_topic": "/limo_1/pmp_nominal", "publish_on": "nominal", "arm_gap": 100.0,
              "input_timeout": 0.3, "diagnostics_period": 0.0, "cmd_vel_topic": "/limo_1/pmp_vel"}
    proc = start("safefilter.ros.node", params, DOMAIN, tmp_path / "node.log")
    stack = Stack(node, ex, stamped=False)
    stack.send_nominal = False
    try:
        assert stack.spin_until(lambda: stack.nominal_pub.get_subscription_count() > 0 and len(stack.cmds) >= 2, 30.0)
        assert all(_twist(m).linear.x == 0.0 for _, m in stack.cmds)  # the watchdog's fallback
        stack.spin(0.3)
        n = 30
        t_start = time.monotonic()
        for i in range(n):  # 30 ms apart: faster than 1/dt, never stale
            t = Twist()
            t.linear.x, t.angular.z = U_NOMINAL, ANGULAR_Z
            stack.nominal_pub.publish(t)
            stack.spin(0.03)
        assert stack.spin_until(lambda: sum(_twist(m).angular.z == ANGULAR_Z for _, m in stack.cmds) >= n, 5.0)
        stack.spin(0.1)
        during = [m for t, m in stack.cmds if t > t_start]
        filtered = [m for m in during if _twist(m).angular.z == ANGULAR_Z]
        assert len(filtered) == n, "not one command per nominal"
        expected = _expected_u()
        assert all(_twist(m).linear.x == expected for m in filtered)
        # the nominal stopped: fallback + ERROR from the timer, at 1/dt
        t_stop = time.monotonic()
        stack.spin(1.2)
        late = [(t, m) for t, m in stack.cmds if t > t_stop + 0.3 + 2 * DT]
        assert len(late) >= 5 and all(_twist(m).linear.x == 0.0 for _, m in late)
        assert 7.0 < _rate(late) < 13.0
        assert stack.diags[-1][1] == 2 and "nominal command stale" in stack.diags[-1][2]
    finally:
        stack.close()
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()
