"""Moving or static: each scan point classified against earlier scans (docs/design.md, section 11, "Moving points").

A point is static when it lies within ``static_tolerance`` of the outline of each of three
earlier scans, taken ``static_window / 3``, ``2/3`` and ``1x`` before it (outline: the scan's points
joined where neighbours are closer than ``LINK``), all in the odometry frame, and it is not within
``static_tolerance + obstacle_speed * age`` of a point found moving in a scan of that age within the
window (a reversing obstacle). Any other point is moving, and so is every point within
``moving_extent`` of a moving one (the rest of a moving obstacle whose sides slide along
themselves). Until three such scans exist every point is moving.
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
#: The movers' velocity: the fewest points seen entering free space for a scan's centroid to count, the fewest such
#: scans, and the least fraction of ``static_window`` they must span.
CENTROID_POINTS = 3
CENTROID_SCANS = 3
CENTROID_SPAN = 0.5


class _Outline:
    """One scan's valid points in the odometry frame, with the links between neighbours."""

    def __init__(self, stamp: float, points: np.ndarray, origin=(0.0, 0.0), heading: float = 0.0, free=None):
        self.stamp = stamp
        self.points = points
        self.moving = np.zeros((0, 2))  # its points seen to enter free space
        self.origin, self.heading = origin, heading  # the sensor's position and beam 0's direction, odometry frame
        self.free = free  # per beam: how far the beam saw free space (0: unknown)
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

    def __init__(self, params: ObstacleParams, beams: np.ndarray, sensor_pose=(0.0, 0.0, 0.0), angle_min=0.0,
                 angle_increment=0.0):
        self.params = params
        self.beams = beams  # (count, 2): cos, sin in the base frame (sensor yaw included)
        self.sensor = (float(sensor_pose[0]), float(sensor_pose[1]))
        self.first_beam = float(angle_min) + float(sensor_pose[2])  # beam 0's direction in the base frame
        self.increment = float(angle_increment)
        derived = params.derived()
        self.extra_moving = derived.moving_extra
        # beyond this from the base no point can bind or reach the robot within the escape's horizon (the moving
        # cutoff), nor make one that can moving (the extent): those points are not classified (taken as moving: it
        # changes no row)
        self.reach = derived.moving_cutoff + max(params.look_ahead, params.rear_look_ahead) + params.moving_extent
        self.history: deque[_Outline] = deque()
        self.extra = np.full(len(beams), self.extra_moving)
        self.moving = np.ones(len(beams), dtype=bool)
        self.velocity = (math.nan, math.nan)  # the movers' velocity, odometry frame (m/s): mover_velocity()
        self.velocity_error = math.inf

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
        stored = world[valid]  # every point, for later scans' references
        valid &= np.hypot(world[:, 0] - pose[0], world[:, 1] - pose[1]) <= self.reach
        query = world[valid]
        references = [self._reference(stamp - lag * window) for lag in LAGS]
        if len(query) and all(reference is not None for reference in references):
            tolerance = self.params.static_tolerance
            static = np.ones(len(query), dtype=bool)
            for reference in references:
                static &= reference.distance(query) <= tolerance
            moved = ~static
            # a point where an earlier scan saw free space entered it: an obstacle moved there. Other unmatched
            # points may be surface newly in view (behind an edge, at grazing incidence): moving, not spread
            entered = moved & np.logical_or.reduce([self._in_free_space(r, query) for r in references])
            primary = query[entered]  # remembered: points seen to move (not those the memory or the extent add)
            # memory: near where a point was moving within the window (as far as it can have gone since), moving;
            # a reversing obstacle comes back to where it was and is not told from static by the references alone
            past = [(o.moving, tolerance + self.params.obstacle_speed * (stamp - o.stamp)) for o in self.history
                    if len(o.moving) and stamp - o.stamp <= window]
            if past:
                centres = np.concatenate([points for points, _ in past])
                radii = np.concatenate([np.full(len(points), radius) for points, radius in past])
                for found in cKDTree(query).query_ball_point(centres, radii):
                    moved[found] = True
                    entered[found] = True
            if entered.any() and self.params.moving_extent > 0.0:
                near, _ = cKDTree(query[entered]).query(query, distance_upper_bound=self.params.moving_extent)
                moved |= np.isfinite(near)
            moving[valid] = moved
        c, s = math.cos(pose[2]), math.sin(pose[2])
        origin = (pose[0] + c * self.sensor[0] - s * self.sensor[1], pose[1] + s * self.sensor[0] + c * self.sensor[1])
        free = np.where(np.isnan(ranges) | (ranges < range_min), 0.0, np.minimum(ranges, range_max))
        outline = _Outline(stamp, stored, origin, pose[2] + self.first_beam, free)
        if len(query) and all(reference is not None for reference in references):
            outline.moving = primary
        self.history.append(outline)
        # keep the newest scan at least the window old, and every one after it
        while len(self.history) > 1 and self.history[1].stamp <= stamp - window:
            self.history.popleft()
        self.moving = moving
        self.extra = np.where(moving, self.extra_moving, 0.0)
        self.velocity, self.velocity_error = self.mover_velocity(stamp)
        return self.extra

    def mover_velocity(self, stamp: float):
        """The velocity of what moves, in the odometry frame, and a bound on its error (m/s): the least-squares
        slope of the centroids of each scan's points seen entering free space, over the scans of the last
        ``static_window`` (the newest one among them), clipped to ``obstacle_speed``. The error bound is
        ``2 (static_tolerance + rms) / span``: two centroids that far off at the ends of the span. Not known
        (NaN, inf) with fewer than ``CENTROID_SCANS`` such scans over ``CENTROID_SPAN`` of the window, or when
        a scan's points spread beyond ``moving_extent`` from their centroid (more than one obstacle)."""
        unknown = (math.nan, math.nan), math.inf
        window = self.params.static_window
        times, centres = [], []
        for outline in self.history:
            if stamp - outline.stamp > window or len(outline.moving) < CENTROID_POINTS:
                continue
            centre = outline.moving.mean(axis=0)
            if np.max(np.hypot(*(outline.moving - centre).T)) > self.params.moving_extent:
                return unknown
            times.append(outline.stamp)
            centres.append(centre)
        if len(times) < CENTROID_SCANS or times[-1] != stamp or times[-1] - times[0] < CENTROID_SPAN * window:
            return unknown
        t = np.asarray(times) - np.mean(times)
        centres = np.asarray(centres)
        mean = centres.mean(axis=0)
        velocity = t @ (centres - mean) / (t @ t)
        residual = centres - mean - np.outer(t, velocity)
        rms = math.sqrt(np.mean(np.einsum("ij,ij->i", residual, residual)))
        speed = math.hypot(velocity[0], velocity[1])
        if speed > self.params.obstacle_speed:
            velocity = velocity * (self.params.obstacle_speed / speed)
        error = 2.0 * (self.params.static_tolerance + rms) / (times[-1] - times[0])
        return (float(velocity[0]), float(velocity[1])), error

    def _in_free_space(self, reference: _Outline, query: np.ndarray) -> np.ndarray:
        """Whether ``reference``'s beams toward each point (that beam and its two neighbours) saw free space
        ``static_tolerance`` beyond it."""
        count = len(reference.free)
        if self.increment == 0.0 or count == 0:
            return np.zeros(len(query), dtype=bool)
        dx, dy = query[:, 0] - reference.origin[0], query[:, 1] - reference.origin[1]
        # the beam index of each point's direction, from beam 0 in the beams' sense, in [0, 2 pi / |increment|)
        bearing = np.mod((np.arctan2(dy, dx) - reference.heading) * np.sign(self.increment), 2.0 * math.pi)
        index = np.rint(bearing / abs(self.increment)).astype(np.int64)
        if abs(self.increment) * count >= 2.0 * math.pi - 1e-6:  # all around: neighbours wrap
            covered = np.ones(len(query), dtype=bool)
            index %= count
        else:
            covered = (index >= 1) & (index <= count - 2)
            index = np.clip(index, 1, count - 2) if count >= 3 else np.zeros_like(index)
        seen = np.minimum(np.minimum(reference.free[(index - 1) % count], reference.free[index % count]),
                          reference.free[(index + 1) % count])
        return covered & (seen > np.hypot(dx, dy) + self.params.static_tolerance)

    def _reference(self, latest: float):
        """The newest stored scan stamped at or before ``latest``."""
        found = None
        for outline in self.history:
            if outline.stamp <= latest + 1e-9:
                found = outline
            else:
                break
        return found
