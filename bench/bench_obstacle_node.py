"""The obstacle_filter node end to end through ROS 2: a scan, odometry and a command in, ``cmd_vel`` out (rclpy, Fast
DDS, loopback only, the node in its own process and ``ROS_DOMAIN_ID``).

The node publishes one command per command in. Each timed round publishes a fresh 720-beam ``LaserScan`` (a room
and a box, stamped now), the odometry and the command, then spins until the filtered command arrives. Between the
two are two process hops, the node's deserialisation of the scan and, filtering, its tick. Two configurations in
the group ``obstacle-e2e``: ``passthrough`` (``enabled: false``, the same traffic, the command passed unchanged: the
baseline) and ``filter`` (``enabled: true``; the command is slowed, checked). The ratio is what filtering adds.

    cd bench && python -m pytest -q bench_obstacle_node.py -p no:cacheprovider --benchmark-columns=median,min
"""

from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import LaserScan  # noqa: E402

from _common import Participant, spin_until, start_node, stop_node  # noqa: E402

ROUNDS = int(os.environ.get("BENCH_E2E_ROUNDS", "500"))
WARMUP = 100
BEAMS = 720
CONFIGS = {"passthrough": {"enabled": False}, "filter": {"enabled": True}}
DOMAIN_BASE = 191


def _start(params, domain, log_path):
    return start_node(["-m", "safefilter.ros.obstacle_node"], params, domain, log_path)


def _ranges():
    """A 6 m x 4 m room seen from (1.5, 2.0) heading +x, with a 0.4 m box 0.6 m ahead."""
    angles = -math.pi + 2.0 * math.pi / BEAMS * np.arange(BEAMS)
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        walls = np.minimum.reduce([np.where(c > 0, 4.5 / c, np.inf), np.where(c < 0, -1.5 / c, np.inf),
                                   np.where(s > 0, 2.0 / s, np.inf), np.where(s < 0, -2.0 / s, np.inf)])
        box = np.where((c > 0) & (np.abs(0.6 * s / np.maximum(c, 1e-9)) <= 0.2), 0.6 / np.maximum(c, 1e-9), np.inf)
    return [float(r) for r in np.minimum(walls, box)]


class Driver(Participant):
    def __init__(self, domain):
        super().__init__(domain, "obstacle_e2e_driver")
        self.scan_pub = self.node.create_publisher(LaserScan, "scan", qos_profile_sensor_data)
        self.odom_pub = self.node.create_publisher(Odometry, "odom", 10)
        self.cmd_pub = self.node.create_publisher(Twist, "cmd_vel_smoothed", 10)
        self.node.create_subscription(Twist, "cmd_vel", self._on_cmd, 10)
        self.got, self.last_u, self.misses = 0, math.nan, 0
        self.scan = LaserScan()
        self.scan.header.frame_id = "laser"
        self.scan.angle_min, self.scan.angle_increment = -math.pi, 2.0 * math.pi / BEAMS
        self.scan.angle_max = self.scan.angle_min + self.scan.angle_increment * (BEAMS - 1)
        self.scan.range_min, self.scan.range_max = 0.1, 8.0
        self.scan.ranges = _ranges()
        self.odom = Odometry()
        self.odom.pose.pose.orientation.w = 1.0
        self.odom.twist.twist.linear.x = 0.3
        self.cmd = Twist()
        self.cmd.linear.x = 0.5

    def _on_cmd(self, msg):
        self.got += 1
        self.last_u = msg.linear.x

    def round_trip(self, timeout=1.0):
        want = self.got + 1
        stamp = self.node.get_clock().now().to_msg()
        self.scan.header.stamp = stamp
        self.odom.header.stamp = stamp
        self.scan_pub.publish(self.scan)
        self.odom_pub.publish(self.odom)
        self.cmd_pub.publish(self.cmd)
        if not spin_until(self.ex, lambda: self.got >= want, timeout):
            self.misses += 1
            return
        self.got = want

    def wait_connected(self, timeout=60.0):
        return spin_until(self.ex, lambda: self.cmd_pub.get_subscription_count() > 0
                          and self.node.count_publishers("cmd_vel") > 0, timeout)


@pytest.mark.parametrize("config", list(CONFIGS))
def test_obstacle_e2e(benchmark, tmp_path, config):
    domain = DOMAIN_BASE + list(CONFIGS).index(config)
    proc = _start({"sensor_x": 0.0, **CONFIGS[config]}, domain, tmp_path / "node.log")
    drv = None
    try:
        drv = Driver(domain)
        assert drv.wait_connected(), (tmp_path / "node.log").read_text()
        # until the node answers (its first tick compiles or loads the cached tick)
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not (drv.got and (not CONFIGS[config]["enabled"] or 0.0 < drv.last_u)):
            drv.round_trip(timeout=0.5)
            assert proc.poll() is None, (tmp_path / "node.log").read_text()
        for _ in range(WARMUP):
            drv.round_trip(timeout=0.5)
        drv.misses = 0
        if CONFIGS[config]["enabled"]:
            assert 0.0 < drv.last_u < 0.5, drv.last_u  # filtering: the box 0.6 m ahead slows the command
        else:
            assert drv.last_u == 0.5
        benchmark.group = "obstacle-e2e"
        benchmark.extra_info.update(what=f"obstacle_filter node, {config}: scan + odom + command in, cmd_vel out",
                                    iterations=1, baseline=config == "passthrough")
        benchmark.pedantic(drv.round_trip, rounds=ROUNDS, iterations=1)
        benchmark.extra_info["misses"] = drv.misses
        assert drv.misses <= ROUNDS // 100, f"{drv.misses} rounds without a command"
    finally:
        if drv is not None:
            drv.close()
        rc = stop_node(proc)
    assert rc in (0, -signal.SIGINT), (tmp_path / "node.log").read_text()
