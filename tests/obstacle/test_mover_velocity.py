"""The moving points' velocity (docs/design.md, section 11, "Escape"): the classifier's estimate covers the
disc's true velocity in the base frame now, it is not known when two obstacles move, and a disc that
passes by changes no command once its velocity is known."""

import math

import numpy as np
import pytest

from safefilter.obstacle import layout
from safefilter.obstacle.moving import MovingPoints
from safefilter.obstacle.world import World
from tests.obstacle.test_moving import ROOM, _drive


def _estimates(world, duration, nominal=(0.0, 0.0)):
    """Per tick: time, the estimate and its bound from the tick's configuration, the first disc's true
    velocity in the base frame now."""
    rows = []
    disc = world.discs[0]

    def record(emulator, f):
        config = f.config
        t, yaw = emulator.time, emulator.pose[2]
        true = (np.array(disc.position(t + 0.01)) - np.array(disc.position(t - 0.01))) / 0.02
        c, s = math.cos(yaw), math.sin(yaw)
        rows.append((t, config[layout.CONFIG_MOVER_VELOCITY], config[layout.CONFIG_MOVER_VELOCITY + 1],
                     config[layout.CONFIG_MOVER_ERROR], c * true[0] + s * true[1], -s * true[0] + c * true[1]))

    _drive(world, lambda emulator: nominal, duration, on_tick=record)
    return np.array(rows)


@pytest.mark.parametrize("start, speed", [([2.3, 2.0, 1.2], 0.2), ([2.3, 2.0, -2.0], 0.3)])
def test_the_estimate_covers_the_discs_velocity_in_the_base_frame(start, speed):
    """A robot yawed away from the odometry's axes (so the turn into the base frame counts), a disc passing
    within reach: from one window on, the estimate is known and within its bound of the truth."""
    world = World.from_dict({"walls": ROOM, "start": start,
                             "discs": [{"center": [3.0, 3.3], "radius": 0.15, "to": [3.0, 0.7], "speed": speed}]})
    rows = _estimates(world, 6.0)
    later = rows[rows[:, 0] >= 1.6]
    assert np.all(np.isfinite(later[:, 1:4]))  # known from one and a half windows on
    off = np.hypot(later[:, 1] - later[:, 4], later[:, 2] - later[:, 5])
    assert np.all(off <= later[:, 3]), off.max()
    assert np.median(later[:, 3]) < speed  # a bound tighter than the speed's: the direction is known
    # before the first window no estimate
    assert np.all(np.isnan(rows[rows[:, 0] < 0.5, 1]))


def test_two_movers_give_no_estimate():
    """Two discs moving apart: the points seen entering free space are not one obstacle."""
    discs = [{"center": [3.0, 3.3], "radius": 0.15, "to": [3.0, 0.7], "speed": 0.2},
             {"center": [1.6, 0.8], "radius": 0.15, "to": [1.6, 3.2], "speed": 0.2}]
    world = World.from_dict({"walls": ROOM, "start": [2.3, 2.0, 0.0], "discs": discs})
    rows = _estimates(world, 4.0)
    assert np.all(np.isnan(rows[:, 1])) and np.all(rows[:, 3] == np.inf)


def test_a_disc_passing_by_changes_no_command_once_its_velocity_is_known(monkeypatch):
    """A standing robot, a disc crossing 0.55 m ahead of its centre: taken as coming straight at the robot
    the disc would reach it within the horizon and the escape backs off; seen going by, nothing changes."""
    world = World.from_dict({"walls": ROOM, "start": [2.45, 2.0, 0.0],
                             "discs": [{"center": [3.0, 3.6], "radius": 0.15, "to": [3.0, 0.4], "speed": 0.2}]})
    changed = {}
    for known in (True, False):
        if not known:
            monkeypatch.setattr(MovingPoints, "mover_velocity", lambda self, stamp: ((math.nan, math.nan), math.inf))
        commands = []
        emulator, _ = _drive(world, lambda emulator: (0.0, 0.0), 16.0,
                             on_tick=lambda emulator, f: commands.append(tuple(f.work.u)))
        assert not emulator.collided
        changed[known] = sum(1 for u in commands if abs(u[0]) > 1e-3 or abs(u[1]) > 1e-3)
    assert changed[True] == 0
    assert changed[False] > 3
