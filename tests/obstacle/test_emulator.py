"""The 2-D emulator: ray cast, footprint collisions, the lagged plant, worlds from YAML."""

import math
from pathlib import Path

import numpy as np
import pytest

from safefilter.obstacle import LIMO_FOOTPRINT
from safefilter.obstacle.emulator import Emulator, LimoModel
from safefilter.obstacle.world import World, random_world

ROOT = Path(__file__).resolve().parents[2]
OUTLINE = np.array(LIMO_FOOTPRINT)


def room():
    return World.from_dict({"walls": [[2.0, -1.0, 2.0, 3.0]], "discs": [{"center": [1.0, -0.5], "radius": 0.2}],
                            "start": [0.0, 1.0, 0.0]})


def test_ray_cast_distances():
    world = room()
    ranges = world.ray_cast((1.0, 1.0), np.array([0.0, math.pi / 4, math.pi, -math.pi / 2]))
    assert ranges[0] == pytest.approx(1.0)
    assert ranges[1] == pytest.approx(math.sqrt(2.0))
    assert ranges[2] == math.inf
    assert ranges[3] == pytest.approx(1.5 - 0.2)  # the disc's near side


def test_the_footprint_touches_a_wall_only_when_it_does():
    world = room()
    assert world.collides(OUTLINE, np.array([[2.0 - 0.16, 1.0, 0.0]]))
    assert not world.collides(OUTLINE, np.array([[2.0 - 0.17, 1.0, 0.0]]))
    # turned 90 degrees the body is only 0.11 m wide toward the wall
    assert not world.collides(OUTLINE, np.array([[2.0 - 0.12, 1.0, math.pi / 2]]))
    assert world.collides(OUTLINE, np.array([[1.0, -0.5 + 0.3, 0.0]]))  # the disc, 0.3 m from the centre
    assert not world.collides(OUTLINE, np.array([[1.0, -0.5 + 0.32, 0.0]]))


def test_a_moving_disc_goes_back_and_forth():
    world = World.from_dict({"discs": [{"center": [0.0, 0.0], "radius": 0.1, "to": [1.0, 0.0], "speed": 0.5}]})
    disc = world.discs[0]
    assert disc.position(1.0) == pytest.approx([0.5, 0.0])
    assert disc.position(3.0) == pytest.approx([0.5, 0.0])  # on its way back
    assert disc.position(4.0) == pytest.approx([0.0, 0.0])


def test_the_plant_follows_the_first_order_lag():
    world = World.from_dict({"start": [0.0, 0.0, 0.0]})
    model = LimoModel(velocity_noise=0.0, range_noise=0.0, dropout=0.0)
    emulator = Emulator(world, model, OUTLINE, np.random.default_rng(0))
    tau, dt = emulator.tau, model.dt
    emulator.step((0.4, 0.0))
    assert emulator.velocity[0] == pytest.approx(0.4 * (1 - math.exp(-dt / tau)))
    assert emulator.pose[0] == pytest.approx(0.4 * (dt - tau * (1 - math.exp(-dt / tau))), rel=1e-4)
    assert emulator.odometry_pose[0] == pytest.approx(emulator.pose[0], abs=1e-3)
    assert model.tau_min <= tau <= model.tau_max


def test_driving_into_a_wall_is_a_collision():
    world = room()
    emulator = Emulator(world, LimoModel(), OUTLINE, np.random.default_rng(1))
    hits = [emulator.step((0.5, 0.0)) for _ in range(100)]
    assert any(hits) and emulator.collided
    first = hits.index(True)
    # the front (0.161 m ahead) reaches x = 2 after ~1.84 m of travel at <= 0.5 m/s
    assert first * 0.05 >= 1.84 / 0.5


def test_the_scan_sees_the_wall_from_the_sensor():
    world = room()
    emulator = Emulator(world, LimoModel(range_noise=0.0, dropout=0.0), OUTLINE, np.random.default_rng(2))
    scan = emulator.scan
    ahead = int(round((0.0 - scan.angle_min) / scan.angle_increment))
    assert scan.ranges[ahead] == pytest.approx(2.0 - LimoModel().sensor_x)


def test_worlds_from_yaml_and_bad_entries():
    world = World.from_yaml(ROOT / "config" / "worlds" / "obstacle_world.yaml")
    assert world.segments.shape == (8 + 2 * 4, 4) and world.moving and world.goal == (5.5, 2.0)
    with pytest.raises(ValueError, match=r"walls\[0\]"):
        World.from_dict({"walls": [[0, 0, 1]]})
    with pytest.raises(ValueError, match=r"boxes\[0\].size"):
        World.from_dict({"boxes": [{"center": [0, 0], "size": [0, 1]}]})
    with pytest.raises(ValueError, match=r"discs\[0\]"):
        World.from_dict({"discs": [{"center": [0, 0]}]})


def test_random_worlds_keep_start_and_goal_free():
    for index in range(20):
        world = random_world(np.random.default_rng([5, index]))
        for x, y in (world.start[:2], world.goal):
            assert not world.collides(OUTLINE, np.array([[x, y, 0.0]]))


@pytest.mark.parametrize("kind", ["doorway", "corridor"])
def test_a_random_worlds_inner_walls_are_seen_end_on(kind):
    """A wall of no thickness, seen along its own line, falls between any scan's beams (the guarantee's limit,
    docs/design.md "Scan conventions"); the random worlds' inner walls are boxes, so the two beams beside
    the wall's line, from beyond its end, hit its end face."""
    half = math.pi / LimoModel().beams  # half the beam spacing
    for index in range(10):
        world = random_world(np.random.default_rng([9, index]), kind=kind)
        if kind == "doorway":  # the walls along x = 3, their ends at the doorway's edges
            ys = np.linspace(0.2, 3.8, 721)
            through = [y for y in ys if world.ray_cast((2.9, y), np.array([0.0]))[0] > 0.2]
            low, high = min(through), max(through)
            middle = 0.5 * (low + high)
            up = world.ray_cast((3.0, middle), np.array([math.pi / 2 - half, math.pi / 2 + half]))
            down = world.ray_cast((3.0, middle), np.array([-math.pi / 2 - half, -math.pi / 2 + half]))
            assert np.all(up <= high - middle + 0.01) and np.all(down <= middle - low + 0.01), (index, up, down)
        else:  # the walls along y = centre -+ gap / 2, from x = 1.8 to 4.2; seen from 0.5 m before each end
            centre = world.start[1]
            for side in (-1.0, 1.0):
                # a box in the corridor only shortens a ray: the wall's face is the farthest hit
                face = centre + side * max(world.ray_cast((x, centre), np.array([side * math.pi / 2]))[0]
                                           for x in (2.0, 2.5, 3.0, 3.5, 4.0))
                line = face + side * 0.01  # just inside the wall
                ahead = world.ray_cast((1.3, line), np.array([-half, half]))
                behind = world.ray_cast((4.7, line), np.array([math.pi - half, math.pi + half]))
                assert np.all(ahead <= 0.501) and np.all(behind <= 0.501), (index, side, ahead, behind)
