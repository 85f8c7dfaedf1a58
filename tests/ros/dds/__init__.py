"""Tests of the node over real DDS on loopback (rclpy, a private domain)."""
