"""Two discs (``rear_look_ahead > 0``): the footprint's front and rear halves each in a disc around its own point
(docs/design.md, section 11, "Two discs"). Checked on the true polygon, simulated exactly over the hold and the stop."""

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from safefilter.core.kernels import OPTIMAL
from safefilter.obstacle import LIMO_FOOTPRINT, ObstacleFilter, ObstacleParams
from tests.obstacle.motion import lagged_poses
from tests.obstacle.scans import geometry, scan_of_points

PARAMS = ObstacleParams(footprint=LIMO_FOOTPRINT, look_ahead=0.08, rear_look_ahead=0.08, margin=0.03,
                        range_noise=0.0, velocity_noise=0.0, v_min=-0.3, v_max=0.6, omega_max=1.5, tau_min=0.03,
                        tau_max=0.2, dt=0.05, sectors=64)
ONE_DISC = dataclasses.replace(PARAMS, look_ahead=0.1, rear_look_ahead=0.0)


def footprint_distance(point, pose) -> float:
    """The distance from ``point`` (world) to the LIMO's rectangle at ``pose``; negative inside."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = point[0] - x, point[1] - y
    px, py = c * dx + s * dy, -s * dx + c * dy
    half_x, half_y = 0.161, 0.11
    qx, qy = abs(px) - half_x, abs(py) - half_y
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    return outside if outside > 0.0 else max(qx, qy)


def least_clearance(params, point, velocity, command, tau, stop_time=2.0):
    """The least footprint distance to ``point`` while ``command`` is held for dt then the stop, the velocity
    following the lag ``tau`` from ``velocity`` (exact lag per step, pose by the midpoint rule)."""
    step = params.dt / 100
    phases = [(command, params.dt, step, tau), ((0.0, 0.0), stop_time, step, tau)]
    return min(footprint_distance(point, pose) for pose in lagged_poses(velocity, phases))


def test_the_discs_are_smaller_and_cover_the_footprint():
    derived, one = PARAMS.derived(), ONE_DISC.derived()
    assert derived.rho < 0.6 * one.rho and derived.rho_rear < 0.6 * one.rho
    rng = np.random.default_rng(1)
    inside = rng.uniform([-0.161, -0.11], [0.161, 0.11], (2000, 2))
    front = inside[:, 0] >= derived.split
    assert np.all(np.hypot(inside[front, 0] - PARAMS.look_ahead, inside[front, 1]) <= derived.rho + 1e-12)
    assert np.all(np.hypot(inside[~front, 0] + PARAMS.rear_look_ahead, inside[~front, 1]) <= derived.rho_rear + 1e-12)


@settings(max_examples=300, deadline=None)
@given(bearing=st.floats(-math.pi, math.pi), distance=st.floats(0.2, 1.2),
       v=st.floats(-0.3, 0.6), omega=st.floats(-1.5, 1.5), v_nom=st.floats(-0.3, 0.6), omega_nom=st.floats(-1.5, 1.5),
       tau_fraction=st.floats(0.0, 1.0))
def test_hold_then_stop_keeps_the_footprint_clear(bearing, distance, v, omega, v_nom, omega_nom, tau_fraction):
    point = (distance * math.cos(bearing), distance * math.sin(bearing))
    f = geometry(ObstacleFilter(PARAMS))
    f.filter((0.0, 0.0), (v, omega), scan_of_points([point]))
    if any(h < 0.0 for _, _, h in f.active_rows()):
        return  # the stop is not admissible at the start: outside the rows' invariant
    result = f.filter((v_nom, omega_nom), (v, omega), scan_of_points([point]))
    assert result.status == OPTIMAL
    tau = PARAMS.tau_min + tau_fraction * (PARAMS.tau_max - PARAMS.tau_min)
    least = least_clearance(PARAMS, point, (v, omega), result.u, tau)
    assert least >= PARAMS.margin - 1e-4, (result.u, least)


def test_two_discs_drive_through_a_passage_one_disc_cannot():
    """A corridor 0.72 m wide (the LIMO is 0.22 m wide): one disc (rho 0.283 m, plus delta) is already inside its
    margin there (RELAXED, no forward motion); two discs drive on at full speed along its axis."""
    xs = np.linspace(-1.5, 1.5, 301)
    walls = np.vstack([np.column_stack([xs, np.full_like(xs, 0.36)]), np.column_stack([xs, np.full_like(xs, -0.36)])])
    ranges = scan_of_points(walls)
    two = geometry(ObstacleFilter(PARAMS)).filter((0.6, 0.0), (0.6, 0.0), ranges)
    one = geometry(ObstacleFilter(ONE_DISC)).filter((0.6, 0.0), (0.6, 0.0), ranges)
    assert two.status == OPTIMAL and two.u == (0.6, 0.0)
    assert one.status != OPTIMAL and one.u[0] <= 0.0


def test_a_point_behind_the_rear_limits_reversing_only():
    """A wall close behind the robot: the rear disc's rows forbid backing into it; driving away is free."""
    ys = np.linspace(-1.0, 1.0, 201)
    derived = PARAMS.derived()
    gap = derived.rho_rear + derived.delta + 0.01
    ranges = scan_of_points(np.column_stack([np.full_like(ys, -PARAMS.rear_look_ahead - gap), ys]))
    f = geometry(ObstacleFilter(PARAMS))
    back = f.filter((-0.3, 0.0), (0.0, 0.0), ranges)
    assert back.status == OPTIMAL and -0.3 < back.u[0] <= 0.0
    ahead = f.filter((0.6, 0.0), (0.0, 0.0), ranges)
    assert ahead.u == (0.6, 0.0)
