"""Moving or static points (docs/design.md, section 11, "Moving points"): the emulated lidar in worlds with and
without a moving disc; the moving margin where a disc drives at the robot."""

import dataclasses
import math

import numpy as np
import pytest

from safefilter.obstacle import ObstacleFilter
from safefilter.obstacle.emulator import Emulator, LimoModel
from safefilter.obstacle.filter import MOVERS
from safefilter.obstacle.study import filter_params
from safefilter.obstacle.world import World

MODEL = LimoModel()
ROOM = [[0, 0, 6, 0], [6, 0, 6, 4], [6, 4, 0, 4], [0, 4, 0, 0]]


def _drive(world, command, duration, seed=0, params=None, on_tick=None, results=None):
    """The filter in front of ``command(emulator)`` for ``duration`` s; ``on_tick(emulator, filter)`` after each
    tick, before the hold; each tick's ``FilterResult`` appended to ``results``."""
    params = params or filter_params(MODEL, world)
    emulator = Emulator(world, MODEL, params.outline(), np.random.default_rng(seed))
    f = ObstacleFilter(params, sensor_pose=(MODEL.sensor_x, 0.0, 0.0))
    scan = emulator.scan
    f.set_scan_geometry(scan.angle_min, scan.angle_increment, len(scan.ranges), scan.range_min, scan.range_max)
    while emulator.time < duration:
        scan = emulator.scan
        result = f.filter(command(emulator), emulator.measured_velocity(), scan.ranges, age=emulator.time - scan.stamp,
                          motion=emulator.motion_since_scan(), scan_stamp=scan.stamp, scan_pose=emulator.scan_pose)
        assert result.status != 2, result.reason
        if results is not None:
            results.append(result)
        if on_tick is not None:
            on_tick(emulator, f)
        emulator.step(result.u)
    return emulator, f


def _on_disc(emulator, disc, slack=0.03):
    """The beams of the last scan that hit ``disc`` (at the scan's time)."""
    scan = emulator.scan
    x, y, theta = emulator.pose if emulator.scan.stamp == emulator.time else (None, None, None)
    if x is None:
        return None
    origin = (x + MODEL.sensor_x * math.cos(theta), y + MODEL.sensor_x * math.sin(theta))
    angles = emulator.angles + theta
    px, py = origin[0] + scan.ranges * np.cos(angles), origin[1] + scan.ranges * np.sin(angles)
    centre = disc.position(scan.stamp)
    valid = np.isfinite(scan.ranges) & (scan.ranges >= scan.range_min)
    return valid & (np.hypot(px - centre[0], py - centre[1]) <= disc.radius + slack)


def test_a_static_room_is_static_while_the_robot_drives_and_turns():
    world = World.from_dict({"walls": ROOM, "boxes": [{"center": [2.5, 1.6], "size": [0.5, 0.4], "yaw": 0.4},
                                                      {"center": [2.2, 2.9], "size": [0.3, 0.6]}],
                             "start": [1.0, 2.0, 0.0]})
    shares = []

    def record(emulator, f):
        if emulator.scan.stamp == emulator.time and emulator.time > 1.2:
            ranges = emulator.scan.ranges
            # the points it classifies (beyond its reach no point can bind: those are left moving)
            near = np.isfinite(ranges) & (ranges >= MODEL.range_min) & (ranges + MODEL.sensor_x < f.moving_points.reach)
            if near.sum() >= 10:
                shares.append(np.mean(f.moving_points.moving[near]))

    params = dataclasses.replace(filter_params(MODEL, world), obstacle_speed=0.3)
    _drive(world, lambda e: (0.3, 0.6 * math.sin(e.time)), 6.0, params=params, on_tick=record)
    assert len(shares) >= 20
    assert np.median(shares) <= 0.02 and max(shares) <= 0.15, (len(shares), np.median(shares), max(shares))


@pytest.mark.parametrize("speed", [0.1, 0.3])
def test_every_beam_on_a_moving_disc_is_moving_through_its_reversals(speed):
    """The disc goes back and forth 0.6 to 0.85 m from the robot (reversing every 1.0 m / speed); after the first
    window every beam that hits it is moving, at every scan, reversals included."""
    world = World.from_dict({"walls": ROOM, "discs": [{"center": [2.4, 1.5], "radius": 0.15, "to": [2.4, 2.5],
                                                       "speed": speed}], "start": [1.8, 2.0, 0.0]})
    disc = world.discs[0]
    seen = []

    def record(emulator, f):
        hit = _on_disc(emulator, disc)
        if hit is not None and emulator.time > 1.2 and hit.any():
            # within the classifier's reach (beyond it every point is left moving: that would prove nothing)
            assert np.all(emulator.scan.ranges[hit] + MODEL.sensor_x < f.moving_points.reach)
            seen.append(bool(np.all(f.moving_points.moving[hit])))

    _drive(world, lambda e: (0.0, 0.0), 1.0 / speed * 2.2, on_tick=record)
    assert len(seen) >= 20 and all(seen), seen.count(False)


def _footprint_gap(pose, centre, radius):
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = centre[0] - x, centre[1] - y
    px, py = abs(c * dx + s * dy) - 0.161, abs(-s * dx + c * dy) - 0.11
    return math.hypot(max(px, 0.0), max(py, 0.0)) + min(max(px, py), 0.0) - radius


def test_pushing_at_a_disc_that_comes_at_the_robot_keeps_the_margin():
    """A disc drives at the robot (0.3 m/s, head-on) while the command pushes at it at full speed. Head-on with
    omega = 0 the rows need neither the rotation nor the sector part of delta (section 11), so the footprint keeps
    at least `margin` plus those two from the disc; a filter that drops the moving margin of the disc's points
    meets it nearer than that."""
    world = World.from_dict({"walls": ROOM, "discs": [{"center": [4.0, 2.0], "radius": 0.15, "to": [2.2, 2.0],
                                                       "speed": 0.3}], "start": [1.0, 2.0, 0.0]})
    params = filter_params(MODEL, world)
    parts = params.derived().parts
    disc = world.discs[0]
    gaps = []
    _drive(world, lambda e: (params.v_max, 0.0), 7.0, params=params,
           on_tick=lambda e, f: gaps.append(_footprint_gap(e.pose, disc.position(e.time), disc.radius)))
    assert min(gaps) >= params.margin + parts["rotation"] + parts["sectors"], min(gaps)
    assert min(gaps) <= 0.3  # it did drive up to the disc


def test_a_sector_keeps_the_point_with_the_least_distance_less_its_extra_margin():
    """Two points in one sector: a static one 0.30 m from the look-ahead point and a moving one at 0.31 m with an
    extra 0.08 m. The row is the moving point's (0.31 - 0.08 < 0.30), with its extra in the right side; without the
    extra, the static one's."""
    params = filter_params(MODEL, World.from_dict({"walls": ROOM}))
    from tests.obstacle.scans import geometry, row_margin, scan_of_points

    f = geometry(ObstacleFilter(params))
    points = [(params.look_ahead + 0.30, 0.0), (params.look_ahead + 0.31 * math.cos(0.05), 0.31 * math.sin(0.05))]
    ranges = scan_of_points(points)
    beams = np.flatnonzero(np.isfinite(ranges))
    assert len(beams) == 2
    moving_beam = beams[np.argmax(ranges[beams])]
    f.filter((0.0, 0.0), (0.0, 0.0), ranges)
    (plain,) = f.active_rows()
    f.extra[moving_beam] = 0.08
    f.filter((0.0, 0.0), (0.0, 0.0), ranges)
    (row,) = f.active_rows()
    derived = params.derived()
    margin = row_margin(params, 1.0, 0.0)  # both points lie in the sector straight ahead
    assert row_margin(params, math.cos(0.05), math.sin(0.05)) == margin
    # the scan's beams quantise the bearings: distances to a few mm
    assert row[2] == pytest.approx(0.31 - derived.rho - margin - 0.08, abs=3e-3)
    assert plain[2] == pytest.approx(0.30 - derived.rho - margin, abs=3e-3)


def test_no_command_keeps_every_margin_then_the_static_points_margins_are_kept():
    """A moving point ahead whose extra margin asks the robot to back off, and a static wall point
    just behind it: no command keeps both margins. The least-violating command would back into the
    wall's margin to buy the moving point's; the tick instead only forbids closing in on the moving
    point, and keeps the wall's row (RELAXED: the moving
    margin is given up)."""
    params = filter_params(MODEL, World.from_dict({"walls": ROOM}))
    from safefilter.obstacle import layout
    from tests.obstacle.scans import geometry, scan_of_points

    derived = params.derived()
    behind = -(params.rear_look_ahead + derived.rho_rear + derived.delta + 0.01)  # 1 cm beyond the wall's margin
    ahead = params.look_ahead + derived.rho + derived.delta + 0.02
    ranges = scan_of_points([(ahead, 0.0), (behind, 0.0)])
    beams = np.flatnonzero(np.isfinite(ranges))
    moving_beam = beams[np.argmin(np.abs(ranges[beams] - ahead))]

    f = geometry(ObstacleFilter(params))
    plain = f.filter((0.0, 0.0), (0.0, 0.0), ranges)
    static_rows = f.active_rows()
    assert plain.status == 0
    f.extra[moving_beam] = 0.3  # the point ahead moves: it wants 0.28 m more than there is
    result = f.filter((0.0, 0.0), (0.0, 0.0), ranges)
    assert result.status == 1 and f.work.info[layout.INFO_MOVERS] == 1
    assert result.reason == MOVERS[1]  # what /diagnostics says
    for g_v, g_omega, h in static_rows:
        assert g_v * result.u[0] + g_omega * result.u[1] <= h + 1e-9, (result.u, (g_v, g_omega, h))
    assert result.u[0] <= 1e-9  # and it does not drive at the moving point


def test_when_not_even_the_static_margins_can_be_kept_the_least_violation_is_sent():
    """A static point inside its margin straight ahead, no reversing, and a moving point beside the robot
    short of its margin: the relief finds no command even with the moving rows at 0, and the tick sends
    the least violation of those rows (the stop), not a command that ignores them."""
    from safefilter.obstacle import layout
    from tests.obstacle.scans import geometry, scan_of_points

    params = dataclasses.replace(filter_params(MODEL, World.from_dict({"walls": ROOM})), v_min=0.0)
    derived = params.derived()
    ahead = (params.look_ahead + derived.rho + 0.5 * derived.delta, 0.0)
    beside = (params.look_ahead, derived.rho + derived.delta + 0.05)
    ranges = scan_of_points([ahead, beside])
    beams = np.flatnonzero(np.isfinite(ranges))
    assert len(beams) == 2
    f = geometry(ObstacleFilter(params))
    f.extra[beams[np.argmin(np.abs(ranges[beams] - math.hypot(*beside)))]] = 0.3
    result = f.filter((0.3, 0.0), (0.0, 0.0), ranges)
    assert result.status == 1 and f.work.info[layout.INFO_MOVERS] == 1
    assert result.u[0] == 0.0
