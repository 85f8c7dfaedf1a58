"""odom_fields (the node's raw-CDR reader) against rclpy's deserialisation of the same bytes."""

import pytest
from rclpy.serialization import serialize_message

from nav_msgs.msg import Odometry
from safefilter.ros.node import odom_fields


@pytest.mark.parametrize("frame", ["", "o", "odom", "map_12", "limo_1/odom"])
@pytest.mark.parametrize("child", ["", "b", "limo_1/base_link", "x" * 13])
def test_odom_fields_matches_deserialisation(frame, child):
    m = Odometry()
    m.header.frame_id, m.child_frame_id = frame, child
    m.header.stamp.sec, m.header.stamp.nanosec = 1234, 567_890_123
    m.pose.pose.position.x, m.pose.pose.position.y = 3.25 + len(frame), -7.0
    m.pose.pose.orientation.w = 0.5
    m.pose.covariance[0] = m.pose.covariance[35] = 9.0
    m.twist.twist.linear.x, m.twist.twist.linear.y = -0.125 * len(child) - 1e-300, 2.0
    m.twist.covariance[0] = 11.0
    data = serialize_message(m)
    assert odom_fields(data) == (m.pose.pose.position.x, m.twist.twist.linear.x, 1234 * 1_000_000_000 + 567_890_123)


def test_odom_fields_nan_and_unknown_encapsulation():
    m = Odometry()
    m.twist.twist.linear.x = float("nan")
    p, v, _ = odom_fields(serialize_message(m))
    assert p == 0.0 and v != v
    data = bytearray(serialize_message(m))
    data[1] = 0x07  # e.g. an XCDR2 encapsulation: not read here (the node then deserialises)
    assert odom_fields(bytes(data)) is None
