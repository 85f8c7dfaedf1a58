"""The two node processes of the end-to-end benchmark, each spun by a chosen executor.

    python bench/e2e_nodes.py filter single|events --ros-args -p use_sim_time:=true ...
    python bench/e2e_nodes.py relay  single|events --ros-args -p publish_on:=timer|odom ...

``filter``: :class:`safefilter.ros.node.SafetyFilterNode`, unchanged (its own
parameters, e.g. ``publish_on:=timer|ego``). ``relay``: a node with the same topics that
forwards the ego odometry's ``twist.twist.linear.x`` as ``cmd_vel`` without
filtering, either on receipt (``publish_on:=odom``) or, like the filter, on a
``1/dt`` timer of the node clock (``publish_on:=timer``, the latest value).
It subscribes the front odometry and the arm topic as the filter does
(storing / ignoring them), so both receive the same traffic; it
deserialises its odometry the idiomatic way (typed subscriptions), the
filter reads the raw CDR bytes (:func:`safefilter.ros.node.odom_fields`).
"""

from __future__ import annotations

import sys

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import Bool

from safefilter.ros.node import ARM_QOS_VOLATILE


class RelayNode(Node):
    def __init__(self):
        super().__init__("relay")
        self.declare_parameter("publish_on", "odom")
        self.declare_parameter("dt", 0.1)
        self.declare_parameter("ego_odom_topic", "/limo_1/odometry/filtered")
        self.declare_parameter("cmd_vel_topic", "/limo_1/cmd_vel")
        on = self.get_parameter("publish_on").value
        self.pub = self.create_publisher(Twist, self.get_parameter("cmd_vel_topic").value, 10)
        self.v = 0.0
        cb = self._forward if on == "odom" else self._store
        self.create_subscription(Odometry, self.get_parameter("ego_odom_topic").value, cb, 10)
        # the filter's other inputs too, so both nodes receive the same traffic (the front odometry
        # arrives right before the timed ego odometry in every round) and wait on the same entities
        self.declare_parameter("front_odom_topic", "/limo_2/odometry/filtered")
        self.create_subscription(Odometry, self.get_parameter("front_odom_topic").value, self._front, 10)
        self.create_subscription(Bool, "/limo_1/safety_filter/arm", lambda msg: None, ARM_QOS_VOLATILE)
        self.front_v = 0.0
        if on == "timer":
            self.create_timer(float(self.get_parameter("dt").value), self._on_tick)

    def _front(self, msg):
        self.front_v = msg.twist.twist.linear.x

    def _store(self, msg):
        self.v = msg.twist.twist.linear.x

    def _forward(self, msg):
        cmd = Twist()
        cmd.linear.x = msg.twist.twist.linear.x
        self.pub.publish(cmd)

    def _on_tick(self):
        cmd = Twist()
        cmd.linear.x = self.v
        self.pub.publish(cmd)


def main(argv=None) -> int:
    from safefilter.ros.node import SafetyFilterNode
    from safefilter.ros.runtime import run_node

    argv = list(sys.argv[1:] if argv is None else argv)
    which, kind, ros = argv[0], argv[1], argv[2:]
    return run_node(
        SafetyFilterNode if which == "filter" else RelayNode,
        ros,
        executor_kind="events" if kind == "events" else "single_threaded",  # events: a spin_once loop
        on_ready=lambda: print(f"ready {which} {kind}", flush=True),
    )


if __name__ == "__main__":
    sys.exit(main())
