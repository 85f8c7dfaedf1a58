"""Fields of ROS messages that more than one reader decodes: a header stamp in seconds, and a
planar robot's heading from its orientation quaternion. They take any object with the message's
attributes (an rclpy message, or one ``rosbags`` deserialised from a bag)."""

from __future__ import annotations

import math

__all__ = ["stamp_seconds", "yaw_of"]


def stamp_seconds(stamp) -> float:
    """A ``builtin_interfaces/Time`` in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def yaw_of(q) -> float:
    """The heading (rad, about z) of the quaternion ``q`` (``x, y, z, w``)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
