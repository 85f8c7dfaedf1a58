"""Sources other than a LaserScan, as the scan the filter reads (docs/obstacle.md, "Point clouds").

A point cloud (a 3-D lidar, a depth camera) becomes a virtual 360-degree scan in the cloud's frame,
as ``pointcloud_to_laserscan`` does: the points whose height in the base frame lies in
``[min_height, max_height]`` are binned by their bearing, and each beam's range is the nearest
point's horizontal distance (none: ``+inf``, no return). A point moves to its beam's bearing by at
most the chord ``2 r sin(pi / beams)``; ``range_noise`` must cover that at the rows' reach.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["binning_error", "cloud_to_ranges", "virtual_scan_geometry"]


def virtual_scan_geometry(beams: int, range_max: float) -> tuple[float, float, int, float, float]:
    """``(angle_min, angle_increment, count, range_min, range_max)`` of the virtual scan: ``beams``
    bins over ``[-pi, pi)``, each beam at its bin's centre."""
    increment = 2.0 * math.pi / beams
    return (-math.pi + increment / 2.0, increment, int(beams), 0.0, float(range_max))


def binning_error(beams: int, distance: float) -> float:
    """How far binning can move a point at ``distance`` (m): the chord of half a bin."""
    return 2.0 * distance * math.sin(math.pi / (2.0 * beams))


def cloud_to_ranges(points: np.ndarray, beams: int, range_max: float, min_height: float, max_height: float,
                    sensor_z: float = 0.0) -> np.ndarray:
    """The virtual scan's ranges (``beams``,) from ``points`` (k, 3): x, y, z in the sensor frame, the
    sensor level and ``sensor_z`` above the base. Non-finite points, points outside the height band
    and points beyond ``range_max`` are dropped."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (k, 3): x, y, z, got shape {points.shape}")
    x, y, z = points[:, 0], points[:, 1], points[:, 2] + sensor_z
    distance = np.hypot(x, y)
    keep = np.isfinite(distance) & np.isfinite(z) & (z >= min_height) & (z <= max_height) & (distance <= range_max)
    ranges = np.full(int(beams), np.inf)
    if np.any(keep):
        increment = 2.0 * math.pi / beams
        index = np.floor((np.arctan2(y[keep], x[keep]) + math.pi) / increment).astype(np.int64) % beams
        np.minimum.at(ranges, index, distance[keep])
    return ranges
