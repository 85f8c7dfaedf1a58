"""The obstacle_filter node over real DDS on loopback: a scan, odometry and a command in, the filtered command and
diagnostics out; a stale scan gives the stop; ~/enable passes commands through; a bad footprint ends it with code 2."""

import math
import time

import numpy as np
import pytest
from helpers import domain, participant, start, stop, wait_exit

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_srvs.srv import SetBool

DOMAIN = domain(81)
BEAMS = 360


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "obstacle_test")


def _scan(node, distance):
    msg = LaserScan()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.header.frame_id = "laser"
    msg.angle_min, msg.angle_increment = -math.pi, 2 * math.pi / BEAMS
    msg.angle_max = msg.angle_min + msg.angle_increment * (BEAMS - 1)
    msg.range_min, msg.range_max = 0.1, 8.0
    a = msg.angle_min + msg.angle_increment * np.arange(BEAMS)
    with np.errstate(divide="ignore"):
        ranges = np.where(np.cos(a) > 1e-6, distance / np.cos(a), np.inf)
    msg.ranges = [float(r) for r in ranges]
    return msg


def _odometry(node):
    msg = Odometry()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.pose.pose.orientation.w = 1.0
    return msg


def test_the_node_filters_falls_back_and_toggles(ros, tmp_path):
    node, ex = ros
    log = tmp_path / "node.log"
    proc = start("safefilter.ros.obstacle_node", {"sensor_x": 0.0, "source_timeout": 0.3}, DOMAIN, log)
    try:
        scan_pub = node.create_publisher(LaserScan, "scan", qos_profile_sensor_data)
        odom_pub = node.create_publisher(Odometry, "odom", 10)
        cmd_pub = node.create_publisher(Twist, "cmd_vel_smoothed", 10)
        out, diagnostics = [], []
        node.create_subscription(Twist, "cmd_vel", lambda m: out.append((m.linear.x, m.angular.z)), 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diagnostics.append(m.status[0]), 10)
        command = Twist()
        command.linear.x = 0.5

        def exchange(seconds, with_scan=True):
            out.clear()
            diagnostics.clear()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if with_scan:
                    scan_pub.publish(_scan(node, 0.55))
                odom_pub.publish(_odometry(node))
                cmd_pub.publish(command)
                ex.spin_once(timeout_sec=0.05)
            return list(out)

        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not [u for u in exchange(1.0) if u != (0.0, 0.0)]:
            assert proc.poll() is None, log.read_text()
        filtered = [u for u in exchange(1.0)]
        assert filtered, log.read_text()
        v = filtered[-1][0]
        assert 0.0 < v < 0.5, (filtered[-3:], diagnostics[-1:])  # the wall 0.55 m ahead slows the command
        status = diagnostics[-1]
        values = {kv.key: kv.value for kv in status.values}
        assert values["status"] == "OPTIMAL" and int(values["rows"]) > 0 and int(values["active_rows"]) >= 1
        # scans stop: after source_timeout the stop, and the reason
        exchange(0.2, with_scan=False)
        stale = exchange(0.8, with_scan=False)
        assert stale and stale[-1] == (0.0, 0.0), stale
        assert "too old" in diagnostics[-1].message, diagnostics[-1].message
        # ~/enable false: the command passes unchanged
        client = node.create_client(SetBool, "/obstacle_filter/enable")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetBool.Request(data=False))
        ex.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.result().success
        passed = exchange(0.8, with_scan=False)
        assert passed and passed[-1] == (0.5, 0.0), passed
    finally:
        rc = stop(proc)
    assert rc == 0, log.read_text()


def test_a_footprint_that_is_not_a_polygon_ends_the_node_with_code_2(tmp_path):
    log = tmp_path / "node.log"
    proc = start("safefilter.ros.obstacle_node", {"footprint": "'[[0.3, 0.2], [-0.2, -0.2], [0.2, -0.2], [-0.2, 0.25]]'"},
                 DOMAIN, log)
    rc = wait_exit(proc, 120.0)
    stop(proc)
    assert rc == 2, log.read_text()
    assert "footprint" in log.read_text() and "simple polygon" in log.read_text()


def _cloud(node, distance, height):
    """A wall ``distance`` ahead as a PointCloud2 (float32 x, y, z), its points ``height`` above the sensor."""
    from sensor_msgs.msg import PointCloud2, PointField

    y = np.arange(-1.5, 1.5, 0.002, dtype=np.float32)
    points = np.column_stack([np.full_like(y, distance), y, np.full_like(y, height)]).astype("<f4")
    msg = PointCloud2()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.header.frame_id = "lidar"
    msg.height, msg.width, msg.point_step, msg.row_step = 1, len(points), 12, 12 * len(points)
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, name in enumerate("xyz")]
    msg.data = points.tobytes()
    return msg


def test_a_point_cloud_source_over_dds(ros, tmp_path):
    from sensor_msgs.msg import PointCloud2

    node, ex = ros
    log = tmp_path / "node.log"
    proc = start("safefilter.ros.obstacle_node", {"sensor_x": 0.0, "source_type": "pointcloud", "sensor_z": 0.2,
                                                  "pointcloud_topic": "points"}, DOMAIN, log)
    try:
        cloud_pub = node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        odom_pub = node.create_publisher(Odometry, "odom", 10)
        cmd_pub = node.create_publisher(Twist, "cmd_vel_smoothed", 10)
        out = []
        node.create_subscription(Twist, "cmd_vel", lambda m: out.append((m.linear.x, m.angular.z)), 10)
        command = Twist()
        command.linear.x = 0.5

        def exchange(seconds, height):
            out.clear()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                cloud_pub.publish(_cloud(node, 0.55, height))
                odom_pub.publish(_odometry(node))
                cmd_pub.publish(command)
                ex.spin_once(timeout_sec=0.05)
            return list(out)

        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not [u for u in exchange(1.0, 0.0) if u != (0.0, 0.0)]:
            assert proc.poll() is None, log.read_text()
        seen = exchange(1.0, 0.0)  # 0.2 m above the base: an obstacle
        assert seen and 0.0 < seen[-1][0] < 0.5, seen[-3:]
        above = exchange(1.0, 0.5)  # 0.7 m above the base: over max_height
        assert above and above[-1] == (0.5, 0.0), above[-3:]
    finally:
        rc = stop(proc)
    assert rc == 0, log.read_text()
