"""A point cloud as the filter's scan (safefilter.obstacle.sources): the height band, the nearest
point per bearing, the binning's bound, and the filter's command from it."""

import math

import numpy as np
import pytest

from safefilter.obstacle.filter import ObstacleFilter
from safefilter.obstacle.params import LIMO_FOOTPRINT, ObstacleParams
from safefilter.obstacle.sources import binning_error, cloud_to_ranges, virtual_scan_geometry

BEAMS = 1440


def _wall(distance, heights=(0.1, 0.3), spacing=0.001, half_width=1.5):
    """A wall ``distance`` ahead of the sensor, as rows of points at ``heights`` (sensor frame)."""
    y = np.arange(-half_width, half_width, spacing)
    return np.concatenate([np.column_stack([np.full_like(y, distance), y, np.full_like(y, z)]) for z in heights])


def test_the_height_band_and_the_nearest_point_per_bearing():
    angle_min, increment, count, _, range_max = virtual_scan_geometry(BEAMS, 10.0)
    cloud = np.concatenate([_wall(1.0), _wall(0.6, heights=(0.8,)),  # above max_height: not an obstacle
                            _wall(0.5, heights=(-0.2,)),  # below the base plane + min_height: the floor
                            [[np.nan, 0.0, 0.2], [0.3, np.inf, 0.2]], _wall(12.0)])  # not finite; beyond range_max
    ranges = cloud_to_ranges(cloud, count, range_max, min_height=0.05, max_height=0.5, sensor_z=0.0)
    bearing = angle_min + increment * np.arange(count)
    ahead = np.abs(bearing) < math.atan(1.5 / 1.0) - 2 * increment
    # each beam ahead holds a wall point of its bin, at a bearing within half a bin of the beam's
    b = np.abs(bearing[ahead])
    assert np.all(ranges[ahead] >= 1.0 / np.cos(np.maximum(b - increment / 2, 0.0)) - 1e-12)
    assert np.all(ranges[ahead] <= 1.0 / np.cos(b + increment / 2) + 1e-12)
    assert np.all(np.isinf(ranges[np.abs(bearing) > math.pi / 2]))  # nothing behind
    # the same cloud raised by sensor_z = 0.3: the lower wall row (0.1 + 0.3) stays, the upper one (0.6) is dropped,
    # and the row at -0.2 (now 0.1) becomes an obstacle, 0.5 m ahead
    raised = cloud_to_ranges(cloud, count, range_max, min_height=0.05, max_height=0.5, sensor_z=0.3)
    assert abs(raised[count // 2] - 0.5) < 1e-5


def test_binning_moves_a_point_by_at_most_its_bound():
    rng = np.random.default_rng(4)
    angle_min, increment, count, _, range_max = virtual_scan_geometry(360, 10.0)
    for _ in range(200):
        point = np.append(rng.uniform(-3.0, 3.0, 2), 0.2)
        ranges = cloud_to_ranges(point[None, :], count, range_max, 0.05, 0.5)
        beam = int(np.flatnonzero(np.isfinite(ranges))[0])
        bearing = angle_min + increment * beam
        virtual = ranges[beam] * np.array([math.cos(bearing), math.sin(bearing)])
        distance = math.hypot(*point[:2])
        assert np.hypot(*(virtual - point[:2])) <= binning_error(count, distance) + 1e-12


def test_the_filter_slows_for_a_wall_the_cloud_sees_and_not_for_one_above_it():
    params = ObstacleParams(footprint=LIMO_FOOTPRINT, range_noise=0.02)
    angle_min, increment, count, range_min, range_max = virtual_scan_geometry(BEAMS, 10.0)

    def command(cloud):
        safety = ObstacleFilter(params)
        safety.set_scan_geometry(angle_min, increment, count, range_min, range_max)
        return safety.filter((0.5, 0.0), (0.5, 0.0), cloud_to_ranges(cloud, count, range_max, 0.05, 0.5)).u

    near = command(_wall(0.6))
    assert 0.0 <= near[0] < 0.4  # 0.44 m from the footprint's front: slowed
    assert command(_wall(0.6, heights=(0.7,))) == (0.5, 0.0)  # above max_height: passes
    assert command(_wall(3.0)) == (0.5, 0.0)  # beyond the rows' reach


def test_points_of_the_wrong_shape_are_named():
    for bad in (np.zeros((4, 2)), np.zeros(6)):
        with pytest.raises(ValueError, match="points must be"):
            cloud_to_ranges(bad, 360, 10.0, 0.05, 0.5)
