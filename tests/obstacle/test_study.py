"""The study: nav2's models as documented, and the filter against them on a few worlds."""

import numpy as np
import pytest

from safefilter.obstacle import LIMO_FOOTPRINT
from safefilter.obstacle.baselines import Approach, StopSlowdown
from safefilter.obstacle.study import run, summarise
from safefilter.obstacle.world import random_world

OUTLINE = np.array(LIMO_FOOTPRINT)


def wall_points(x, count=40):
    return np.column_stack([np.full(count, x), np.linspace(-0.5, 0.5, count)])


def test_approach_scales_by_the_time_to_collision():
    approach = Approach(OUTLINE, time_before_collision=1.2, simulation_time_step=0.1)
    # the front (0.161 m) at 0.5 m/s reaches x = 0.336 in the 4th step (projected first, then checked: t = 0.3 s)
    v, omega = approach.command((0.5, 0.2), wall_points(0.336), (0.0, 0.0))
    assert v == pytest.approx(0.5 * 0.3 / 1.2) and omega == pytest.approx(0.2 * 0.3 / 1.2)
    assert approach.command((0.5, 0.0), wall_points(3.0), (0.0, 0.0)) == (0.5, 0.0)
    # backing away from a wall ahead: no collision ahead in time, unchanged
    assert approach.command((-0.2, 0.0), wall_points(0.3), (0.0, 0.0)) == (-0.2, 0.0)


def test_stop_and_slowdown_polygons():
    zones = StopSlowdown(OUTLINE, stop_ahead=0.15, slow_ahead=0.4, slowdown_ratio=0.3, min_points=4)
    assert zones.command((0.5, 0.3), wall_points(0.25), (0.0, 0.0)) == (0.0, 0.0)  # in the stop box
    assert zones.command((0.5, 0.3), wall_points(0.45), (0.0, 0.0)) == pytest.approx((0.15, 0.09))
    assert zones.command((0.5, 0.3), wall_points(0.25, count=3), (0.0, 0.0)) == (0.5, 0.3)  # < min_points


@pytest.mark.parametrize("index", [0, 1])
def test_the_filter_keeps_teleop_off_the_walls_that_it_hits_without(index):
    world = random_world(np.random.default_rng([7, index]))
    filtered = run("filter", "teleop", world, index, seed=11 + index, duration=15.0)
    unfiltered = run("none", "teleop", world, index, seed=11 + index, duration=15.0)
    assert unfiltered.collided  # the check sees the collisions there are
    assert not filtered.collided and filtered.fallbacks == 0
    assert filtered.command_change > 0.0


def test_the_summary_counts_the_runs():
    world = random_world(np.random.default_rng([7, 0]), kind="doorway")
    results = [run(layer, "goal", world, 0, seed=3) for layer in ("filter", "none")]
    table = summarise(results)
    assert table["filter"]["runs"] == 1 and table["none"]["goal_drivers"]["goal"]["runs"] == 1
    assert table["filter"]["goal_drivers"]["goal"]["reached"] == int(results[0].reached)
    assert table["filter"]["collision_runs"] == int(results[0].collided)


@pytest.mark.parametrize("layers, drivers, field", [(("filter",), ("goal", "wander"), "drivers"),
                                                     (("filter", "magic"), ("goal",), "layers")])
def test_an_unknown_layer_or_driver_is_refused_before_any_run(layers, drivers, field):
    from safefilter.obstacle.study import study

    ran = []
    with pytest.raises(ValueError, match=field):
        study(2, layers=layers, drivers=drivers, on_result=ran.append)
    assert ran == []
