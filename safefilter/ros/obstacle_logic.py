"""The obstacle filter node's logic without ROS: its configuration, the latest scan and odometry, a tick (docs/obstacle.md).

:class:`ObstacleNodeConfig` declares every node parameter once (the problem's
:class:`~safefilter.obstacle.params.ObstacleParams` fields and nav2's names for the node's own);
:class:`ObstacleLogic` keeps the latest scan and odometry and filters one command, never raising:
a stale, missing or future scan, or bad numbers, give the stop with a reason for /diagnostics.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from safefilter.names import ERROR, OK, STATUS_NAMES, WARN
from safefilter.obstacle.params import ObstacleParams
from safefilter.obstacle.sources import cloud_to_ranges, virtual_scan_geometry
from safefilter.parameters import parameter, parameter_specs, validate_fields

#: ObstacleParams fields the node sets from its own nav2-named parameter.
_FROM_NODE = {"max_scan_age": "source_timeout"}


@dataclass(frozen=True)
class ObstacleNodeConfig:
    """The node's own parameters (nav2 collision monitor's names where it has one)."""

    cmd_vel_in_topic: str = parameter("cmd_vel_smoothed", check="topic", startup_only=True, description="the command to filter (nav2's controller or a joystick)")
    cmd_vel_out_topic: str = parameter("cmd_vel", check="topic", startup_only=True, description="the filtered command")
    enable_stamped_cmd_vel: bool = parameter(False, check="bool", startup_only=True, description="geometry_msgs/TwistStamped on both command topics (else Twist)")
    base_frame_id: str = parameter("base_link", check="string", description="the robot's base frame: frame of the footprint and of the output TwistStamped")
    source_type: str = parameter("scan", check="choice", choices=("scan", "pointcloud"), startup_only=True, description="the obstacle source: scan_topic (LaserScan) or pointcloud_topic (PointCloud2, as a virtual scan)")
    scan_topic: str = parameter("scan", check="topic", startup_only=True, description="sensor_msgs/LaserScan source")
    pointcloud_topic: str = parameter("pointcloud", check="topic", startup_only=True, description="sensor_msgs/PointCloud2 source (source_type pointcloud), in the sensor's frame")
    min_height: float = parameter(0.05, unit="m", check="finite", description="pointcloud: the lowest point that is an obstacle, above base_frame_id")
    max_height: float = parameter(0.5, unit="m", check="finite", description="pointcloud: the highest point that is an obstacle, above base_frame_id")
    pointcloud_beams: int = parameter(1440, check="count", description="pointcloud: beams of the virtual scan (binning moves a point by at most 2 r sin(pi / (2 beams)))")
    pointcloud_range_max: float = parameter(10.0, unit="m", check="positive", description="pointcloud: points farther than this are dropped")
    odom_topic: str = parameter("odom", check="topic", startup_only=True, description="nav_msgs/Odometry: measured velocity and the pose that moves the scan to now")
    source_timeout: float = parameter(0.2, unit="s", check="positive", description="a scan older than this (or none) gives the stop; so does odometry older than this")
    sensor_x: float = parameter(0.1, unit="m", check="finite", description="lidar position ahead of base_frame_id (no tf: a parameter)")
    sensor_y: float = parameter(0.0, unit="m", check="finite", description="lidar position left of base_frame_id")
    sensor_yaw: float = parameter(0.0, unit="rad", check="finite", description="lidar yaw in base_frame_id")
    sensor_z: float = parameter(0.0, unit="m", check="finite", description="pointcloud: the sensor's height above base_frame_id (the sensor level)")
    enabled: bool = parameter(True, check="bool", description="filter the command (false: pass it through unchanged)")
    diagnostics_topic: str = parameter("/diagnostics", check="topic", startup_only=True, description="diagnostic_msgs/DiagnosticArray output")

    def __post_init__(self):
        validate_fields(self)
        if not self.min_height < self.max_height:
            raise ValueError(f"min_height must be < max_height, got {self.min_height!r} >= {self.max_height!r}")


def node_parameter_specs() -> dict:
    """Every node parameter in declaration order: the problem's fields first (without those the node
    names itself, ``max_scan_age`` being ``source_timeout``), then the node's."""
    specs = {name: spec for name, spec in parameter_specs(ObstacleParams).items() if name not in _FROM_NODE}
    specs.update(parameter_specs(ObstacleNodeConfig))
    return specs


@dataclass(frozen=True)
class Configuration:
    params: ObstacleParams
    node: ObstacleNodeConfig

    @classmethod
    def from_values(cls, values: dict) -> "Configuration":
        """From a flat ``{parameter: value}`` dict (missing: defaults); ``ValueError`` naming a bad or unknown one."""
        specs = node_parameter_specs()
        unknown = set(values) - set(specs)
        if unknown:
            raise ValueError(f"unknown parameter(s): {sorted(unknown)}")
        merged = {name: spec["default"] for name, spec in specs.items()} | dict(values)
        node = ObstacleNodeConfig(**{f.name: merged[f.name] for f in fields(ObstacleNodeConfig)})
        problem = {f.name: merged[f.name] for f in fields(ObstacleParams) if f.name not in _FROM_NODE}
        problem["max_scan_age"] = node.source_timeout
        return cls(ObstacleParams(**problem), node)

    def values(self) -> dict:
        out = {name: getattr(self.params, name) for name in node_parameter_specs() if hasattr(self.params, name)
               and name not in {f.name for f in fields(ObstacleNodeConfig)}}
        out.update({f.name: getattr(self.node, f.name) for f in fields(ObstacleNodeConfig)})
        return out


class ObstacleLogic:
    """The latest scan and odometry, and one filtered command per nominal."""

    def __init__(self, configuration: Configuration):
        from safefilter.obstacle.filter import ObstacleFilter

        self.configuration = configuration
        node = configuration.node
        self.filter = ObstacleFilter(configuration.params, (node.sensor_x, node.sensor_y, node.sensor_yaw))
        self.ranges = None
        self.scan_stamp = None
        self.velocity = None
        self.odom_stamp = None
        self._poses = deque(maxlen=256)  # (stamp, x, y, yaw) of odometry
        self.last = None
        self.scan_error = ""

    def warm_up(self) -> None:
        """Compile the tick before the first command, on a throwaway filter of the same parameters (an
        empty 360-beam scan), so the first command does not wait for numba; this logic's state is untouched."""
        from safefilter.obstacle.filter import ObstacleFilter

        node = self.configuration.node
        probe = ObstacleFilter(self.configuration.params, (node.sensor_x, node.sensor_y, node.sensor_yaw))
        beams = 360
        probe.set_scan_geometry(-math.pi, 2.0 * math.pi / beams, beams, 0.1, 8.0)
        probe.filter((0.0, 0.0), (0.0, 0.0), np.full(beams, np.inf), scan_stamp=0.0, scan_pose=(0.0, 0.0, 0.0))

    def on_scan(self, stamp: float, angle_min, angle_increment, range_min, range_max, ranges) -> None:
        """A LaserScan (its stamp in seconds). A geometry that cannot be a scan is kept as an error
        (the stop and the reason in diagnostics), never raised."""
        ranges = np.asarray(ranges, dtype=np.float64)
        try:
            if not self.filter.matches(angle_min, angle_increment, len(ranges), range_min, range_max):
                self.filter.set_scan_geometry(angle_min, angle_increment, len(ranges), range_min, range_max)
        except ValueError as error:
            self.scan_error, self.ranges, self.scan_stamp = f"bad scan: {error}", None, None
            return
        self.scan_error = ""
        self.ranges, self.scan_stamp = ranges, float(stamp)

    def on_cloud(self, stamp: float, points) -> None:
        """A point cloud's (k, 3) points in the sensor frame, as the virtual scan of
        :mod:`safefilter.obstacle.sources`."""
        node = self.configuration.node
        angle_min, increment, beams, range_min, range_max = virtual_scan_geometry(node.pointcloud_beams,
                                                                                  node.pointcloud_range_max)
        ranges = cloud_to_ranges(points, beams, range_max, node.min_height, node.max_height, node.sensor_z)
        self.on_scan(stamp, angle_min, increment, range_min, range_max, ranges)

    def on_source_error(self, reason: str) -> None:
        """A source message that cannot be read: the stop and ``reason`` until the next good one."""
        self.scan_error, self.ranges, self.scan_stamp = reason, None, None

    def on_odometry(self, stamp: float, x: float, y: float, yaw: float, v: float, omega: float) -> None:
        self.velocity = (float(v), float(omega))
        self.odom_stamp = float(stamp)
        self._poses.append((float(stamp), float(x), float(y), float(yaw)))

    def pose_at(self, stamp: float):
        """The odometry pose ``(x, y, yaw)`` nearest ``stamp`` (None without odometry)."""
        if not self._poses:
            return None
        times = np.array([p[0] for p in self._poses])
        return self._poses[int(np.argmin(np.abs(times - stamp)))][1:]

    def motion_since(self, stamp: float) -> tuple[float, float, float]:
        """The latest odometry pose in the base frame of the pose at ``stamp`` (the sample nearest it)."""
        if len(self._poses) < 2:
            return (0.0, 0.0, 0.0)
        x0, y0, t0 = self.pose_at(stamp)
        _, x1, y1, t1 = self._poses[-1]
        c, s = math.cos(t0), math.sin(t0)
        return (c * (x1 - x0) + s * (y1 - y0), -s * (x1 - x0) + c * (y1 - y0),
                math.atan2(math.sin(t1 - t0), math.cos(t1 - t0)))

    def command(self, now: float, v_nom: float, omega_nom: float):
        """The command to publish for the nominal ``(v_nom, omega_nom)`` at time ``now`` (s), and the tick's
        :class:`~safefilter.obstacle.filter.FilterResult`. Never raises."""
        node = self.configuration.node
        if not node.enabled:
            self.last = None
            return (float(v_nom), float(omega_nom)), None
        if self.scan_error:
            result = self.filter.stop(self.scan_error)
        elif self.ranges is None:
            result = self.filter.stop("no scan yet")
        elif self.velocity is None or not (now - self.odom_stamp <= node.source_timeout):
            result = self.filter.stop("odometry missing or older than source_timeout")
        else:
            result = self.filter.filter((v_nom, omega_nom), self.velocity, self.ranges, age=now - self.scan_stamp,
                                        motion=self.motion_since(self.scan_stamp), scan_stamp=self.scan_stamp,
                                        scan_pose=self.pose_at(self.scan_stamp))
        self.last = result
        return result.u, result

    def diagnostics(self, now: float) -> tuple[int, str, list[tuple[str, str]]]:
        """``(level, message, key-values)`` of the last tick for /diagnostics."""
        result = self.last
        if not self.configuration.node.enabled:
            return OK, "disabled: commands pass unchanged", []
        if result is None:
            return WARN, "no command filtered yet", []
        level = {0: OK, 1: WARN}.get(result.status, ERROR)
        rows = self.filter.active_rows() if result.rows else []
        binding = [row for row in rows if abs(row[0] * result.u[0] + row[1] * result.u[1] - row[2]) <= 1e-9 + 1e-9 * abs(row[2])]
        values = [("status", STATUS_NAMES[result.status]), ("rows", str(result.rows)), ("active_rows", str(len(binding))),
                  ("invalid_beams", str(result.invalid_beams)), ("reason", result.reason),
                  ("least_clearance_h", f"{min((row[2] for row in rows), default=math.inf):.4f}"),
                  ("scan_age", f"{now - self.scan_stamp:.4f}" if self.scan_stamp is not None else "none")]
        message = STATUS_NAMES[result.status] + (f": {result.reason}" if result.reason else "")
        return level, message, values


__all__ = ["ObstacleNodeConfig", "Configuration", "ObstacleLogic", "node_parameter_specs"]
