"""``safefilter plot BAG --world W``: a 2-D run read back from a real MCAP bag and drawn over its world.

The bag is written with obstacle-sim's own recorder and messages from an emulated run that turns
(a random driver), so a wrong rotation, lidar offset or pose choice puts the scan off the walls.
"""

import numpy as np

from safefilter.obstacle.emulator import Emulator, LimoModel
from safefilter.obstacle.params import LIMO_FOOTPRINT, ObstacleParams
from safefilter.obstacle.study import make_driver
from safefilter.obstacle.world import World
from tests.obstacle.scans import distance_to_segments

#: A room with a wall across it and a box: only static obstacles, so every return lies on a segment.
WORLD = World.from_dict({"walls": [[0, 0, 4, 0], [4, 0, 4, 3], [4, 3, 0, 3], [0, 3, 0, 0], [2.5, 0.5, 2.5, 1.8]],
                         "boxes": [{"center": [1.2, 2.2], "size": [0.4, 0.3], "yaw": 0.4}],
                         "start": [0.8, 1.2, 0.3], "goal": [3.3, 2.5]})


def _record(path, seconds=6.0):
    from safefilter.ros.bag import BagRecorder
    from safefilter.ros.obstacle_sim import odometry_message, scan_message, stamp_of

    model = LimoModel()
    emulator = Emulator(WORLD, model, ObstacleParams(footprint=LIMO_FOOTPRINT).outline(), np.random.default_rng(1))
    params = ObstacleParams(footprint=LIMO_FOOTPRINT, v_min=-0.2, v_max=0.3, omega_max=1.0)
    driver, rng = make_driver("random", params, WORLD, np.random.default_rng(0)), np.random.default_rng(2)
    recorder = BagRecorder(path, {"/odom": "odom", "/ground_truth": "odom", "/scan": "scan", "/cmd_vel": "cmd"})
    last_scan, yaws = None, []
    while emulator.time < seconds:
        now = emulator.time
        stamp, stamp_ns = stamp_of(now), int(round(now * 1e9))
        if emulator.scan is not last_scan:
            last_scan = emulator.scan
            recorder.write("/scan", scan_message(last_scan, stamp_of(last_scan.stamp), "laser", model.scan_period), stamp_ns)
        recorder.write("/odom", odometry_message(stamp, emulator.odometry_pose, emulator.measured_velocity()), stamp_ns)
        recorder.write("/ground_truth", odometry_message(stamp, emulator.pose, emulator.velocity, "map"), stamp_ns)
        emulator.step(driver(emulator, rng))
        yaws.append(emulator.pose[2])
    recorder.close()
    assert not emulator.collided
    return np.ptp(yaws)


def test_the_scans_drawn_lie_on_the_world_s_walls(tmp_path):
    from safefilter.tools.plot import plot_planar_bag

    turned = _record(tmp_path / "run")
    assert turned > 0.5  # the run turns: a wrong rotation shows
    drawn = plot_planar_bag(tmp_path / "run", WORLD, tmp_path / "out", every=0.5)
    assert drawn.paths[0].stat().st_size > 10_000
    assert drawn.topics == {"scan": "/scan", "odometry": "/odom", "ground_truth": "/ground_truth"}
    distance = distance_to_segments(drawn.scan_points, WORLD.segments)
    # range noise 0.01 m (clipped at 2x) plus the odometry's drift over 6 s
    assert len(distance) > 3000 and np.quantile(distance, 0.95) < 0.05, np.quantile(distance, [0.5, 0.95, 1.0])


def test_plot_names_what_the_bag_lacks(tmp_path, capsys):
    from safefilter.ros.bag import BagRecorder
    from safefilter.tools.plot import plot_main

    world = tmp_path / "world.yaml"
    world.write_text("walls: [[0, 0, 1, 0]]\n")
    BagRecorder(tmp_path / "empty", {"/odom": "odom"}).close()
    assert plot_main([str(tmp_path / "empty"), "--world", str(world), "--out", str(tmp_path / "out")]) == 2
    assert "0 LaserScan topics" in capsys.readouterr().err
