"""Getting out of a moving obstacle's way: the clearance a command keeps from the moving points.

The rows keep a margin from each moving point over the time to stop, which is passive: a robot that
stops in a mover's track is hit, and against a disc beside it the rows (front and rear) often leave
only the stop, since driving on increases the distance only at second order, which no half-plane
row sees. So the tick scores commands by the clearance their motion, held over ``escape_horizon``,
keeps from the moving points, every point taken as coming straight at the robot at
``obstacle_speed`` (``predicted_clearance``), and tries a grid of the box, each projected onto the
rows (``tick._escape``):

- on a tick whose rows all hold, when the command's clearance is below 0: the trial nearest the
  nominal that keeps clearance (else the one that keeps the most). Every row still holds.
- on a tick where no command keeps every moving point's margin (after ``tick._relieve_moving``): the
  trial, on the static points' rows and the moving points' rows with margin to spare (the short ones
  dropped), that keeps the most clearance. The static margins hold; the moving points' short rows
  are given up, for a predicted clearance, not a guarantee.

docs/design.md, section 11, "Escape".
"""

from __future__ import annotations

import math

import numpy as np

from safefilter._numba import kernel as _kernel

#: Steps of the predicted motion over the horizon.
ESCAPE_STEPS = 10
#: The grid of nominal commands tried: speeds from v_min to v_max, turns from -omega_max to omega_max.
ESCAPE_SPEEDS = 5
ESCAPE_TURNS = 3
#: A command replaces the relief's only if it keeps this much more clearance (m): no switching on rounding.
ESCAPE_HYSTERESIS = 0.005


@_kernel
def predicted_clearance(v_command, omega_command, v, omega, best, sectors, per_disc, look_ahead, rear, rho,
                        rho_rear, two_discs, speed, tau, horizon):
    """The least clearance from the moving points (``best[k, 3] > 0``) over ``(0, horizon]`` of the
    robot holding ``(v_command, omega_command)`` from its velocity ``(v, omega)`` through a first-order
    lag ``tau``: over each point and disc, ``|q - c(t)| - rho - speed * t``, with ``q`` the point now
    in the base frame and ``c(t)`` the disc's centre (unicycle, Euler steps). ``inf``: no moving point."""
    dt = horizon / ESCAPE_STEPS
    decay = math.exp(-dt / tau) if tau > 0.0 else 0.0
    x = 0.0
    y = 0.0
    theta = 0.0
    worst = np.inf
    for step in range(1, ESCAPE_STEPS + 1):
        x += v * math.cos(theta) * dt
        y += v * math.sin(theta) * dt
        theta += omega * dt
        v = v_command + (v - v_command) * decay
        omega = omega_command + (omega - omega_command) * decay
        c = math.cos(theta)
        s = math.sin(theta)
        travelled = speed * step * dt
        for k in range(sectors):
            if best[k, 0] == np.inf or not best[k, 3] > 0.0:
                continue
            qx = best[k, 1] + (look_ahead if k < per_disc else rear)
            qy = best[k, 2]
            d = math.hypot(qx - x - c * look_ahead, qy - y - s * look_ahead) - rho
            if two_discs:
                d = min(d, math.hypot(qx - x - c * rear, qy - y - s * rear) - rho_rear)
            d -= travelled
            if d < worst:
                worst = d
    return worst
