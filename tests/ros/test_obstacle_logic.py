"""The obstacle node's logic without ROS: its parameters, the fallbacks in the loop, the diagnostics."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from safefilter.core.kernels import INVALID_INPUT, OPTIMAL
from safefilter.ros.obstacle_logic import Configuration, ObstacleLogic, node_parameter_specs

ROOT = Path(__file__).resolve().parents[2]
BEAMS = 360
ANGLE_MIN, INCREMENT = -math.pi, 2 * math.pi / BEAMS


def wall(distance):
    a = ANGLE_MIN + INCREMENT * np.arange(BEAMS)
    with np.errstate(divide="ignore"):
        return np.where(np.cos(a) > 1e-6, distance / np.cos(a), np.inf)


def test_the_reference_yaml_sets_every_parameter_with_valid_values():
    values = yaml.safe_load((ROOT / "config" / "obstacle_filter.yaml").read_text())["obstacle_filter"]["ros__parameters"]
    assert set(values) == set(node_parameter_specs())
    configuration = Configuration.from_values(values)
    assert configuration.params.max_scan_age == values["source_timeout"]
    assert len(configuration.params.vertices) == 4


def test_every_parameter_has_a_description_and_bad_ones_are_named():
    for name, spec in node_parameter_specs().items():
        assert spec["description"], name
    with pytest.raises(ValueError, match="unknown"):
        Configuration.from_values({"robot_radius": 0.2})
    with pytest.raises(ValueError, match="footprint"):
        Configuration.from_values({"footprint": "[[1, 1], [2, 2]]"})
    with pytest.raises(ValueError, match="source_timeout"):
        Configuration.from_values({"source_timeout": -1.0})


def logic(**values):
    return ObstacleLogic(Configuration.from_values({"sensor_x": 0.0, **values}))


def feed(l, now, distance=2.0, scan_age=0.02):
    l.on_scan(now - scan_age, ANGLE_MIN, INCREMENT, 0.1, 8.0, wall(distance))
    l.on_odometry(now, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_the_loop_falls_back_to_the_stop_with_a_reason_and_recovers():
    l = logic()
    u, result = l.command(10.0, 0.3, 0.1)
    assert u == (0.0, 0.0) and "no scan" in result.reason
    feed(l, 10.0)
    u, result = l.command(10.0, 0.3, 0.1)
    assert result.status == OPTIMAL and u == (0.3, 0.1)
    u, result = l.command(10.5, 0.3, 0.1)  # scan and odometry now 0.5 s old
    assert u == (0.0, 0.0) and result.status == INVALID_INPUT and "odometry" in result.reason
    l.on_odometry(10.5, 0.0, 0.0, 0.0, 0.0, 0.0)
    u, result = l.command(10.5, 0.3, 0.1)
    assert u == (0.0, 0.0) and "too old" in result.reason
    l.on_scan(11.0, ANGLE_MIN, INCREMENT, 0.1, 8.0, wall(2.0))  # from the future
    u, result = l.command(10.5, 0.3, 0.1)
    assert u == (0.0, 0.0) and "future" in result.reason
    l.on_scan(10.5, ANGLE_MIN, INCREMENT, 0.1, 8.0, [])  # an empty scan
    u, result = l.command(10.5, 0.3, 0.1)
    assert u == (0.0, 0.0) and "bad scan" in result.reason
    l.on_scan(10.5, ANGLE_MIN, math.nan, 0.1, 8.0, wall(2.0))
    u, result = l.command(10.5, 0.3, 0.1)
    assert u == (0.0, 0.0) and "angle_increment" in result.reason
    feed(l, 10.6)
    assert l.command(10.6, 0.3, 0.1)[0] == (0.3, 0.1)
    u, result = l.command(10.6, math.nan, 0.1)
    assert u == (0.0, 0.0) and result.status == INVALID_INPUT


def test_disabled_passes_the_command_through():
    l = logic(enabled=False)
    assert l.command(1.0, 0.4, -0.2)[0] == (0.4, -0.2)
    assert "disabled" in l.diagnostics(1.0)[1]


def test_odometry_moves_the_scan_to_now():
    l = logic()
    l.on_odometry(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    l.on_scan(1.0, ANGLE_MIN, INCREMENT, 0.1, 8.0, wall(0.75))
    l.on_odometry(1.1, 0.2, 0.0, 0.0, 0.0, 0.0)  # 0.2 m nearer the wall since the scan
    assert l.motion_since(1.0) == pytest.approx((0.2, 0.0, 0.0))
    moved, _ = l.command(1.1, 0.5, 0.0)
    assert moved[0] < 0.4
    fresh = logic()
    feed(fresh, 1.1, distance=0.55, scan_age=0.0)
    assert moved[0] == pytest.approx(fresh.command(1.1, 0.5, 0.0)[0][0], abs=1e-9)


def test_diagnostics_name_the_status_and_the_rows():
    l = logic()
    feed(l, 5.0, distance=0.5)
    u, result = l.command(5.0, 0.5, 0.0)
    assert u[0] < 0.5
    level, message, values = l.diagnostics(5.0)
    values = dict(values)
    assert message.startswith("OPTIMAL") and values["status"] == "OPTIMAL"
    assert int(values["rows"]) == result.rows > 0 and int(values["active_rows"]) >= 1
    assert float(values["scan_age"]) == pytest.approx(0.02)


_WARM_UP = """
import math, sys
import numpy as np
from safefilter.obstacle import tick
from safefilter.ros.obstacle_logic import Configuration, ObstacleLogic
static_window = float(sys.argv[1])
logic = ObstacleLogic(Configuration.from_values({"static_window": static_window}))
before = len(tick.tick.signatures)
logic.warm_up()
warmed = len(tick.tick.signatures)
untouched = logic.ranges is None and logic.filter.geometry is None and logic.last is None
# a real scan of another size, and a command: no new compilation
logic.on_scan(1.0, -math.pi, 2 * math.pi / 430, 0.12, 8.0, np.full(430, 2.0))
logic.on_odometry(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
(v, omega), result = logic.command(1.0, 0.3, 0.0)
print(before, warmed, len(tick.tick.signatures), untouched, result.status)
"""


@pytest.mark.parametrize("static_window", [0.0, 1.0])
def test_warm_up_compiles_the_tick_the_commands_use_and_leaves_the_state(static_window):
    # in a fresh interpreter, so nothing else compiled the tick first (it loads from numba's cache)
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _WARM_UP, str(static_window)], capture_output=True, text=True,
                         timeout=600, check=True).stdout.split()
    assert out == ["0", "1", "1", "True", str(OPTIMAL)], out


def test_a_point_cloud_source_slows_for_what_it_sees_and_a_bad_one_stops():
    logic = ObstacleLogic(Configuration.from_values({"source_type": "pointcloud", "sensor_x": 0.0, "sensor_z": 0.2}))
    y = np.arange(-1.5, 1.5, 0.001)
    wall = np.column_stack([np.full_like(y, 0.6), y, np.zeros_like(y)])  # 0.2 m above the base: in the band
    logic.on_cloud(1.0, wall)
    logic.on_odometry(1.0, 0.0, 0.0, 0.0, 0.5, 0.0)
    (v, _), result = logic.command(1.0, 0.5, 0.0)
    assert result.status == OPTIMAL and 0.0 <= v < 0.4
    logic.on_cloud(1.05, wall + [0.0, 0.0, 0.5])  # 0.7 m up: above max_height
    assert logic.command(1.05, 0.5, 0.0)[0] == (0.5, 0.0)
    logic.on_source_error("bad point cloud: fields has no 'z'")
    (v, omega), result = logic.command(1.1, 0.5, 0.0)
    assert (v, omega) == (0.0, 0.0) and result.status == INVALID_INPUT and "no 'z'" in result.reason
    with pytest.raises(ValueError, match="min_height"):
        Configuration.from_values({"min_height": 0.5, "max_height": 0.5})
