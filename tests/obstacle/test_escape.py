"""Getting out of a moving obstacle's way (docs/design.md, section 11, "Escape"): a robot standing in a
disc's track, its nominal the stop, drives out of it; a wall where the escape would go keeps its margin."""

import dataclasses
import math

import numpy as np
import pytest

from safefilter.obstacle import tick as obstacle_tick
from safefilter.obstacle.emulator import LimoModel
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


def _run(world, escape_horizon=None, duration=9.0, on_tick=None):
    """The run with the stop as the nominal, and the set of ``info[INFO_MOVERS_RELIEVED]`` its ticks gave."""
    params = filter_params(MODEL, world)
    if escape_horizon is not None:
        params = dataclasses.replace(params, escape_horizon=escape_horizon)
    assert params.obstacle_speed == pytest.approx(0.2) and params.detects_moving
    flags = set()

    def each_tick(emulator, f):
        flags.add(int(f.work.info[obstacle_tick.INFO_MOVERS_RELIEVED]))
        if on_tick is not None:
            on_tick(emulator, f)

    emulator, _ = _drive(world, lambda emulator: (0.0, 0.0), duration, params=params, on_tick=each_tick)
    return emulator, flags


def test_a_robot_that_stands_in_a_discs_track_gets_out_of_it():
    escaped, flags = _run(_world())
    assert 2 in flags  # the escape chose the command
    assert not escaped.collided
    x, y, _ = escaped.pose
    assert abs(x - 3.0) > 0.3  # off the disc's track, along its heading
    # the passive filter (no escape) stands still and is hit: the case is one the escape decides
    passive, passive_flags = _run(_world(), escape_horizon=0.0)
    assert passive.collided and not passive.collided_static
    assert 1 in passive_flags and 2 not in passive_flags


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


def _clearance(best, command, velocity=(0.0, 0.0), speed=0.2, horizon=1.0, tau=1e-9):
    derived = PARAMS.derived()
    sectors = 64
    return predicted_clearance(command[0], command[1], velocity[0], velocity[1], best, sectors, sectors // 2,
                               PARAMS.look_ahead, -PARAMS.rear_look_ahead, derived.rho, derived.rho_rear, True,
                               speed, tau, horizon), PARAMS, derived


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
