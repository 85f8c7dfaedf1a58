"""``ros2 run safefilter obstacle_filter``: the planar obstacle filter between nav2 (or teleop) and the base (docs/obstacle.md).

Subscribes ``cmd_vel_in_topic`` (Twist, or TwistStamped with ``enable_stamped_cmd_vel``),
``scan_topic`` (LaserScan; or ``pointcloud_topic``, PointCloud2, with ``source_type: pointcloud``) and
``odom_topic`` (Odometry); publishes the filtered command on
``cmd_vel_out_topic`` for each command in, and a DiagnosticArray (status, rows, active rows,
the reason of a fallback) on ``diagnostics_topic``. ``~/enable`` (std_srvs/SetBool) and the
``enabled`` parameter toggle it. Parameters are declared once (:mod:`safefilter.ros.obstacle_logic`);
a bad start-up value ends the node with exit code 2 and the field's name. The loop never raises:
bad data gives the stop and the reason in /diagnostics.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan, PointCloud2
from std_srvs.srv import SetBool

from safefilter.ros.node import parameter_descriptor
from safefilter.ros.messages import stamp_seconds, yaw_of
from safefilter.ros.obstacle_logic import Configuration, ObstacleLogic, node_parameter_specs
from safefilter.ros.pointcloud import cloud_xyz
from safefilter.ros.runtime import run_node

DIAGNOSTIC_NAME = "safefilter: obstacle filter"


class ObstacleFilterNode(Node):
    def __init__(self, **kwargs):
        super().__init__("obstacle_filter", **kwargs)
        specs = node_parameter_specs()
        for name, spec in specs.items():
            self.declare_parameter(name, spec["default"], parameter_descriptor(spec))
        self._names = frozenset(specs)
        self.configuration = Configuration.from_values({name: self.get_parameter(name).value for name in specs})
        self.config = self.configuration.node  # run_node reads config.executor
        self.logic = ObstacleLogic(self.configuration)
        self.logic.warm_up()  # compile the tick before the first command
        node = self.configuration.node
        self._stamped = node.enable_stamped_cmd_vel
        kind = TwistStamped if self._stamped else Twist
        self.cmd_pub = self.create_publisher(kind, node.cmd_vel_out_topic, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, node.diagnostics_topic, 10)
        self.create_subscription(kind, node.cmd_vel_in_topic, self._on_command, 10)
        if node.source_type == "pointcloud":
            self.create_subscription(PointCloud2, node.pointcloud_topic, self._on_cloud, qos_profile_sensor_data)
        else:
            self.create_subscription(LaserScan, node.scan_topic, self._on_scan, qos_profile_sensor_data)
        self.create_subscription(Odometry, node.odom_topic, self._on_odometry, 10)
        self.create_service(SetBool, "~/enable", self._on_enable)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_scan(self, msg: LaserScan):
        self.logic.on_scan(stamp_seconds(msg.header.stamp), msg.angle_min, msg.angle_increment, msg.range_min,
                           msg.range_max, msg.ranges)

    def _on_cloud(self, msg: PointCloud2):
        try:
            points = cloud_xyz(msg)
        except ValueError as error:
            self.logic.on_source_error(f"bad point cloud: {error}")
            return
        self.logic.on_cloud(stamp_seconds(msg.header.stamp), points)

    def _on_odometry(self, msg: Odometry):
        self.logic.on_odometry(stamp_seconds(msg.header.stamp), msg.pose.pose.position.x, msg.pose.pose.position.y,
                               yaw_of(msg.pose.pose.orientation),
                               msg.twist.twist.linear.x, msg.twist.twist.angular.z)

    def _on_command(self, msg):
        twist = msg.twist if self._stamped else msg
        now = self._now()
        try:
            (v, omega), _ = self.logic.command(now, twist.linear.x, twist.angular.z)
        except Exception as error:  # noqa: BLE001 - the loop never raises: the stop, and say why
            self.get_logger().error(f"obstacle filter failed: {type(error).__name__}: {error}; publishing the stop")
            v = omega = 0.0
        out = TwistStamped() if self._stamped else Twist()
        target = out.twist if self._stamped else out
        target.linear.x, target.angular.z = float(v), float(omega)
        if self._stamped:
            out.header.stamp = self.get_clock().now().to_msg()
            out.header.frame_id = self.configuration.node.base_frame_id
        self.cmd_pub.publish(out)
        try:
            self._publish_diagnostics(now)
        except Exception as error:  # noqa: BLE001 - diagnostics must not take the command loop down
            self.get_logger().error(f"diagnostics failed: {type(error).__name__}: {error}")

    def _publish_diagnostics(self, now: float):
        level, message, values = self.logic.diagnostics(now)
        status = DiagnosticStatus(name=DIAGNOSTIC_NAME, hardware_id=self.get_name(), level=bytes([level]),
                                  message=message, values=[KeyValue(key=k, value=v) for k, v in values])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(array)

    def _on_enable(self, request, response):
        # through the parameter, so `ros2 param get` agrees with the service
        result = self.set_parameters([Parameter("enabled", value=bool(request.data))])[0]
        response.success = result.successful
        response.message = "enabled" if request.data else "disabled: commands pass unchanged"
        return response

    def _on_set_parameters(self, params) -> SetParametersResult:
        return self._on_set_parameters_values({p.name: p.value for p in params if p.name in self._names})

    def _on_set_parameters_values(self, changes: dict) -> SetParametersResult:
        if not changes:
            return SetParametersResult(successful=True)
        specs = node_parameter_specs()
        current = self.configuration.values()
        for name, value in changes.items():
            if specs[name]["startup_only"] and value != current.get(name):
                return SetParametersResult(successful=False, reason=f"{name} can only be set at start-up")
        try:
            configuration = Configuration.from_values({**current, **changes})
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        logic = ObstacleLogic(configuration)
        # keep the latest data across a change
        logic.ranges, logic.scan_stamp, logic.velocity, logic.odom_stamp = (
            self.logic.ranges, self.logic.scan_stamp, self.logic.velocity, self.logic.odom_stamp)
        logic._poses = self.logic._poses
        if self.logic.filter.geometry is not None:
            logic.filter.set_scan_geometry(*self.logic.filter.geometry[:2], self.logic.filter.geometry[2],
                                           *self.logic.filter.geometry[3:])
        self.configuration, self.logic = configuration, logic
        self.get_logger().info(f"parameters changed: {changes}")
        return SetParametersResult(successful=True)


def main(argv=None) -> int:
    """Entry point: ``argv`` (default ``sys.argv[1:]``) may hold ``--ros-args ...``."""
    return run_node(ObstacleFilterNode, list(sys.argv[1:] if argv is None else argv), executor_kind="single_threaded",
                    program="obstacle_filter")


if __name__ == "__main__":
    sys.exit(main())
