"""Parameter validation over the ROS parameter services, and arming with a message sent before the node starts.

The test process is itself a ROS 2 participant (parameter client, arm publisher) in a private domain on loopback.
"""

import time

import pytest
from helpers import closed_loop, domain, participant, start, stop, wait_for

from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Bool

from safefilter.ros.node import ARM_QOS

DOMAIN = domain(62)


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "test_client")


def _wait(ex, future, timeout=10.0):
    ex.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), "no answer from safety_filter"
    return future.result()


def test_bad_parameter_refused_with_reason_good_one_applied(ros, tmp_path):
    node, ex = ros
    proc = start("safefilter.ros.node", {}, DOMAIN, tmp_path / "node.log")
    try:
        client = AsyncParameterClient(node, "safety_filter")
        assert client.wait_for_services(timeout_sec=30.0), (tmp_path / "node.log").read_text()

        def get(name):
            return _wait(ex, client.get_parameters([name])).values[0].double_value

        def set_(name, value):
            return _wait(ex, client.set_parameters([Parameter(name, value=value)])).results[0]

        assert get("dt") == 0.1
        for name, value, field in (("dt", -1.0, "dt"), ("u_min", 0.5, "u_min"), ("input_timeout", 0.0, "input_timeout")):
            res = set_(name, value)
            assert not res.successful, f"{name}={value} was accepted"
            assert field in res.reason, res.reason
        assert get("dt") == 0.1 and get("u_min") == 0.1 and get("input_timeout") == 0.5
        res = set_("mode", "bogus")
        assert not res.successful and "mode" in res.reason
        # start-up-only parameters are read-only ROS parameters; every descriptor carries the
        # declaration's description and unit
        res = set_("cmd_vel_topic", "/elsewhere")
        assert not res.successful and "read-only" in res.reason and "cmd_vel_topic" in res.reason, res.reason
        described = _wait(ex, client.describe_parameters(["cmd_vel_topic", "dt", "mode"])).descriptors
        assert described[0].read_only and not described[1].read_only and not described[2].read_only
        assert "sample time" in described[1].description and "[s]" in described[1].description
        assert "robust" in described[2].description
        # a good change is applied (the filter is rebuilt)
        res = set_("alpha1", 2.0)
        assert res.successful, res.reason
        assert get("alpha1") == 2.0
        # ... and shows in behaviour: the unarmed node publishes the new fallback command, and a
        # new dt changes the publishing period (the timer is rebuilt), on the wall clock here
        from geometry_msgs.msg import Twist

        received = []  # (receipt time [s], linear.x)
        sub = node.create_subscription(
            Twist, "/limo_1/cmd_vel", lambda m: received.append((time.monotonic(), m.linear.x)), 50)

        def collect(seconds):
            received.clear()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
            return list(received)

        def period(msgs, seconds):  # from the count: receipt times come in bursts
            return seconds / len(msgs)

        assert wait_for(lambda: (ex.spin_once(timeout_sec=0.05), len(received) > 3)[1], 30.0)
        collect(0.5)  # drain what queued up while waiting
        before = collect(2.0)
        assert before and all(u == 0.0 for _, u in before)
        assert period(before, 2.0) == pytest.approx(0.1, rel=0.25)
        assert set_("fallback_command", 0.05).successful
        collect(0.3)  # commands already in flight
        assert all(u == 0.05 for _, u in collect(1.0))
        res = set_("dt", 0.05)
        assert res.successful, res.reason
        assert get("dt") == 0.05
        collect(0.3)
        assert period(collect(2.0), 2.0) == pytest.approx(0.05, rel=0.25)
        node.destroy_subscription(sub)
        assert proc.poll() is None, "node died"
    finally:
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()


def test_arm_message_sent_before_the_node_starts_arms_it_with_arm_transient_local(ros, tmp_path):
    node, ex = ros
    pub = node.create_publisher(Bool, "/limo_1/safety_filter/arm", ARM_QOS)
    pub.publish(Bool(data=True))
    ex.spin_once(timeout_sec=0.1)
    # the node starts afterwards; the emulator does not arm it
    def node_matched():  # discovery of the new node; DDS then delivers the stored sample
        assert wait_for(lambda: (ex.spin_once(timeout_sec=0.05), pub.get_subscription_count() > 0)[1], 30.0)

    bag, _ = closed_loop(tmp_path, DOMAIN, {"arm_transient_local": True}, {"duration": 1.0, "arm": False},
                         before_sim=node_matched)
    node.destroy_publisher(pub)
    assert bag["armed"].any(), "the transient-local arm message did not arm the node"
    assert "waiting for arm" not in bag["message"]
    k = int(bag["armed"].argmax())
    assert bag["s"][k] == 0.0
    assert bag["armed"][k:].all()


def test_params_file_config_limo_yaml_is_loaded(ros, tmp_path):
    node, ex = ros
    from pathlib import Path

    src = Path(__file__).resolve().parents[3] / "config" / "limo.yaml"
    text = src.read_text().replace("alpha1: 0.3", "alpha1: 1.5")
    assert text != src.read_text()
    cfg = tmp_path / "limo.yaml"
    cfg.write_text(text)
    proc = start("safefilter.ros.node", {}, DOMAIN, tmp_path / "node.log", extra_args=["--params-file", str(cfg)])
    try:
        client = AsyncParameterClient(node, "safety_filter")
        assert client.wait_for_services(timeout_sec=30.0), (tmp_path / "node.log").read_text()
        vals = _wait(ex, client.get_parameters(["mode", "alpha1", "ego_odom_topic"])).values
        assert vals[0].string_value == "paper"
        assert vals[1].double_value == 1.5
        assert vals[2].string_value == "/limo_1/odometry/filtered"
    finally:
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()


def test_publish_on_ego_command_per_odometry_then_watchdog_fallback_when_ego_stops(ros, tmp_path):
    """publish_on: ego on the wall clock, the test process publishing the odometry: one filter command
    per ego odometry; when the ego odometry stops, the timer publishes the fallback with ERROR."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry

    node, ex = ros
    proc = start(
        "safefilter.ros.node",
        {"publish_on": "ego", "arm_gap": 100.0, "input_timeout": 0.3, "fallback_command": 0.0},
        DOMAIN,
        tmp_path / "node.log",
    )
    ego_pub = node.create_publisher(Odometry, "/limo_1/odometry/filtered", 10)
    front_pub = node.create_publisher(Odometry, "/limo_2/odometry/filtered", 10)
    cmds, diags = [], []
    cmd_sub = node.create_subscription(Twist, "/limo_1/cmd_vel", lambda m: cmds.append(m.linear.x), 50)
    diag_sub = node.create_subscription(
        DiagnosticArray, "/diagnostics", lambda m: diags.extend((s.level[0], s.message) for s in m.status), 50
    )

    def spin_until(pred, timeout):
        return wait_for(lambda: (ex.spin_once(timeout_sec=0.02), pred())[1], timeout, interval=0.0)

    def odom(p, v):
        m = Odometry()
        m.header.stamp = node.get_clock().now().to_msg()
        m.pose.pose.position.x, m.twist.twist.linear.x = p, v
        return m

    try:
        matched = lambda: ego_pub.get_subscription_count() > 0 and front_pub.get_subscription_count() > 0  # noqa: E731
        assert spin_until(lambda: matched() and cmd_sub.get_publisher_count() > 0, 30.0), (tmp_path / "node.log").read_text()
        # no ego odometry yet: the watchdog timer publishes the fallback
        assert spin_until(lambda: len(cmds) >= 2, 10.0)
        assert set(cmds) == {0.0}
        # (the first ERROR may precede the match of our /diagnostics subscription; it is repeated every 1 s)
        assert spin_until(lambda: any(lv == 2 and "ego odometry missing" in msg for lv, msg in diags), 5.0), diags
        front_pub.publish(odom(4.0, 0.1))  # the front first: the first ego tick must not see it missing
        spin_until(lambda: False, 0.2)
        del cmds[:]  # (timer fallbacks still in flight are 0.0 and not counted below)
        n = 20
        for i in range(n):  # 20 ms apart: the ego odometry never gets stale, the timer stays quiet
            front_pub.publish(odom(4.0 + 0.01 * i, 0.1))
            ego_pub.publish(odom(1.0 + 0.01 * i, 0.3))
            spin_until(lambda: False, 0.02)
        assert spin_until(lambda: sum(u > 0.0 for u in cmds) >= n, 10.0), cmds
        filt = [u for u in cmds if u > 0.0]
        assert len(filt) == n, "not exactly one command per ego odometry"
        assert all(0.1 <= u <= 0.4 for u in filt)
        # the ego odometry stops: fallback + ERROR from the timer
        k = len(cmds)
        assert spin_until(lambda: len(cmds) >= k + 3, 10.0)
        assert set(cmds[k:]) == {0.0}
        assert spin_until(lambda: diags[-1][0] == 2 and "ego odometry stale" in diags[-1][1], 5.0), diags[-3:]
        assert proc.poll() is None, "node died"
    finally:
        node.destroy_subscription(cmd_sub)
        node.destroy_subscription(diag_sub)
        node.destroy_publisher(ego_pub)
        node.destroy_publisher(front_pub)
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()
