"""limo-sim's lidar model (BoxScan), without running ROS: the ranges of a box ahead, misses, noise."""

import math

import numpy as np

from safefilter.ros.limo_sim import BoxScan
from safefilter.ros.inputs import ScanWindow


def test_ranges_of_a_box_ahead_rear_face_sides_and_misses():
    length, width, n = 0.322, 0.22, 720
    scan = BoxScan(n, length, width, range_min=0.1, range_max=12.0, noise=0.0, seed=0)
    gap = 2.0
    r = scan.ranges(gap)
    angles = scan.angle_min + scan.angle_increment * np.arange(n)
    rear = gap - length / 2
    # straight ahead: the rear face
    assert r[n // 2] == rear
    hit = np.isfinite(r)
    # every hit lies on the box's boundary, and nothing else is hit
    x, y = r[hit] * np.cos(angles[hit]), r[hit] * np.sin(angles[hit])
    on_rear = np.isclose(x, rear) & (np.abs(y) <= width / 2 + 1e-12)
    on_side = np.isclose(np.abs(y), width / 2) & (x >= rear - 1e-12) & (x <= gap + length / 2 + 1e-12)
    assert np.all(on_rear | on_side)
    # a beam through the rear face's half-width is hit, a beam just outside the box's angle is not
    edge = math.atan2(width / 2, rear)
    assert np.all(hit[np.abs(angles) < edge - scan.angle_increment])
    assert not np.any(hit[np.abs(angles) > edge + scan.angle_increment])
    # the node's window reads the gap back with scan_offset = length/2
    assert ScanWindow(0.1).nearest(scan.angle_min, scan.angle_increment, 0.1, 12.0, r)[0] + length / 2 == gap
    # beyond range_max: no return at all
    assert not np.isfinite(scan.ranges(20.0)).any()


def test_range_noise_has_the_given_deviation_and_is_reproducible_by_seed():
    a = BoxScan(360, 0.322, 0.22, 0.1, 12.0, noise=0.01, seed=3)
    b = BoxScan(360, 0.322, 0.22, 0.1, 12.0, noise=0.01, seed=3)
    exact = BoxScan(360, 0.322, 0.22, 0.1, 12.0, noise=0.0, seed=0).ranges(3.0)[180]
    samples = np.array([a.ranges(3.0)[180] for _ in range(2000)])
    assert np.array_equal(samples[:5], [b.ranges(3.0)[180] for _ in range(5)])
    assert abs(samples.mean() - exact) < 0.001 and 0.009 < samples.std() < 0.011
