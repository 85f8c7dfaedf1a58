"""``python -m safefilter.ros.obstacle_sim``: the 2-D emulator over ROS, for the obstacle_filter node (docs/obstacle.md).

A LIMO in a world from YAML (:class:`safefilter.obstacle.world.World`), stepped on a wall-clock timer every
``dt``: it holds the latest command on ``cmd_vel_topic`` (none for ``command_timeout``: the stop), publishes
``odom_topic`` (Odometry: the odometry pose and the measured velocity) every step and the ray-cast LaserScan on
``scan_topic`` at the lidar's rate, both stamped now. The true footprint is checked 20 times per hold; on shutdown
the run's summary (collided, the final pose, the least clearance) goes to ``summary_path`` (JSON) if set.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

from safefilter.obstacle.emulator import Emulator, LimoModel
from safefilter.obstacle.params import ObstacleParams, LIMO_FOOTPRINT
from safefilter.obstacle.world import World
from safefilter.ros.runtime import run_node


class ObstacleSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("obstacle_sim", **kwargs)
        declared = {"world": "", "cmd_vel_topic": "cmd_vel", "scan_topic": "scan", "odom_topic": "odom",
                    "command_timeout": 0.5, "seed": 0, "summary_path": "", "frame_id": "laser"}
        for name, default in declared.items():
            self.declare_parameter(name, default)
        value = {name: self.get_parameter(name).value for name in declared}
        if not value["world"]:
            raise ValueError("world must name a world YAML file (config/worlds/obstacle_world.yaml)")
        self.world = World.from_yaml(value["world"])
        self.model = LimoModel()
        outline = ObstacleParams(footprint=LIMO_FOOTPRINT).outline()
        self.emulator = Emulator(self.world, self.model, outline, np.random.default_rng(int(value["seed"])))
        self.command, self.command_time = (0.0, 0.0), -math.inf
        self.command_timeout = float(value["command_timeout"])
        self.summary_path = value["summary_path"]
        self.frame_id = value["frame_id"]
        self.scan_pub = self.create_publisher(LaserScan, value["scan_topic"], qos_profile_sensor_data)
        self.odom_pub = self.create_publisher(Odometry, value["odom_topic"], 10)
        self.create_subscription(Twist, value["cmd_vel_topic"], self._on_command, 10)
        self._last_scan = None
        self.steps = 0
        self.create_timer(self.model.dt, self._step)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_command(self, msg: Twist):
        command = (float(msg.linear.x), float(msg.angular.z))
        if all(math.isfinite(c) for c in command):
            self.command, self.command_time = command, self._now()

    def _step(self):
        fresh = self._now() - self.command_time <= self.command_timeout
        self.emulator.step(self.command if fresh else (0.0, 0.0))
        self.steps += 1
        stamp = self.get_clock().now().to_msg()
        scan = self.emulator.scan
        if scan is not self._last_scan:
            self._last_scan = scan
            msg = LaserScan()
            msg.header.stamp, msg.header.frame_id = stamp, self.frame_id
            msg.angle_min, msg.angle_increment = scan.angle_min, scan.angle_increment
            msg.angle_max = scan.angle_min + scan.angle_increment * (len(scan.ranges) - 1)
            msg.scan_time = self.model.scan_period
            msg.range_min, msg.range_max = scan.range_min, scan.range_max
            msg.ranges = [float(r) for r in scan.ranges]
            self.scan_pub.publish(msg)
        odom = Odometry()
        odom.header.stamp, odom.header.frame_id, odom.child_frame_id = stamp, "odom", "base_link"
        x, y, yaw = self.emulator.odometry_pose
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(x), float(y)
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
        v, omega = self.emulator.measured_velocity()
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = float(v), float(omega)
        self.odom_pub.publish(odom)

    def close(self):
        if self.summary_path:
            x, y, yaw = self.emulator.pose
            with open(self.summary_path, "w") as stream:
                json.dump({"collided": bool(self.emulator.collided), "pose": [float(x), float(y), float(yaw)],
                           "time": float(self.emulator.time), "steps": self.steps}, stream)


def main(argv=None) -> int:
    """Entry point: ``argv`` (default ``sys.argv[1:]``) may hold ``--ros-args ...``."""
    return run_node(ObstacleSimNode, list(sys.argv[1:] if argv is None else argv), executor_kind="single_threaded")


if __name__ == "__main__":
    sys.exit(main())
