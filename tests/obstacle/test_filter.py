"""ObstacleFilter at its boundaries: configuration errors raise ValueError naming the field, bad data gives the stop."""

import math

import numpy as np
import pytest

from safefilter.core.kernels import INVALID_INPUT, OPTIMAL
from safefilter.obstacle import LIMO_FOOTPRINT, ObstacleFilter, ObstacleParams
from tests.obstacle.scans import ANGLE_MIN, BEAMS, INCREMENT, geometry, wall_scan

PARAMS = ObstacleParams(footprint=LIMO_FOOTPRINT)


@pytest.mark.parametrize("footprint,message", [
    ("[[0.2, 0.1], [0.2, -0.1]]", "at least 3"),
    ("[[0.3, 0.2], [-0.2, -0.2], [0.2, -0.2], [-0.2, 0.25]]", "simple polygon"),  # a bow tie
    ("[[0.3, 0.2], [0.4, 0.2], [0.4, 0.3]]", "origin"),
    ("[[0.2, 0.1], [0.2, nan], [-0.2, 0.1]]", "finite"),
    ("[[0.2, 0.1], [0.2, -0.1], [0.2, 0.0]]", "area"),
    ("not a list", "list of"),
])
def test_a_footprint_that_is_not_a_polygon_is_refused(footprint, message):
    with pytest.raises(ValueError, match="footprint") as error:
        ObstacleParams(footprint=footprint)
    assert message in str(error.value)


@pytest.mark.parametrize("field,value", [("v_min", 0.1), ("tau_min", 0.5), ("sectors", 65), ("sectors", 30),
                                         ("dt", 0.0), ("margin", -0.1), ("max_invalid_fraction", 1.5)])
def test_bad_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ObstacleParams(**{field: value})


def test_bad_scan_geometry_is_refused():
    f = ObstacleFilter(PARAMS)
    with pytest.raises(ValueError, match="count"):
        f.set_scan_geometry(ANGLE_MIN, INCREMENT, 0, 0.1, 8.0)  # an empty scan
    with pytest.raises(ValueError, match="angle_increment"):
        f.set_scan_geometry(ANGLE_MIN, math.nan, BEAMS, 0.1, 8.0)
    with pytest.raises(ValueError, match="range_max"):
        f.set_scan_geometry(ANGLE_MIN, INCREMENT, BEAMS, 0.1, 0.05)


def _stop(result, reason_part):
    assert result.status == INVALID_INPUT and result.u == (0.0, 0.0), result
    assert reason_part in result.reason


def test_bad_data_in_the_loop_gives_the_stop_with_a_reason():
    f = ObstacleFilter(PARAMS)
    ranges = wall_scan(2.0)
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), ranges), "no scan")
    geometry(f)
    assert f.filter((0.3, 0.0), (0.0, 0.0), ranges).status == OPTIMAL
    _stop(f.filter((math.nan, 0.0), (0.0, 0.0), ranges), "not finite")
    _stop(f.filter((0.3, 0.0), (0.0, math.inf), ranges), "not finite")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), np.full(BEAMS, np.nan)), "invalid beams")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), np.empty(0)), "size")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), ranges[:-1]), "size")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), ranges, age=PARAMS.max_scan_age + 0.01), "too old")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), ranges, age=math.nan), "too old")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), ranges, age=-0.5), "future")
    _stop(f.filter((0.3, 0.0), (0.0, 0.0), ranges, motion=(math.nan, 0.0, 0.0)), "scan unusable")
    # the filter recovers on the next good tick
    assert f.filter((0.3, 0.0), (0.0, 0.0), ranges).u == (0.3, 0.0)


def test_no_obstacle_is_the_nominal_clipped_to_the_box():
    f = geometry(ObstacleFilter(PARAMS))
    ranges = np.full(BEAMS, np.inf)
    assert f.filter((0.3, -0.4), (0.0, 0.0), ranges).u == (0.3, -0.4)
    assert f.filter((2.0, -3.0), (0.0, 0.0), ranges).u == (PARAMS.v_max, -PARAMS.omega_max)
