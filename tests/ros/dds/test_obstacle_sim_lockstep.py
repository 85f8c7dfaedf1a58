"""obstacle-sim in lock step over real DDS: the study's `direct` driver at a wall through the obstacle_filter node on
simulated time, recorded to a bag, drawn by ``safefilter plot --world``."""

import json

import numpy as np
import pytest
import yaml
from helpers import domain, start, stop, wait_exit

from tests.obstacle.scans import distance_to_segments

DOMAIN = domain(84)
#: A wall between the start and the goal: `direct` drives straight at it.
WORLD = {"walls": [[0, 0, 4, 0], [4, 0, 4, 3], [4, 3, 0, 3], [0, 3, 0, 0], [2.0, 0.6, 2.0, 2.4]],
         "start": [0.5, 1.5, 0.0], "goal": [3.5, 1.5]}
DURATION = 8.0
STEPS = 160  # DURATION / the LIMO's dt of 0.05 s
FOOTPRINT = "'[[0.161, 0.11], [0.161, -0.11], [-0.161, -0.11], [-0.161, 0.11]]'"


def _run(tmp_path, filtered: bool):
    world = tmp_path / "world.yaml"
    world.write_text(yaml.safe_dump(WORLD))
    summary, bag = tmp_path / "summary.json", tmp_path / "run_bag"
    processes = []
    try:
        if filtered:
            processes.append(start("safefilter.ros.obstacle_node", {"footprint": FOOTPRINT, "sensor_x": 0.1, "v_max": 0.5,
                                                                    "use_sim_time": True}, DOMAIN, tmp_path / "filter.log"))
        sim = start("safefilter.ros.obstacle_sim",
                    # a slow answer on a loaded machine is a late command, not a missed step
                    {"world": str(world), "lockstep": True, "lockstep_timeout": 5.0, "driver": "direct",
                     "duration": DURATION, "seed": 3,
                     "summary_path": str(summary), "record_path": str(bag),
                     # unfiltered, the driver's nominal is the command itself, and no filter is waited for
                     **({} if filtered else {"nominal_topic": "cmd_vel", "wait_timeout": 1.0})},
                    DOMAIN, tmp_path / "sim.log")
        processes.append(sim)
        rc = wait_exit(sim, 300.0)
        assert rc == 0, f"obstacle-sim exit code {rc}: {(tmp_path / 'sim.log').read_text()}"
    finally:
        for process in reversed(processes):
            stop(process)
    return json.loads(summary.read_text()), bag, world


@pytest.fixture(scope="module")
def filtered(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("filtered"), filtered=True)


def test_every_step_waits_for_the_filter_s_command(filtered):
    from safefilter.ros.bag import read_planar_run

    result, bag, _ = filtered
    assert result["steps"] == STEPS and result["missed"] == 0, result
    assert result["time"] == pytest.approx(DURATION)
    run = read_planar_run(bag)
    commands, nominal = run["commands"]["cmd_vel"], run["commands"]["cmd_vel_smoothed"]
    assert len(commands["t"]) == len(nominal["t"]) == STEPS
    # simulated time: one step of 0.05 s between commands, whatever the wall clock did
    assert np.allclose(np.diff(commands["t"]), 0.05, atol=1e-6)
    # the first step already moved with the filter's answer (1.3 m from the wall it passes most of the nominal)
    assert commands["u"][0, 0] > 0.3
    # the driver pushed at the wall and the filter took speed off it
    assert nominal["u"][:, 0].min() > 0.4
    assert commands["u"][-1, 0] < 0.05 < nominal["u"][-1, 0]
    # scans at the lidar's 10 Hz, the true pose at every step, ending where the summary says
    assert len(run["scans"]) == STEPS // 2  # at 0, 0.1, ..., 7.9 s
    assert len(run["truth"]["t"]) == STEPS
    assert np.abs(run["truth"]["pose"][-1] - result["pose"]).max() < 0.05  # one step before the end


def test_the_filter_keeps_the_driver_off_the_wall_in_lockstep(filtered, tmp_path):
    result, _, _ = filtered
    assert not result["collided"], result
    # it came most of the way: the footprint's front (0.161 m) stops short of the wall at x = 2
    assert 1.2 < result["pose"][0] < 2.0 - 0.161, result
    unfiltered, bag, _ = _run(tmp_path, filtered=False)
    assert unfiltered["collided"] and unfiltered["missed"] == 0, unfiltered
    from safefilter.ros.bag import read_planar_run

    assert len(read_planar_run(bag)["commands"]["cmd_vel"]["t"]) == STEPS  # the applied command, once a step


def test_plot_draws_the_run_over_its_world(filtered, tmp_path):
    from safefilter.obstacle.world import World
    from safefilter.tools.plot import plot_main, plot_planar_bag

    _, bag, world_path = filtered
    world = World.from_yaml(world_path)
    drawn = plot_planar_bag(bag, world, tmp_path / "figures")
    assert drawn.paths[0].stat().st_size > 10_000
    # the scan placed with the odometry pose and the lidar's offset falls on the world's walls
    distance = distance_to_segments(drawn.scan_points, world.segments)
    assert len(distance) > 1000 and np.quantile(distance, 0.95) < 0.05, np.quantile(distance, [0.5, 0.95])
    assert plot_main([str(bag), "--world", str(world_path), "--out", str(tmp_path / "cli")]) == 0
    assert (tmp_path / "cli" / "trajectory.png").exists()


def _node_parameters(params):
    """The obstacle_filter node's parameters for ``params`` (ObstacleParams): those that differ from its defaults."""
    from dataclasses import fields

    from safefilter.obstacle.params import ObstacleParams

    defaults = ObstacleParams(footprint=params.footprint)
    out = {"footprint": f"'{params.footprint}'", "source_timeout": params.max_scan_age}
    for field in fields(params):
        value = getattr(params, field.name)
        if field.name not in ("footprint", "max_scan_age") and value != getattr(defaults, field.name):
            out[field.name] = value
    return out


def test_the_ros_path_reproduces_the_study_s_run(tmp_path):
    """obstacle-sim and the node in lockstep, with the study's filter parameters and seed, drive the robot where the
    study's in-process run does: the scans, odometry and commands cross DDS and come back to the same numbers."""
    from safefilter.obstacle import study
    from safefilter.obstacle.emulator import LimoModel
    from safefilter.obstacle.world import World

    world_path = tmp_path / "world.yaml"
    world_path.write_text(yaml.safe_dump(WORLD))
    world = World.from_yaml(world_path)
    seed, seconds = 3, 10.0
    trace = []
    expected = study.run("filter", "teleop", world, 0, seed=seed, duration=seconds, trace=trace)
    summary = tmp_path / "summary.json"
    params = {"use_sim_time": True, "sensor_x": LimoModel().sensor_x,
              **_node_parameters(study.filter_params(LimoModel(), world))}
    node = start("safefilter.ros.obstacle_node", params, DOMAIN, tmp_path / "filter.log")
    try:
        sim = start("safefilter.ros.obstacle_sim", {"world": str(world_path), "lockstep": True, "lockstep_timeout": 5.0,
                                                     "driver": "teleop", "seed": seed, "duration": seconds,
                                                     "summary_path": str(summary)}, DOMAIN, tmp_path / "sim.log")
        assert wait_exit(sim, 300.0) == 0, (tmp_path / "sim.log").read_text()
    finally:
        stop(node)
    result = json.loads(summary.read_text())
    assert result["steps"] == len(trace) == 200 and result["missed"] == 0, result
    assert result["collided"] == expected.collided
    # the path turns at walls: a command that differed anywhere would put it elsewhere (the two differ where the
    # quaternion and nanosecond stamps round: 4e-9 m after 25 s of teleop on config/worlds/obstacle_world.yaml)
    assert np.abs(np.array(result["pose"]) - np.array(trace[-1][1:4])).max() < 1e-5, (result["pose"], trace[-1][1:4])
    assert np.ptp([row[3] for row in trace]) > 1.0  # it did turn


@pytest.mark.parametrize("params, message", [({"world": "/nonexistent/world.yaml"}, "cannot be read"),
                                             ({"world": ""}, "world must name"),
                                             ({"driver": "fast"}, "driver must be one of"),
                                             ({"duration": -1.0}, "duration must be")])
def test_bad_parameters_end_the_emulator_with_code_2_and_the_name(tmp_path, params, message):
    world = tmp_path / "world.yaml"
    world.write_text(yaml.safe_dump(WORLD))
    log = tmp_path / "sim.log"
    sim = start("safefilter.ros.obstacle_sim", {"world": str(world), **params}, DOMAIN, log)
    rc = wait_exit(sim, 60.0)
    stop(sim)
    assert rc == 2 and message in log.read_text(), log.read_text()
