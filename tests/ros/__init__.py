"""Tests of safefilter.ros that need no ROS: the node logic, its inputs, its configuration, bags."""
