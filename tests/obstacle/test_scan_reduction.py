"""The scan reduction: at most `sectors` rows that imply the row of every point (docs/design.md, section 11)."""

import math

import numpy as np
import pytest

from safefilter.obstacle import ObstacleFilter, ObstacleParams
from tests.obstacle.scans import ANGLE_MIN, BEAMS, INCREMENT, beam_points, geometry, row_margin, scan_of_points, wall_scan

PARAMS = ObstacleParams(radius=0.15, margin=0.03, sectors=32, v_min=-0.3, v_max=0.6, omega_max=1.5)


def point_rows(params, points, velocity):
    """Every point's own row (the docs' formula, with delta less its sector part)."""
    derived = params.derived()
    l = params.look_ahead
    d = points - [l, 0.0]
    r = np.hypot(d[:, 0], d[:, 1])
    keep = r <= derived.cutoff
    d, r = d[keep], r[keep]
    n = d / r[:, None]
    G = derived.c * np.column_stack([n[:, 0], l * n[:, 1]])
    approach = np.maximum(n[:, 0] * velocity[0] + l * n[:, 1] * velocity[1], 0.0)
    h = r - derived.rho - (derived.delta - derived.parts["sectors"]) - params.tau_max * approach
    return G, h


def _box_commands(seed, count):
    """``count`` commands drawn uniformly in the box."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(PARAMS.v_min, PARAMS.v_max, count),
                            rng.uniform(-PARAMS.omega_max, PARAMS.omega_max, count)])


def _worst_implied(rows, G_all, h_all, u):
    """The largest violation of the points' own rows ``G_all u <= h_all`` over the commands ``u`` the
    reduced rows (``(g_x, g_y, h)`` each) admit; at least 100 of them must be admitted."""
    kept = np.all(u @ rows[:, :2].T <= rows[:, 2] + 1e-12, axis=1)
    assert kept.sum() > 100
    return np.max(u[kept] @ G_all.T - h_all)


@pytest.mark.parametrize("distance,yaw", [(0.55, 0.0), (0.6, 0.7), (0.5, -1.2), (0.5, 2.5)])
def test_the_reduced_rows_imply_every_points_row(distance, yaw):
    f = geometry(ObstacleFilter(PARAMS))
    velocity = (0.2, 0.5)
    ranges = np.minimum(wall_scan(distance, yaw), wall_scan(distance + 0.05, yaw + 1.3))
    f.filter((0.0, 0.0), velocity, ranges)
    rows = np.array(f.active_rows())
    assert 0 < len(rows) <= PARAMS.sectors
    G_all, h_all = point_rows(PARAMS, beam_points(ranges), velocity)
    assert len(h_all) > len(rows)  # the reduction dropped points
    assert _worst_implied(rows, G_all, h_all, _box_commands(3, 20000)) <= 1e-12


def test_at_most_sectors_rows_and_the_nearest_point_per_direction():
    f = geometry(ObstacleFilter(PARAMS))
    angles = np.linspace(-math.pi, math.pi, 400, endpoint=False)
    points = np.column_stack([0.45 * np.cos(angles), 0.45 * np.sin(angles)]) + [PARAMS.look_ahead, 0.0]
    result = f.filter((0.0, 0.0), (0.0, 0.0), scan_of_points(points))
    assert result.rows == PARAMS.sectors
    # a single nearer point inside a sector (not its first beam) becomes the row of that sector
    bearing = 0.06
    near = np.vstack([points, [[PARAMS.look_ahead + 0.42 * math.cos(bearing), 0.42 * math.sin(bearing)]]])
    f.filter((0.0, 0.0), (0.0, 0.0), scan_of_points(near))
    h = np.array(f.active_rows())[:, 2]
    derived = PARAMS.derived()
    # the scan's beams quantise the bearing: the point's distance from the look-ahead point to the beam spacing
    margin = row_margin(PARAMS, math.cos(bearing), math.sin(bearing))
    assert margin < derived.delta  # a sector near the axis: less than the widest sector's part
    assert abs(h.min() - (0.42 - derived.rho - margin)) < 0.42 * INCREMENT


def test_motion_moves_the_scan_to_now():
    """A scan taken before the robot moved by (dx, dy, dyaw), corrected by that motion, gives the rows of a scan taken after."""
    f = geometry(ObstacleFilter(PARAMS))
    wall = np.column_stack([np.full(200, 0.6), np.linspace(-1.0, 1.0, 200)])
    dx, dy, dyaw = 0.1, 0.02, 0.1
    c, s = math.cos(dyaw), math.sin(dyaw)
    moved = np.column_stack([c * (wall[:, 0] - dx) + s * (wall[:, 1] - dy), -s * (wall[:, 0] - dx) + c * (wall[:, 1] - dy)])
    before = f.filter((0.5, 0.0), (0.0, 0.0), scan_of_points(wall), motion=(dx, dy, dyaw))
    after = f.filter((0.5, 0.0), (0.0, 0.0), scan_of_points(moved))
    # the beams quantise the bearings differently before and after: the commands agree to the beam spacing
    assert before.status == after.status == 0
    assert abs(before.u[0] - after.u[0]) < 0.02
    still = f.filter((0.5, 0.0), (0.0, 0.0), scan_of_points(wall))
    assert still.u[0] > before.u[0] + 0.05  # without the motion the wall would be 0.1 m farther


def test_beams_by_rep117():
    f = geometry(ObstacleFilter(PARAMS))
    ranges = np.full(BEAMS, np.inf)
    ranges[:10] = np.nan
    ranges[10:20] = 0.0  # below range_min: invalid
    result = f.filter((0.3, 0.0), (0.0, 0.0), ranges)
    assert result.invalid_beams == 20 and result.rows == 0 and result.u == (0.3, 0.0)
    ranges[BEAMS // 2] = -np.inf  # nearer than range_min, straight ahead: an obstacle inside the footprint
    blocked = f.filter((0.3, 0.0), (0.0, 0.0), ranges)
    assert blocked.rows == 1 and blocked.status == 1  # RELAXED: a point inside the margin



@pytest.mark.parametrize("sectors", [6, 16, 32, 64])
def test_each_sector_s_directions_lie_within_its_chord(sectors):
    """The per-sector relief rests on sector_chords: every two directions the reduction puts in one
    sector differ by at most that sector's chord (and its widest pair comes near it)."""
    from safefilter.obstacle.params import sector_chords
    from safefilter.obstacle.reduction import _sector

    chords = sector_chords(sectors)
    angles = np.linspace(-math.pi, math.pi, 12000, endpoint=False) + 1e-7
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    index = np.array([_sector(x, y, sectors) for x, y in directions])
    assert set(index) == set(range(sectors))
    for k in range(sectors):
        inside = directions[index == k]
        widest = math.sqrt(max(0.0, 2.0 - 2.0 * float(np.min(inside @ inside.T))))
        assert widest <= chords[k] + 1e-9, (k, widest, chords[k])
        assert widest >= chords[k] - 2e-3, (k, widest, chords[k])
    assert chords.max() <= 8.0 / sectors  # never more than the uniform bound it replaces


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_two_points_at_a_narrow_sector_s_edges_are_both_kept_clear(side):
    """The sharp case of the per-sector relief: a sector beside the look-ahead point (from 90 degrees toward
    the front, or from -90 degrees), a point at its edge on the axis and a second one as far, at its other
    edge, the robot driving at v_max. Driving forward closes on the second point faster than on the first by
    the sector's chord times the speed, during the hold and the stop. The row of the nearer point must imply
    the other's for every command in the box: the sector's relief must not exceed what its chord saves
    (planted 20% more, this fails; the beams and the box keep the rest of the bound from being reached)."""
    from safefilter.obstacle.params import sector_chords

    l = PARAMS.look_ahead
    derived = PARAMS.derived()
    quarter = PARAMS.sectors // 4
    k = quarter - 1 if side > 0 else 3 * quarter  # the sector ending at 90 degrees, or starting at 270
    width = 2.0 * math.asin(sector_chords(PARAMS.sectors)[k] / 2.0)
    axis = side * math.pi / 2
    # on beams (the sensor at the look-ahead point, so a beam's angle is the direction from it), just inside
    beam = round((axis - ANGLE_MIN) / INCREMENT) - (side > 0)  # +90 degrees itself opens the next sector
    inner = beam - side * math.floor(width / INCREMENT - 1.0 - 1e-6)
    a, b = ANGLE_MIN + INCREMENT * beam, ANGLE_MIN + INCREMENT * inner
    # the nearer point's row just binds (the worst command is then inside the box)
    distance = derived.rho + row_margin(PARAMS, math.cos(a), math.sin(a)) + 1e-3
    points = np.array([[distance * math.cos(a), distance * math.sin(a)],
                       [(distance + 1e-4) * math.cos(b), (distance + 1e-4) * math.sin(b)]])
    f = geometry(ObstacleFilter(PARAMS, sensor_pose=(l, 0.0, 0.0)))
    velocity = (PARAMS.v_max, 0.0)
    f.filter((0.0, 0.0), velocity, scan_of_points(points))
    rows = np.array(f.active_rows())
    assert len(rows) == 1  # one sector: one row
    G_all, h_all = point_rows(PARAMS, points + [l, 0.0], velocity)
    assert len(h_all) == 2
    u = np.vstack([_box_commands(5, 40000),
                   [[PARAMS.v_max, w] for w in np.linspace(-PARAMS.omega_max, PARAMS.omega_max, 301)]])
    assert _worst_implied(rows, G_all, h_all, u) <= 1e-12


@pytest.mark.parametrize("rear_look_ahead", [0.0, 0.08])
@pytest.mark.parametrize("escape_horizon", [0.0, 1.0])
def test_a_moving_point_is_kept_as_far_as_the_escape_looks(escape_horizon, rear_look_ahead):
    """A static point beyond the cutoff cannot bind and gets no row; a moving one there gets one as far
    as it could reach the robot within the escape's horizon (``moving_cutoff``), for the escape to see it."""
    from dataclasses import replace

    from safefilter.obstacle import layout
    from safefilter.obstacle.reduction import reduce_scan
    from tests.obstacle.scans import RANGE_MAX, RANGE_MIN

    params = replace(PARAMS, obstacle_speed=0.2, static_window=1.0, escape_horizon=escape_horizon,
                     rear_look_ahead=rear_look_ahead)
    derived = params.derived()
    if escape_horizon > 0.0:
        assert derived.moving_cutoff > derived.cutoff + 0.3
    else:
        assert derived.moving_cutoff == derived.cutoff
    r = derived.cutoff + 0.1 + rear_look_ahead  # from either point: straight ahead (static) and to the left (moving)
    ranges = scan_of_points([(params.look_ahead + r, 0.0), (params.look_ahead, r)])
    extra = np.zeros(BEAMS)
    extra[np.flatnonzero(np.isfinite(ranges))[1]] = derived.moving_extra  # the second return (by bearing): the left one
    config = layout.pack_config(params)
    work = layout.Work()
    beams = layout.beam_table(ANGLE_MIN, INCREMENT, BEAMS)
    reduce_scan(ranges, beams, RANGE_MIN, RANGE_MAX, np.zeros(3), config, work.best, work.info, extra)
    kept = work.best[:params.sectors][np.isfinite(work.best[:params.sectors, 0])]
    if escape_horizon == 0.0:
        assert len(kept) == 0
    else:  # the moving one only (in a sector of each disc with two)
        assert len(kept) == (2 if rear_look_ahead else 1)
        assert np.all(kept[:, 3] == derived.moving_extra) and kept[:, 2] == pytest.approx(r, abs=0.01)
