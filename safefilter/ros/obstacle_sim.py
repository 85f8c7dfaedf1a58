"""``safefilter obstacle-sim``: the 2-D emulator over ROS, for the obstacle_filter node (docs/obstacle.md).

A LIMO in a world from YAML (:class:`safefilter.obstacle.world.World`), stepped every ``dt``. Each step it
publishes the odometry (the odometry pose and the measured velocity), the true pose (``ground_truth_topic``)
and, at the lidar's rate, the ray-cast LaserScan; with ``driver`` set, one of the study's nominal drivers
publishes its command on ``nominal_topic``. It applies the latest command on ``cmd_vel_topic`` (none for
``command_timeout``: the stop). With ``lockstep:=true`` it owns the time (``/clock``; run the filter with
``use_sim_time:=true``) and each step waits for a command sent after its measurements. The true footprint
is checked 20 times per hold; ``record_path`` writes the run to an MCAP bag (``safefilter plot BAG --world
WORLD`` draws it) and ``summary_path`` the run's summary (JSON).
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan

from safefilter.obstacle.emulator import Emulator, LimoModel
from safefilter.obstacle.params import LIMO_FOOTPRINT, ObstacleParams
from safefilter.obstacle.study import GOAL_TOLERANCE, filter_params, make_driver
from safefilter.obstacle.world import World
from safefilter.ros.runtime import run_node

#: name: (default, description). Declared once; ``ros2 param describe`` shows the descriptions.
PARAMETERS = {
    "world": ("", "the world's YAML file (config/worlds/obstacle_world.yaml); required"),
    "cmd_vel_topic": ("cmd_vel", "the command applied to the robot (the filter's output)"),
    "scan_topic": ("scan", "the ray-cast LaserScan, at the lidar's rate"),
    "odom_topic": ("odom", "the odometry: its pose and the measured velocity, every step"),
    "ground_truth_topic": ("ground_truth", "the true pose and velocity (Odometry), every step"),
    "nominal_topic": ("cmd_vel_smoothed", "where driver publishes its nominal command (the filter's cmd_vel_in_topic)"),
    "driver": ("", "a nominal driver of the study (goal, tight, direct, teleop, random), or '' for none"),
    "command_timeout": (0.5, "s: a command older than this is the stop"),
    "seed": (0, "the run's seed (the study's seeds: noise and lag from seed + 1, the driver's from seed + 2)"),
    "lockstep": (False, "own the time on /clock and wait each step for a command sent after the measurements"),
    "lockstep_timeout": (0.5, "s (wall): how long a lockstep step waits for the command, then applies the stop "
                             "(the first step waits up to wait_timeout)"),
    "settle": (0.01, "s (wall): in lockstep, after /clock and after the measurements, so that they reach the filter "
                     "before the nominal does"),
    "wait_timeout": (120.0, "s (wall): in lockstep, how long to wait for the filter to subscribe and to answer first "
                            "(its first tick may compile)"),
    "duration": (0.0, "s (simulated): end the run after this; 0 runs until stopped"),
    "record_path": ("", "an MCAP bag of the run (must not exist); '' records nothing"),
    "summary_path": ("", "the run's summary as JSON on exit (collided, pose, time, steps, missed)"),
    "frame_id": ("laser", "the scan's frame"),
}


def stamp_of(seconds: float) -> Time:
    sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def scan_message(scan, stamp: Time, frame_id: str, scan_time: float) -> LaserScan:
    """The emulator's :class:`~safefilter.obstacle.emulator.Scan` as a LaserScan."""
    msg = LaserScan()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.angle_min, msg.angle_increment = scan.angle_min, scan.angle_increment
    msg.angle_max = scan.angle_min + scan.angle_increment * (len(scan.ranges) - 1)
    msg.scan_time = scan_time
    msg.range_min, msg.range_max = scan.range_min, scan.range_max
    msg.ranges = [float(r) for r in scan.ranges]
    return msg


def odometry_message(stamp: Time, pose, velocity, frame: str = "odom") -> Odometry:
    """A pose ``(x, y, yaw)`` and a velocity ``(v, omega)`` as Odometry."""
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, frame, "base_link"
    x, y, yaw = pose
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(x), float(y)
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(velocity[0]), float(velocity[1])
    return msg


def _twist(command) -> Twist:
    msg = Twist()
    msg.linear.x, msg.angular.z = float(command[0]), float(command[1])
    return msg


class ObstacleSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("obstacle_sim", **kwargs)
        for name, (default, description) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=description))
        value = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.cfg = value
        if not value["world"]:
            raise ValueError("world must name a world YAML file (config/worlds/obstacle_world.yaml)")
        for name in ("command_timeout", "lockstep_timeout", "settle", "wait_timeout", "duration"):
            if not (math.isfinite(float(value[name])) and float(value[name]) >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value[name]!r}")
        try:
            self.world = World.from_yaml(value["world"])
        except OSError as error:
            raise ValueError(f"world {value['world']!r} cannot be read: {error.strerror}") from None
        self.model = LimoModel()
        outline = ObstacleParams(footprint=LIMO_FOOTPRINT).outline()
        seed = int(value["seed"])
        self.emulator = Emulator(self.world, self.model, outline, np.random.default_rng(seed + 1))
        self.driver = None
        if value["driver"]:
            self.driver = make_driver(value["driver"], filter_params(self.model, self.world), self.world,
                                      np.random.default_rng(seed))
        self.driver_rng = np.random.default_rng(seed + 2)
        self.command, self.command_time, self.commands = (0.0, 0.0), -math.inf, 0
        self.lockstep = bool(value["lockstep"])
        self.scan_pub = self.create_publisher(LaserScan, value["scan_topic"], qos_profile_sensor_data)
        self.odom_pub = self.create_publisher(Odometry, value["odom_topic"], 10)
        self.truth_pub = self.create_publisher(Odometry, value["ground_truth_topic"], 10)
        self.nominal_pub = self.create_publisher(Twist, value["nominal_topic"], 10) if self.driver else None
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if self.lockstep else None
        self.create_subscription(Twist, value["cmd_vel_topic"], self._on_command, 10)
        self.recorder = None
        if value["record_path"]:
            from safefilter.ros.bag import BagRecorder

            topics = {value["odom_topic"]: "odom", value["ground_truth_topic"]: "odom", value["scan_topic"]: "scan",
                      value["cmd_vel_topic"]: "cmd"}
            if self.driver:  # unless the nominal is the command itself (no filter): then once
                topics.setdefault(value["nominal_topic"], "cmd")
            self.recorder = BagRecorder(value["record_path"], topics)
        self._last_scan = None
        self.steps, self.missed, self.reached = 0, 0, False

    def _now(self) -> float:
        """The step's time: simulated in lockstep, else the node's clock."""
        if self.lockstep:
            return self.emulator.time
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_command(self, msg: Twist):
        command = (float(msg.linear.x), float(msg.angular.z))
        if all(math.isfinite(c) for c in command):
            self.command, self.command_time = command, self._now()
            self.commands += 1

    def _publish(self, topic: str, publisher, msg, stamp_ns: int):
        publisher.publish(msg)
        if self.recorder is not None:
            self.recorder.write(topic, msg, stamp_ns)

    def _measure(self, executor):
        """Publish the step's measurements (and the driver's nominal); they are stamped with its time."""
        now = self._now()
        stamp, stamp_ns = stamp_of(now), int(round(now * 1e9))
        cfg = self.cfg
        scan = self.emulator.scan
        if scan is not self._last_scan:
            self._last_scan = scan
            msg = scan_message(scan, stamp_of(scan.stamp) if self.lockstep else stamp, cfg["frame_id"], self.model.scan_period)
            self._publish(cfg["scan_topic"], self.scan_pub, msg, stamp_ns)
        self._publish(cfg["odom_topic"], self.odom_pub,
                      odometry_message(stamp, self.emulator.odometry_pose, self.emulator.measured_velocity()), stamp_ns)
        self._publish(cfg["ground_truth_topic"], self.truth_pub,
                      odometry_message(stamp, self.emulator.pose, self.emulator.velocity, frame="map"), stamp_ns)
        if self.driver is not None:
            nominal = self.driver(self.emulator, self.driver_rng)
            if self.lockstep:  # the filter ticks on the nominal: its measurements first
                self._settle(executor)
            if cfg["nominal_topic"] == cfg["cmd_vel_topic"]:  # recorded as the applied command
                self.nominal_pub.publish(_twist(nominal))
            else:
                self._publish(cfg["nominal_topic"], self.nominal_pub, _twist(nominal), stamp_ns)

    def _step(self, fresh: bool):
        command = self.command if fresh else (0.0, 0.0)
        if self.recorder is not None:
            self.recorder.write(self.cfg["cmd_vel_topic"], _twist(command), int(round(self._now() * 1e9)))
        self.emulator.step(command)
        self.steps += 1
        if self.world.goal is not None:
            x, y, _ = self.emulator.pose
            self.reached |= math.hypot(x - self.world.goal[0], y - self.world.goal[1]) < GOAL_TOLERANCE

    def _settle(self, executor):
        end = time.monotonic() + float(self.cfg["settle"])
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=max(0.0, end - time.monotonic()))

    def _send_clock(self):
        msg = Clock()
        msg.clock = stamp_of(self.emulator.time)
        self.clock_pub.publish(msg)

    def _done(self) -> bool:
        duration = float(self.cfg["duration"])
        return duration > 0.0 and self.emulator.time >= duration - 1e-9

    def _wait_for_filter(self, executor):
        deadline = time.monotonic() + float(self.cfg["wait_timeout"])
        while time.monotonic() < deadline and rclpy.ok():
            listening = self.scan_pub.get_subscription_count() > 0 and self.count_publishers(self.cfg["cmd_vel_topic"]) > 0
            if listening and (self.nominal_pub is None or self.nominal_pub.get_subscription_count() > 0):
                break
            self._send_clock()
            executor.spin_once(timeout_sec=0.05)
        else:
            self.get_logger().warning("no filter found; running anyway")
        end = time.monotonic() + 0.3  # let it finish starting (its subscriptions' matching)
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)

    def run(self, executor) -> int:
        """Step until ``duration`` (or until stopped): in lockstep each step waits for its command, else on the wall clock."""
        cfg = self.cfg
        if self.lockstep:
            self._wait_for_filter(executor)
        wall_next = time.monotonic()
        while rclpy.ok() and not self._done():
            if self.lockstep:
                self._send_clock()
                self._settle(executor)
                before = self.commands
                self._measure(executor)
                start = time.monotonic()
                # the first answer may wait for the filter's first compilation
                limit = float(cfg["wait_timeout"] if self.steps == 0 else cfg["lockstep_timeout"])
                while self.commands == before and rclpy.ok() and time.monotonic() - start <= limit:
                    executor.spin_once(timeout_sec=0.005)
                fresh = self.commands > before
                self.missed += not fresh
            else:
                self._measure(executor)
                wall_next += self.model.dt
                while time.monotonic() < wall_next:
                    executor.spin_once(timeout_sec=max(0.0, wall_next - time.monotonic()))
                fresh = self._now() - self.command_time <= float(cfg["command_timeout"])
            self._step(fresh)
        if self.missed:
            self.get_logger().warning(f"{self.missed} lockstep step(s) without a command in time (the stop applied)")
        return 0

    def close(self):
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        if self.cfg["summary_path"]:
            x, y, yaw = self.emulator.pose
            with open(self.cfg["summary_path"], "w") as stream:
                json.dump({"collided": bool(self.emulator.collided), "collided_static": bool(self.emulator.collided_static),
                           "pose": [float(x), float(y), float(yaw)], "time": float(self.emulator.time),
                           "steps": self.steps, "missed": self.missed, "reached": self.reached}, stream)


def main(argv=None) -> int:
    """Entry point (``safefilter obstacle-sim --ros-args -p world:=W.yaml ...``)."""
    return run_node(ObstacleSimNode, list(sys.argv[1:] if argv is None else argv), executor_kind="single_threaded",
                    program="obstacle-sim", drive=ObstacleSimNode.run)


if __name__ == "__main__":
    sys.exit(main())
