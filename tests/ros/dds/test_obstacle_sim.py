"""The 2-D emulator over real DDS (safefilter.ros.obstacle_sim): a pushy command at a wall through the obstacle_filter
node keeps the true footprint off it; the same command straight to the emulator hits it."""

import json
import time

import pytest
import yaml
from helpers import domain, participant, start, stop, wait_for

from geometry_msgs.msg import Twist

DOMAIN = domain(83)
#: A room with a wall 1.6 m ahead of the start and a box beside the way there.
WORLD = {"walls": [[0, 0, 4, 0], [4, 0, 4, 3], [4, 3, 0, 3], [0, 3, 0, 0], [2.1, 0.5, 2.1, 2.5]],
         "boxes": [{"center": [1.2, 2.1], "size": [0.3, 0.3]}], "start": [0.5, 1.5, 0.0]}


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "obstacle_sim_test")


def _push(node, ex, topic, seconds):
    """Full speed straight ahead, at 20 Hz, for ``seconds``."""
    pub = node.create_publisher(Twist, topic, 10)
    command = Twist()
    command.linear.x = 0.5
    end = time.monotonic() + seconds
    next_send = time.monotonic()
    while time.monotonic() < end:
        if time.monotonic() >= next_send:
            pub.publish(command)
            next_send += 0.05
        ex.spin_once(timeout_sec=0.01)
    node.destroy_publisher(pub)


def _run(ros, tmp_path, filtered: bool):
    node, ex = ros
    world = tmp_path / "world.yaml"
    world.write_text(yaml.safe_dump(WORLD))
    summary = tmp_path / "summary.json"
    processes = []
    try:
        if filtered:
            processes.append(start("safefilter.ros.obstacle_node", {"footprint": "'[[0.161, 0.11], [0.161, -0.11], "
                                   "[-0.161, -0.11], [-0.161, 0.11]]'", "sensor_x": 0.1, "v_max": 0.5},
                                   DOMAIN, tmp_path / "filter.log"))
        processes.append(start("safefilter.ros.obstacle_sim", {"world": str(world), "summary_path": str(summary),
                                                               "cmd_vel_topic": "cmd_vel"}, DOMAIN,
                               tmp_path / "sim.log"))
        topic = "cmd_vel_smoothed" if filtered else "cmd_vel"
        # connected: the sim's odometry reaches us (and the filter, which compiles its tick first)
        from nav_msgs.msg import Odometry

        poses = []
        node.create_subscription(Odometry, "odom", lambda m: poses.append(m.pose.pose.position.x), 10)
        assert wait_for(lambda: (ex.spin_once(timeout_sec=0.05), bool(poses))[1], 60.0), (tmp_path / "sim.log").read_text()
        if filtered:
            # the filter answers: publish until the robot starts to move
            deadline = time.monotonic() + 240.0
            while time.monotonic() < deadline and poses[-1] < 0.55:
                _push(node, ex, topic, 0.5)
                assert processes[0].poll() is None, (tmp_path / "filter.log").read_text()
        _push(node, ex, topic, 8.0)
    finally:
        codes = [stop(process) for process in reversed(processes)]
    assert codes[0] == 0, (tmp_path / "sim.log").read_text()
    return json.loads(summary.read_text())


def test_the_filter_keeps_a_pushy_command_off_the_wall_over_dds(ros, tmp_path):
    result = _run(ros, tmp_path, filtered=True)
    assert not result["collided"], result
    # it drove most of the way to the wall: one disc of 0.283 m around the point 0.1 m ahead, plus delta, stops the
    # base about 0.5 m short of it
    assert result["pose"][0] > 1.2, result


def test_without_the_filter_the_same_command_hits_the_wall(ros, tmp_path):
    result = _run(ros, tmp_path, filtered=False)
    assert result["collided"], result
