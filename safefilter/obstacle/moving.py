"""Moving or static: each scan point classified against earlier scans (docs/design.md, section 11, "Moving points").

A point is static when it lies within ``static_tolerance`` of the outline of each of three
earlier scans, taken ``static_window / 3``, ``2/3`` and ``1x`` before it (outline: the scan's points
joined where neighbours are closer than ``LINK``), all in the odometry frame. Any other point is
moving, and so is every point within ``moving_extent`` of a moving one (the rest of a moving
obstacle whose sides slide along themselves). Until three such scans exist every point is moving.
:meth:`MovingPoints.classify` returns each beam's extra margin for the tick.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.spatial import cKDTree

from safefilter.obstacle.params import ObstacleParams

#: Neighbouring points of a scan closer than this are one surface (m).
LINK = 0.15
#: Fractions of ``static_window`` at which the reference scans are taken.
LAGS = (1.0 / 3.0, 2.0 / 3.0, 1.0)


class _Outline:
    """One scan's valid points in the odometry frame, with the links between neighbours."""

    def __init__(self, stamp: float, points: np.ndarray):
        self.stamp = stamp
        self.points = points
        self.tree = cKDTree(points) if len(points) else None
        gaps = np.hypot(*(np.roll(points, -1, axis=0) - points).T) if len(points) else np.zeros(0)
        self.linked_next = gaps <= LINK  # point i to point i + 1 (cyclic)

    def distance(self, query: np.ndarray) -> np.ndarray:
        """Each query point's distance to this outline (its nearest point and the links from it)."""
        if self.tree is None:
            return np.full(len(query), np.inf)
        nearest, index = self.tree.query(query)
        count = len(self.points)
        best = nearest
        for neighbour, linked in (((index + 1) % count, self.linked_next[index]),
                                  ((index - 1) % count, self.linked_next[(index - 1) % count])):
            a, b = self.points[index], self.points[neighbour]
            span = b - a
            length2 = np.einsum("ij,ij->i", span, span)
            with np.errstate(invalid="ignore", divide="ignore"):
                t = np.clip(np.einsum("ij,ij->i", query - a, span) / length2, 0.0, 1.0)
            t = np.where(length2 > 0.0, t, 0.0)
            foot = a + t[:, None] * span
            along = np.hypot(*(query - foot).T)
            best = np.where(linked, np.minimum(best, along), best)
        return best


class MovingPoints:
    """Per-beam extra margins from the moving/static classification of each new scan."""

    def __init__(self, params: ObstacleParams, beams: np.ndarray, sensor_pose=(0.0, 0.0, 0.0)):
        self.params = params
        self.beams = beams  # (count, 2): cos, sin in the base frame (sensor yaw included)
        self.sensor = (float(sensor_pose[0]), float(sensor_pose[1]))
        self.extra_moving = params.derived().moving_extra
        self.history: deque[_Outline] = deque()
        self.extra = np.full(len(beams), self.extra_moving)
        self.moving = np.ones(len(beams), dtype=bool)

    def _points(self, ranges, range_min, range_max, pose):
        r = np.where(ranges == -np.inf, range_min, ranges)
        valid = np.isfinite(r) & (r >= range_min) & (r <= range_max)
        x = self.sensor[0] + r * self.beams[:, 0]
        y = self.sensor[1] + r * self.beams[:, 1]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        world = np.column_stack([pose[0] + c * x - s * y, pose[1] + s * x + c * y])
        return valid, world

    def classify(self, ranges, range_min: float, range_max: float, stamp: float, pose) -> np.ndarray:
        """The extra margin of each beam of the scan stamped ``stamp`` taken at odometry ``pose = (x, y, yaw)``:
        ``moving_extra`` for a moving point, 0 for a static one. A scan older than the last one (a clock
        jump back) restarts the history: every point moving."""
        ranges = np.asarray(ranges, dtype=float)
        valid, world = self._points(ranges, range_min, range_max, pose)
        if self.history and stamp <= self.history[-1].stamp:
            self.history.clear()
        window = self.params.static_window
        moving = np.ones(len(ranges), dtype=bool)
        query = world[valid]
        references = [self._reference(stamp - lag * window) for lag in LAGS]
        if len(query) and all(reference is not None for reference in references):
            tolerance = self.params.static_tolerance
            static = np.ones(len(query), dtype=bool)
            for reference in references:
                static &= reference.distance(query) <= tolerance
            moved = ~static
            if moved.any() and self.params.moving_extent > 0.0:
                near, _ = cKDTree(query[moved]).query(query, distance_upper_bound=self.params.moving_extent)
                moved |= np.isfinite(near)
            moving[valid] = moved
        self.history.append(_Outline(stamp, query))
        # keep the newest scan at least the window old, and every one after it
        while len(self.history) > 1 and self.history[1].stamp <= stamp - window:
            self.history.popleft()
        self.moving = moving
        self.extra = np.where(moving, self.extra_moving, 0.0)
        return self.extra

    def _reference(self, latest: float):
        """The newest stored scan stamped at or before ``latest``."""
        found = None
        for outline in self.history:
            if outline.stamp <= latest + 1e-9:
                found = outline
            else:
                break
        return found
