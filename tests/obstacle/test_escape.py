"""Getting out of a moving obstacle's way (docs/design.md, section 11, "Escape"): a robot standing in a
disc's track, its nominal the stop, drives out of it, first with every margin kept; a wall where the escape
would go keeps its margin; a disc that cannot reach the robot changes no command."""

import dataclasses
import math

import numpy as np
import pytest

from safefilter.obstacle import layout
from safefilter.obstacle.emulator import LimoModel
from safefilter.obstacle.filter import MOVERS
from safefilter.obstacle.escape import ESCAPE_STEPS, predicted_clearance
from safefilter.obstacle.study import filter_params
from safefilter.obstacle.world import World
from tests.obstacle.test_moving import _drive

MODEL = LimoModel()
ROOM = [[0, 0, 6, 0], [6, 0, 6, 4], [6, 4, 0, 4], [0, 4, 0, 0]]
# a disc of 0.15 m coming at 0.2 m/s from the robot's left, through where it stands
DISC = {"center": [3.0, 3.3], "radius": 0.15, "to": [3.0, 0.7], "speed": 0.2}


def _world(walls=()):
    return World.from_dict({"walls": ROOM + list(walls), "discs": [DISC], "start": [3.0, 2.0, 0.0]})


PARAMS = filter_params(MODEL, _world())


def _run(world, escape_horizon=None, duration=9.0, on_tick=None, nominal=(0.0, 0.0), results=None):
    """The run with ``nominal`` (the stop), and the set of ``info[INFO_MOVERS]`` its ticks gave."""
    params = filter_params(MODEL, world)
    if escape_horizon is not None:
        params = dataclasses.replace(params, escape_horizon=escape_horizon)
    assert params.obstacle_speed == pytest.approx(0.2) and params.detects_moving
    flags = set()

    def each_tick(emulator, f):
        flags.add(int(f.work.info[layout.INFO_MOVERS]))
        if on_tick is not None:
            on_tick(emulator, f)

    emulator, _ = _drive(world, lambda emulator: nominal, duration, params=params, on_tick=each_tick, results=results)
    return emulator, flags


def test_a_robot_that_stands_in_a_discs_track_gets_out_of_it():
    ticks = []  # per tick: the flag, the least of h - G u over the rows

    def record(_emulator, f):
        rows = int(f.work.info[layout.INFO_ROWS])
        residual = f.work.h[:rows] - f.work.G[:rows] @ f.work.u
        ticks.append((int(f.work.info[layout.INFO_MOVERS]), float(residual.min(initial=np.inf))))

    results = []
    escaped, flags = _run(_world(), on_tick=record, results=results)
    assert 3 in flags  # the escape chose the command while every margin held
    first = [flag for flag, _ in ticks if flag]
    assert first[0] == 3  # before any of the disc's rows fell short
    assert min(residual for flag, residual in ticks if flag == 3) >= -1e-9  # on those ticks every row holds
    told = {result.reason for (flag, _), result in zip(ticks, results) if flag == 3}
    assert told == {MOVERS[3]} and {result.status for (flag, _), result in zip(ticks, results) if flag == 3} == {0}
    assert not escaped.collided
    x, y, _ = escaped.pose
    assert abs(x - 3.0) > 0.3  # off the disc's track, along its heading
    # the passive filter (no escape) stands still and is hit: the case is one the escape decides
    passive, passive_flags = _run(_world(), escape_horizon=0.0)
    assert passive.collided and not passive.collided_static
    assert 1 in passive_flags and 2 not in passive_flags and 3 not in passive_flags


def test_a_disc_that_cannot_reach_the_robot_changes_no_command():
    """A disc crossing the room 1.1 m ahead of a robot that creeps towards it: its points are moving and
    have rows, but within the horizon none can reach the robot, so no command changes."""
    world = World.from_dict({"walls": ROOM, "discs": [{"center": [3.25, 2.6], "radius": 0.15, "to": [3.25, 0.7],
                                                       "speed": 0.2}], "start": [2.0, 2.0, 0.0]})
    commands, seen = {}, {}
    for horizon in (0.0, 1.0):
        sent, moving = [], []
        commands[horizon], seen[horizon] = sent, moving

        def record(_emulator, f):
            sent.append(tuple(f.work.u))
            sectors = int(f.config[layout.CONFIG_SECTORS])
            moving.append(bool(np.any(np.isfinite(f.work.best[:sectors, 0]) & (f.work.best[:sectors, 3] > 0.0))))

        _, flags = _run(world, escape_horizon=horizon, duration=2.5, nominal=(0.15, 0.05), on_tick=record)
        assert flags == {0}
    assert sum(seen[1.0]) > 20  # ticks with a moving point's row: the escape looked at them
    assert commands[1.0] == commands[0.0]


def test_the_escape_keeps_the_static_points_margins():
    """A wall just ahead of the robot's front: forward is the faster way out of the track, and the wall's
    row limits it; the robot gets out of the track and keeps the wall's margin (the true footprint, every tick)."""
    world = _world([[3.6, 1.0, 3.6, 3.0]])
    params = filter_params(MODEL, world)
    outline = np.array(params.outline())
    closest = []

    def to_wall(emulator, _filter):
        x, y, theta = emulator.pose
        front = x + np.max(outline[:, 0] * math.cos(theta) - outline[:, 1] * math.sin(theta))
        closest.append(3.6 - front)

    escaped, _ = _run(world, on_tick=to_wall)
    assert not escaped.collided and not escaped.collided_static
    assert min(closest) >= params.margin, min(closest)
    assert abs(escaped.pose[0] - 3.0) > 0.25  # off the disc's track


def _clearance(best, command, velocity=(0.0, 0.0), speed=0.2, horizon=1.0, tau=1e-9, mover=(math.nan, math.nan),
               error=math.inf):
    derived = PARAMS.derived()
    sectors = 64
    return predicted_clearance(command[0], command[1], velocity[0], velocity[1], best, sectors, sectors // 2,
                               PARAMS.look_ahead, -PARAMS.rear_look_ahead, derived.rho, derived.rho_rear, True,
                               speed, tau, horizon, mover[0], mover[1], error), PARAMS, derived


def _best(points, moving=True):
    """A reduction's table with ``points`` (base frame, each in a front sector of its own)."""
    best = np.full((64, 4), np.inf)
    for k, (x, y) in enumerate(points):
        dx, dy = x - PARAMS.look_ahead, y
        best[k] = (math.hypot(dx, dy), dx, dy, 0.1 if moving else 0.0)
    return best


def test_the_predicted_clearance_is_the_distance_less_the_pursuit():
    best = _best([(0.8, 0.0)])
    # standing still: the least clearance is at the horizon's end, the point closer by speed * horizon
    still, params, derived = _clearance(best, (0.0, 0.0))
    assert still == pytest.approx(0.8 - params.look_ahead - derived.rho - 0.2 * 1.0, abs=1e-12)
    # backing away at 0.3 m/s (no lag): the robot moves from the second step on (each step moves at the
    # velocity it starts with), so the first step is the closest
    away, _, _ = _clearance(best, (-0.3, 0.0))
    step = 1.0 / ESCAPE_STEPS
    assert away == pytest.approx(0.8 - params.look_ahead - derived.rho - 0.2 * step, abs=1e-9)
    # towards it: worse than standing
    towards, _, _ = _clearance(best, (0.3, 0.0))
    assert towards < still
    # a static point does not count; no moving point: inf
    assert _clearance(_best([(0.8, 0.0)], moving=False), (0.0, 0.0))[0] == np.inf


def test_a_known_velocity_gives_the_clearance_of_the_point_where_it_goes():
    best = _best([(0.8, 0.0)])
    still, params, derived = _clearance(best, (0.0, 0.0))
    front = 0.8 - params.look_ahead - derived.rho  # the front disc's clearance now
    step = 1.0 / ESCAPE_STEPS
    # coming straight at the robot, known exactly: what the worst case assumes
    head_on, _, _ = _clearance(best, (0.0, 0.0), mover=(-0.2, 0.0), error=0.0)
    assert head_on == pytest.approx(still, abs=1e-12)
    # going away: the least clearance is the first step's, larger than now
    away, _, _ = _clearance(best, (0.0, 0.0), mover=(0.2, 0.0), error=0.0)
    assert away == pytest.approx(front + 0.2 * step, abs=1e-12)
    # crossing: the front disc's least distance to the point at (0.8, 0.2 t), less the error's growth
    crossing, _, _ = _clearance(best, (0.0, 0.0), mover=(0.0, 0.2), error=0.05)
    times = step * np.arange(1, ESCAPE_STEPS + 1)
    expected = np.min(np.hypot(0.8 - params.look_ahead, 0.2 * times) - derived.rho - 0.05 * times)
    assert crossing == pytest.approx(expected, abs=1e-12) and crossing > still
    # an error as large as the speed bound: never below the worst case (the point is within both discs)
    loose, _, _ = _clearance(best, (0.0, 0.0), mover=(-0.2, 0.0), error=1.0)
    assert loose == pytest.approx(still, abs=1e-12)
    # NaN: not known, the worst case
    assert _clearance(best, (0.0, 0.0), mover=(math.nan, 0.2), error=0.0)[0] == still
