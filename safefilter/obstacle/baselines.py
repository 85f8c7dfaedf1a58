"""nav2 collision monitor's models, from its documented behaviour and source (nav2_collision_monitor), for the study.

- ``stop`` / ``slowdown``: a polygon fixed in the base frame; if at least ``min_points``
  points are inside, the whole command is zero (stop) or scaled by ``slowdown_ratio``.
- ``approach``: the command is simulated forward from the robot's pose in steps of
  ``simulation_time_step`` up to ``time_before_collision`` (``Polygon::getCollisionTime``:
  project one step, then count the points inside the footprint); the first step with
  ``min_points`` inside gives the collision time ``t`` (0 when they are inside the footprint as it
  stands), and the command is scaled by
  ``t / time_before_collision`` when that is below 1.

Points are the scan's, in the base frame now (the emulator moves them by odometry, as the
collision monitor does with tf). docs/obstacle.md.
"""

from __future__ import annotations

import numpy as np


def _inside(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points ``(n, 2)`` inside ``polygon`` ``(k, 2)`` (crossing rule), as nav2's ``isPointInside``."""
    x, y = points[:, 0][:, None], points[:, 1][:, None]
    px, py = polygon[:, 0][None, :], polygon[:, 1][None, :]
    qx, qy = np.roll(px, -1, axis=1), np.roll(py, -1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = ((py > y) != (qy > y)) & (x < px + (y - py) * (qx - px) / (qy - py))
    return (np.sum(crossing, axis=1) % 2) == 1


def box(x_min, x_max, half_width) -> np.ndarray:
    return np.array([[x_max, half_width], [x_max, -half_width], [x_min, -half_width], [x_min, half_width]])


class StopSlowdown:
    """nav2's stop and slowdown polygons (the tutorial's layout: boxes around the footprint, ahead)."""

    name = "stop_slowdown"

    def __init__(self, outline: np.ndarray, stop_ahead=0.15, slow_ahead=0.4, side=0.05, slowdown_ratio=0.3,
                 min_points=4):
        x_min, x_max = float(outline[:, 0].min()), float(outline[:, 0].max())
        half = float(np.abs(outline[:, 1]).max())
        self.stop = box(x_min, x_max + stop_ahead, half + side)
        self.slow = box(x_min, x_max + slow_ahead, half + 2 * side)
        self.slowdown_ratio, self.min_points = slowdown_ratio, min_points

    def command(self, u_nom, points, velocity):
        if np.count_nonzero(_inside(self.stop, points)) >= self.min_points:
            return (0.0, 0.0)
        if np.count_nonzero(_inside(self.slow, points)) >= self.min_points:
            return (u_nom[0] * self.slowdown_ratio, u_nom[1] * self.slowdown_ratio)
        return tuple(u_nom)


class Approach:
    """nav2's approach model on the robot's footprint (``time_before_collision`` as in nav2's tutorial)."""

    name = "approach"

    def __init__(self, outline: np.ndarray, time_before_collision=1.2, simulation_time_step=0.1, min_points=4):
        self.outline = np.asarray(outline, float)
        self.time_before_collision, self.step, self.min_points = time_before_collision, simulation_time_step, min_points
        self.reach = float(np.max(np.hypot(self.outline[:, 0], self.outline[:, 1])))

    def collision_time(self, points, velocity) -> float:
        v, omega = velocity
        travel = abs(v) * self.time_before_collision + self.reach + 0.1
        near = points[np.hypot(points[:, 0], points[:, 1]) <= travel]
        if len(near) < self.min_points:
            return -1.0
        if np.count_nonzero(_inside(self.outline, near)) >= self.min_points:
            return 0.0  # nav2 checks the footprint where it stands first: inside already, the stop
        x = y = theta = 0.0
        time = 0.0
        while time <= self.time_before_collision:
            # projectState: the pose moved by the velocity for one step (nav2 kinematics.cpp)
            x += v * np.cos(theta) * self.step
            y += v * np.sin(theta) * self.step
            theta += omega * self.step
            c, s = np.cos(theta), np.sin(theta)
            dx, dy = near[:, 0] - x, near[:, 1] - y
            local = np.column_stack([c * dx + s * dy, -s * dx + c * dy])
            if np.count_nonzero(_inside(self.outline, local)) >= self.min_points:
                return time
            time += self.step
        return -1.0

    def command(self, u_nom, points, velocity):
        time = self.collision_time(points, u_nom)
        if time >= 0.0:
            ratio = time / self.time_before_collision
            if ratio < 1.0:
                return (u_nom[0] * ratio, u_nom[1] * ratio)
        return tuple(u_nom)
