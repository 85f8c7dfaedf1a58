"""Synthetic scans for the obstacle tests: points placed in the base frame, seen by a sensor at the origin."""

import numpy as np

BEAMS = 720
ANGLE_MIN = -np.pi
INCREMENT = 2.0 * np.pi / BEAMS
RANGE_MIN, RANGE_MAX = 0.05, 8.0


def angles():
    return ANGLE_MIN + INCREMENT * np.arange(BEAMS)


def scan_of_points(points) -> np.ndarray:
    """Ranges with one return per point (the beam nearest its bearing), ``inf`` elsewhere."""
    ranges = np.full(BEAMS, np.inf)
    for x, y in np.atleast_2d(points):
        beam = int(round((np.arctan2(y, x) - ANGLE_MIN) / INCREMENT)) % BEAMS
        ranges[beam] = min(ranges[beam], float(np.hypot(x, y)))
    return ranges


def beam_points(ranges) -> np.ndarray:
    """The points of the finite returns, in the base frame (sensor at the origin)."""
    a = angles()
    keep = np.isfinite(ranges) & (ranges >= RANGE_MIN)
    return np.column_stack([ranges[keep] * np.cos(a[keep]), ranges[keep] * np.sin(a[keep])])


def wall_scan(distance: float, yaw: float = 0.0) -> np.ndarray:
    """A straight wall at ``distance`` ahead, its normal turned by ``yaw``."""
    a = angles() - yaw
    with np.errstate(divide="ignore"):
        ranges = np.where(np.cos(a) > 1e-6, distance / np.cos(a), np.inf)
    return np.where(ranges <= RANGE_MAX, ranges, np.inf)


def geometry(f):
    f.set_scan_geometry(ANGLE_MIN, INCREMENT, BEAMS, RANGE_MIN, RANGE_MAX)
    return f


def row_margin(params, dx: float, dy: float) -> float:
    """The margin the row of a point in direction ``(dx, dy)`` from the (front) look-ahead point keeps:
    ``delta`` less its sector's relief (the sector from the reduction's own pseudo-angle)."""
    from safefilter.obstacle.reduction import _sector

    derived = params.derived()
    per_disc = params.sectors // 2 if params.rear_look_ahead > 0.0 else params.sectors
    return derived.delta - derived.sector_relief[_sector(dx, dy, per_disc)]


def distance_to_segments(points, segments) -> np.ndarray:
    """Each point's (k, 2) distance to the nearest of ``segments`` (s, 4: x1, y1, x2, y2)."""
    x, y = np.asarray(points, dtype=float).T
    distance = np.full(len(x), np.inf)
    for x1, y1, x2, y2 in segments:
        d = np.array([x2 - x1, y2 - y1])
        s = np.clip(((x - x1) * d[0] + (y - y1) * d[1]) / (d @ d), 0.0, 1.0)
        distance = np.minimum(distance, np.hypot(x - x1 - s * d[0], y - y1 - s * d[1]))
    return distance
