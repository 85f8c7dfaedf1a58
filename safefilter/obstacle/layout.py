"""The obstacle tick's data layout: the configuration array, the integer outputs, the work arrays.

The configuration is one float array (``CONFIG_*`` indices, :func:`pack_config`), the beam
directions one table ``(count, 2)`` (cos, sin of each beam's angle in the base frame:
:func:`beam_table`), so no trigonometry runs per beam. docs/design.md, "The planar obstacle filter".
"""

from __future__ import annotations

import numpy as np

from safefilter.core.kernels import M_MAX, workspace
from safefilter.obstacle.params import ObstacleParams

# the configuration array
CONFIG_LOOK_AHEAD = 0
CONFIG_RHO = 1
CONFIG_DELTA = 2
CONFIG_C = 3
CONFIG_TAU_MAX = 4
CONFIG_SENSOR_X = 5
CONFIG_SENSOR_Y = 6
CONFIG_CUTOFF = 7
CONFIG_V_MIN = 8
CONFIG_V_MAX = 9
CONFIG_OMEGA_MAX = 10
CONFIG_MAX_INVALID = 11
CONFIG_SECTORS = 12
CONFIG_REAR = 13  #: the rear point's x in the base frame (-rear_look_ahead); used with CONFIG_DISCS = 2
CONFIG_RHO_REAR = 14
CONFIG_DISCS = 15  #: 1 or 2 points (discs); with 2, sectors / 2 per disc
CONFIG_OMEGA_SCALE = 16  #: the projection's metric: (v - v_nom)^2 + (omega_scale*(omega - omega_nom))^2
CONFIG_RELIEF = 17  #: M_MAX entries: per sector of a disc, the part of delta's sector term its row does not need
CONFIG_OBSTACLE_SPEED = CONFIG_RELIEF + M_MAX
CONFIG_ESCAPE_HORIZON = CONFIG_OBSTACLE_SPEED + 1  #: 0: no escape (escape.py)
CONFIG_MOVING_CUTOFF = CONFIG_ESCAPE_HORIZON + 1  #: the cutoff of a moving point (one the escape may need to see)
#: 2 entries: the moving points' velocity (m/s, the base frame now), estimated by the classifier
#: (:meth:`.moving.MovingPoints.classify`) and written per scan by the filter; NaN: not known
CONFIG_MOVER_VELOCITY = CONFIG_MOVING_CUTOFF + 1
CONFIG_MOVER_ERROR = CONFIG_MOVER_VELOCITY + 2  #: a bound on that velocity's error (m/s)
CONFIG_SIZE = CONFIG_MOVER_ERROR + 1

# the integer outputs of a tick (``info``)
INFO_ROWS = 0  #: rows built (sectors with a point within the cutoff)
INFO_INVALID = 1  #: beams that were NaN or below range_min
INFO_POINTS = 2  #: beams within the cutoff
INFO_REASON = 3  #: why the fallback was taken (REASON_*), 0 otherwise
#: 1 when no command kept every margin and the moving points' rows were relieved; 2: and the escape chose the
#: command; 3: every margin held and the escape chose the command (a moving point would have reached the robot)
INFO_MOVERS = 4
INFO_SIZE = 5

REASON_NONE = 0
REASON_COMMAND = 1  #: the nominal command or the measured velocity is not finite
REASON_SCAN = 2  #: too many invalid beams, or the scan's description (ranges, motion) is not finite
REASON_SIZES = 3  #: arrays of inconsistent sizes


def pack_config(params: ObstacleParams, sensor_x: float = 0.0, sensor_y: float = 0.0) -> np.ndarray:
    """The configuration array of :func:`tick` for ``params`` and a sensor at ``(sensor_x, sensor_y)``
    in the base frame (its yaw goes into :func:`beam_table`)."""
    derived = params.derived()
    config = np.empty(CONFIG_SIZE)
    config[CONFIG_LOOK_AHEAD] = params.look_ahead
    config[CONFIG_RHO] = derived.rho
    config[CONFIG_DELTA] = derived.delta
    config[CONFIG_C] = derived.c
    config[CONFIG_TAU_MAX] = params.tau_max
    config[CONFIG_SENSOR_X] = sensor_x
    config[CONFIG_SENSOR_Y] = sensor_y
    config[CONFIG_CUTOFF] = derived.cutoff
    config[CONFIG_V_MIN] = params.v_min
    config[CONFIG_V_MAX] = params.v_max
    config[CONFIG_OMEGA_MAX] = params.omega_max
    config[CONFIG_MAX_INVALID] = params.max_invalid_fraction
    config[CONFIG_SECTORS] = params.sectors
    config[CONFIG_REAR] = -params.rear_look_ahead
    config[CONFIG_RHO_REAR] = derived.rho_rear
    config[CONFIG_DISCS] = 2.0 if params.rear_look_ahead > 0.0 else 1.0
    config[CONFIG_OMEGA_SCALE] = params.omega_scale
    config[CONFIG_RELIEF:CONFIG_RELIEF + M_MAX] = 0.0
    config[CONFIG_RELIEF:CONFIG_RELIEF + len(derived.sector_relief)] = derived.sector_relief
    config[CONFIG_OBSTACLE_SPEED] = params.obstacle_speed
    config[CONFIG_ESCAPE_HORIZON] = params.escape_horizon
    config[CONFIG_MOVING_CUTOFF] = derived.moving_cutoff
    set_mover_velocity(config, np.nan, np.nan, np.inf)
    return config


def set_mover_velocity(config: np.ndarray, vx: float, vy: float, error: float) -> None:
    """The moving points' estimated velocity ``(vx, vy)`` in the base frame now and its error bound, for the
    escape's prediction; NaN: not known (every moving point taken as coming straight at the robot)."""
    config[CONFIG_MOVER_VELOCITY] = vx
    config[CONFIG_MOVER_VELOCITY + 1] = vy
    config[CONFIG_MOVER_ERROR] = error


def beam_table(angle_min: float, angle_increment: float, count: int, sensor_yaw: float = 0.0) -> np.ndarray:
    """``(count, 2)``: cos and sin of each beam's direction in the base frame."""
    angles = angle_min + angle_increment * np.arange(count) + sensor_yaw
    return np.ascontiguousarray(np.column_stack([np.cos(angles), np.sin(angles)]))


class Work:
    """The arrays one tick writes (allocated once)."""

    def __init__(self):
        self.best = np.empty((M_MAX, 4))  # per sector: r, d_x, d_y (from the look-ahead point), its extra margin
        self.G = np.empty((M_MAX, 2))
        self.h = np.empty(M_MAX)
        self.u = np.empty(2)
        self.slack = np.empty(M_MAX)
        self.dual = np.empty(M_MAX + 2)
        self.info = np.zeros(INFO_SIZE, dtype=np.int64)
        self.fwork, self.iwork = workspace()
