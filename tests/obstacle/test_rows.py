"""The rows keep the footprint clear over a hold and the stop after it, for every lag in the box (docs/design.md,
"The planar obstacle filter"): simulated exactly, not read back from the row formula."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safefilter.core.kernels import OPTIMAL
from safefilter.obstacle import ObstacleFilter, ObstacleParams
from tests.obstacle.motion import lagged_poses
from tests.obstacle.scans import geometry, row_margin, scan_of_points, wall_scan

PARAMS = ObstacleParams(radius=0.15, margin=0.03, range_noise=0.0, velocity_noise=0.0, v_min=-0.3, v_max=0.6,
                        omega_max=1.5, tau_min=0.03, tau_max=0.2, dt=0.05)


def closest_approach(params, point, velocity, command, tau, hold_steps=400, stop_time=2.0, tau_stop=None):
    """The least distance between the look-ahead point and ``point`` (base frame at t=0) while ``command`` is
    held for dt and then the stop, the velocity following the lag ``tau`` (both wheels; ``tau_stop`` for the
    stop if given: the lag may change between holds) from ``velocity``."""
    l = params.look_ahead
    phases = [(command, params.dt, params.dt / hold_steps, tau), ((0.0, 0.0), stop_time, params.dt / 40, tau_stop or tau)]
    least = math.inf
    for x, y, theta in lagged_poses(velocity, phases):
        px, py = x + l * math.cos(theta), y + l * math.sin(theta)
        least = min(least, math.hypot(point[0] - px, point[1] - py))
    return least


def admissible_start(params, point, velocity):
    """The row's invariant holds at the start: the stop is admissible (docs: H >= 0)."""
    derived = params.derived()
    d = np.array(point) - [params.look_ahead, 0.0]
    r = float(np.hypot(*d))
    n = d / r
    approach = max(n[0] * velocity[0] + params.look_ahead * n[1] * velocity[1], 0.0)
    return r - derived.rho - derived.delta - params.tau_max * approach >= 0.0


@settings(max_examples=300, deadline=None)
@given(bearing=st.floats(-math.pi, math.pi), distance=st.floats(0.3, 1.5),
       v=st.floats(-0.3, 0.6), omega=st.floats(-1.5, 1.5), v_nom=st.floats(-0.3, 0.6), omega_nom=st.floats(-1.5, 1.5),
       tau_fraction=st.floats(0.0, 1.0))
def test_hold_then_stop_keeps_the_disc_clear(bearing, distance, v, omega, v_nom, omega_nom, tau_fraction):
    point = (distance * math.cos(bearing), distance * math.sin(bearing))
    if not admissible_start(PARAMS, point, (v, omega)):
        return
    f = geometry(ObstacleFilter(PARAMS))
    result = f.filter((v_nom, omega_nom), (v, omega), scan_of_points([point]))
    assert result.status == OPTIMAL
    # the scan's beam spacing moved the point by at most a ulp of the bearing grid: use the beam's point
    tau = PARAMS.tau_min + tau_fraction * (PARAMS.tau_max - PARAMS.tau_min)
    least = closest_approach(PARAMS, point, (v, omega), result.u, tau)
    assert least >= PARAMS.derived().rho + PARAMS.margin - 1e-4, (result.u, least)


def test_a_wall_ahead_slows_the_robot_and_the_side_is_free():
    f = geometry(ObstacleFilter(PARAMS))
    from tests.obstacle.scans import wall_scan

    near = f.filter((0.6, 0.0), (0.3, 0.0), wall_scan(0.55))
    assert near.status == OPTIMAL and 0.0 <= near.u[0] < 0.6
    # the same wall behind the robot does not limit driving forward
    behind = f.filter((0.6, 0.0), (0.0, 0.0), wall_scan(0.7, yaw=math.pi))
    assert behind.u == (0.6, 0.0)


def test_inside_the_margin_the_least_violating_command_backs_away():
    f = geometry(ObstacleFilter(PARAMS))
    derived = PARAMS.derived()
    # a point nearer than rho + delta straight ahead of the look-ahead point
    point = (PARAMS.look_ahead + derived.rho + 0.5 * derived.delta, 0.0)
    rows_only = f.filter((0.3, 0.0), (0.0, 0.0), scan_of_points([point]))
    assert rows_only.rows == 1
    assert rows_only.status == OPTIMAL and rows_only.u[0] < 0.0  # backing off satisfies the row
    f_no_reverse = geometry(ObstacleFilter(dataclasses.replace(PARAMS, v_min=0.0)))
    stuck = f_no_reverse.filter((0.3, 0.0), (0.0, 0.0), scan_of_points([point]))
    assert stuck.status == 1 and stuck.u[0] == 0.0  # RELAXED: the least violation is the stop


def _straight_ahead_margin(params):
    """The margin a point dead ahead with omega = 0 needs: delta without the rotation and sector parts."""
    derived = params.derived()
    return derived.delta - derived.parts["rotation"] - derived.parts["sectors"]


@pytest.mark.parametrize("v0,gap_factor", [(0.6, 1.0), (0.4, 1.0), (0.6, 1.5), (0.2, 3.0)])
@pytest.mark.parametrize("tau_end", ["min", "max", "fast hold, slow stop"])
def test_straight_ahead_the_row_is_safe_and_tight(v0, gap_factor, tau_end):
    """A point dead ahead, the robot approaching at v0 with the stop's distance `tau_max v0` times `gap_factor`
    left: the filtered command stops it no nearer than rho + delta (less the parts this case does not need) for
    every lag, and at tau_max no farther than that plus the hold's travel (the row is the exact condition)."""
    derived = PARAMS.derived()
    need = derived.rho + _straight_ahead_margin(PARAMS)
    gap = gap_factor * PARAMS.tau_max * v0
    # what the row keeps beyond the need: the rotation and sector parts, less the straight-ahead sector's relief
    slack = row_margin(PARAMS, 1.0, 0.0) - _straight_ahead_margin(PARAMS)
    point = (PARAMS.look_ahead + need + slack + gap, 0.0)
    f = geometry(ObstacleFilter(PARAMS))
    result = f.filter((PARAMS.v_max, 0.0), (v0, 0.0), scan_of_points([point]))
    assert result.status == OPTIMAL
    tau = PARAMS.tau_max if tau_end == "max" else PARAMS.tau_min
    tau_stop = PARAMS.tau_max if tau_end == "fast hold, slow stop" else tau
    least = closest_approach(PARAMS, point, (v0, 0.0), result.u, tau, tau_stop=tau_stop)
    assert least >= need + slack - 1e-3, (result.u, least)
    if tau_end == "max" and gap_factor == 1.0:
        # the row asks for the stop (a_c = 0); at tau_max the stop ends at the row's edge
        assert abs(result.u[0]) < 1e-12 and least <= need + slack + 1e-3, (result.u, least)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_an_obstacle_beside_the_look_ahead_point_forbids_turning_toward_it_only(side):
    """Turning toward a point beside the look-ahead point moves that point toward it: at the margin, the filter
    keeps omega from turning that way and leaves the other way free."""
    derived = PARAMS.derived()
    # the sensor at the look-ahead point, so that a beam (at +-90 degrees) sees the point exactly beside it
    point = (0.0, side * (derived.rho + row_margin(PARAMS, 0.0, side)))
    f = geometry(ObstacleFilter(PARAMS, sensor_pose=(PARAMS.look_ahead, 0.0, 0.0)))
    toward = f.filter((0.0, side * 1.0), (0.0, 0.0), scan_of_points([point]))
    assert toward.status == OPTIMAL and side * toward.u[1] <= 1e-6, toward
    away = f.filter((0.0, -side * 1.0), (0.0, 0.0), scan_of_points([point]))
    assert away.u == (0.0, -side * 1.0), away


def _weighted_projection(u_nom, rows, params, scale):
    """OSQP on the filter's own rows and box, in the metric ``(v - v_nom)^2 + (scale*(omega - omega_nom))^2``."""
    import osqp
    import scipy.sparse as sp

    G = np.array([[g_v, g_omega] for g_v, g_omega, _ in rows] + [[1.0, 0.0], [0.0, 1.0]])
    h = np.array([bound for _, _, bound in rows] + [params.v_max, params.omega_max])
    lo = np.array([-np.inf] * len(rows) + [params.v_min, -params.omega_max])
    metric = np.diag([1.0, scale ** 2])
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(metric), -metric @ np.asarray(u_nom), sp.csc_matrix(G), lo, h, eps_abs=1e-10,
                 eps_rel=1e-10, polishing=True, verbose=False)
    return solver.solve(raise_error=True).x


@pytest.mark.parametrize("scale", [0.3, 1.0, 2.0])
def test_the_projection_is_the_nearest_command_in_the_omega_scale_metric(scale):
    """Walls ahead at an angle, a nominal pushing into them: the command is the nearest admissible
    one in the metric ``omega_scale`` sets (OSQP on the same rows and box)."""
    params = dataclasses.replace(PARAMS, omega_scale=scale)
    for yaw in (0.4, -0.6):
        f = ObstacleFilter(params)
        geometry(f)
        r = f.filter((0.5, 0.0), (0.3, 0.0), wall_scan(0.45, yaw))
        assert r.status == OPTIMAL and r.u[0] < 0.4  # the rows bind
        expected = _weighted_projection((0.5, 0.0), f.active_rows(), params, scale)
        np.testing.assert_allclose(r.u, expected, atol=1e-6)


def test_a_smaller_omega_scale_turns_away_from_an_oblique_wall_instead_of_stopping():
    """The deadlock the metric is for: a wall ahead at 0.4 rad, the nominal straight at it. With
    the Euclidean metric (omega_scale 1 m) the robot mostly slows; at 0.3 m it turns along the
    wall and keeps more of its speed."""
    results = {}
    for scale in (1.0, 0.3):
        params = dataclasses.replace(PARAMS, omega_scale=scale)
        f = ObstacleFilter(params)
        geometry(f)
        results[scale] = f.filter((0.5, 0.0), (0.3, 0.0), wall_scan(0.45, 0.4)).u
    assert abs(results[0.3][1]) > 2.0 * abs(results[1.0][1])
    assert results[0.3][0] > results[1.0][0]
