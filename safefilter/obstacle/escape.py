"""Getting out of a moving obstacle's way: the clearance a command keeps from the moving points.

The rows keep a margin from each moving point over the time to stop, which is passive: a robot that
stops in a mover's track is hit, and against a disc beside it the rows (front and rear) often leave
only the stop, since driving on increases the distance only at second order, which no half-plane
row sees. So the tick scores commands by the clearance their motion, held over ``escape_horizon``,
keeps from the moving points, every point taken as coming straight at the robot at
``obstacle_speed`` or, where the classifier estimated the movers' velocity, the larger of that
clearance and the one from where the estimate takes it (``predicted_clearance``), and tries a grid of the box, each projected onto the
rows (``escape``):

- on a tick whose rows all hold, when the command's clearance is below 0: the trial nearest the
  nominal that keeps clearance (else the one that keeps the most). Every row still holds.
- on a tick where no command keeps every moving point's margin (after the tick's relief of the
  moving points' rows): the trial, on the static points' rows and the moving points' rows with
  margin to spare (the short ones dropped), that keeps the most clearance. The static margins
  hold; the moving points' short rows are given up, for a predicted clearance, not a guarantee.

docs/design.md, section 11, "Escape".
"""

from __future__ import annotations

import math

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core.kernels import OPTIMAL
from safefilter.obstacle.layout import (CONFIG_DISCS, CONFIG_ESCAPE_HORIZON, CONFIG_LOOK_AHEAD, CONFIG_MOVER_ERROR,
                                        CONFIG_MOVER_VELOCITY, CONFIG_OBSTACLE_SPEED, CONFIG_OMEGA_SCALE, CONFIG_REAR,
                                        CONFIG_RHO, CONFIG_RHO_REAR, CONFIG_TAU_MAX)
from safefilter.obstacle.rows import any_moving, build_rows, drop_short_moving, floor_moving, project_scaled

#: Steps of the predicted motion over the horizon.
ESCAPE_STEPS = 10
#: The grid of nominal commands tried: speeds from v_min to v_max, turns from -omega_max to omega_max.
ESCAPE_SPEEDS = 5
ESCAPE_TURNS = 3
#: A command replaces the relief's only if it keeps this much more clearance (m): no switching on rounding.
ESCAPE_HYSTERESIS = 0.005


@_kernel_inline
def _disc_clearance(dx, dy, rho, travelled, known, drift_x, drift_y, spread):
    """One disc's clearance from a point at ``(dx, dy)`` from its centre (see :func:`predicted_clearance`)."""
    d = math.hypot(dx, dy) - rho
    d -= travelled
    if known:
        d = max(d, math.hypot(dx + drift_x, dy + drift_y) - rho - spread)
    return d


@_kernel
def predicted_clearance(v_command, omega_command, v, omega, best, sectors, per_disc, look_ahead, rear, rho,
                        rho_rear, two_discs, speed, tau, horizon, mover_vx, mover_vy, mover_error):
    """The least clearance from the moving points (``best[k, 3] > 0``) over ``(0, horizon]`` of the
    robot holding ``(v_command, omega_command)`` from its velocity ``(v, omega)`` through a first-order
    lag ``tau`` (unicycle, Euler steps), with ``q`` a point now in the base frame and ``c(t)`` a disc's
    centre: ``|q - c(t)| - rho - speed * t`` (the point anywhere within ``speed * t`` of where it is),
    or, when the movers' velocity ``(mover_vx, mover_vy)`` is known (not NaN) to within ``mover_error``,
    the larger of that and ``|q + (mover_vx, mover_vy) t - c(t)| - rho - mover_error * t``: the point
    is in both discs, so its clearance is at least either's. ``inf``: no moving point."""
    dt = horizon / ESCAPE_STEPS
    decay = math.exp(-dt / tau) if tau > 0.0 else 0.0
    known = mover_vx == mover_vx and mover_vy == mover_vy and mover_error < np.inf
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
        t = step * dt
        travelled = speed * step * dt
        drift_x = mover_vx * t
        drift_y = mover_vy * t
        spread = mover_error * t
        for k in range(sectors):
            if best[k, 0] == np.inf or not best[k, 3] > 0.0:
                continue
            qx = best[k, 1] + (look_ahead if k < per_disc else rear)
            qy = best[k, 2]
            d = _disc_clearance(qx - x - c * look_ahead, qy - y - s * look_ahead, rho, travelled, known, drift_x,
                                drift_y, spread)
            if two_discs:
                d = min(d, _disc_clearance(qx - x - c * rear, qy - y - s * rear, rho_rear, travelled, known, drift_x,
                                           drift_y, spread))
            if d < worst:
                worst = d
    return worst


@_kernel_inline
def escape(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual, fwork, iwork, relieved, floor):
    """Getting out of a moving obstacle's way: a grid of nominal commands, each projected onto the
    rows, scored by the clearance from the moving points it keeps over ``escape_horizon``.

    - ``relieved`` (no command kept every margin; ``u`` is the relief's, at ``floor``): the trials
      keep the static points' rows and the moving points' rows with margin to spare, the short ones
      off; the one that keeps the most clearance, unless ``u`` keeps within ``ESCAPE_HYSTERESIS`` of it.
    - not ``relieved`` (every row holds): only when ``u``'s clearance is below 0 (a moving point would
      reach the robot). The trials keep every row; the one nearest the nominal whose clearance is not
      below 0, else the one that keeps the most.

    Returns whether it changed ``u`` (``u``, ``slack``, ``dual`` and the rows are then that command's;
    else as they came)."""
    horizon = config[CONFIG_ESCAPE_HORIZON]
    speed = config[CONFIG_OBSTACLE_SPEED]
    if not (horizon > 0.0 and speed > 0.0 and any_moving(best, sectors)):
        return False
    discs = int(config[CONFIG_DISCS])
    per_disc = sectors // discs
    l, rear = config[CONFIG_LOOK_AHEAD], config[CONFIG_REAR]
    rho, rho_rear = config[CONFIG_RHO], config[CONFIG_RHO_REAR]
    tau = config[CONFIG_TAU_MAX]
    v, omega = velocity[0], velocity[1]
    mover_vx, mover_vy = config[CONFIG_MOVER_VELOCITY], config[CONFIG_MOVER_VELOCITY + 1]
    mover_error = config[CONFIG_MOVER_ERROR]
    now = predicted_clearance(u[0], u[1], v, omega, best, sectors, per_disc, l, rear, rho, rho_rear,
                              discs == 2, speed, tau, horizon, mover_vx, mover_vy, mover_error)
    if now >= 0.0 and not relieved:
        return False
    if relieved:
        build_rows(best, sectors, velocity, config, G, h)
        drop_short_moving(best, sectors, h)
    scale = config[CONFIG_OMEGA_SCALE]
    v_nom, omega_nom = u_nom[0], u_nom[1]
    v_lo, v_hi, omega_hi = lb[0], ub[0], ub[1]
    most = now + ESCAPE_HYSTERESIS
    nearest = np.inf  # the squared distance to the nominal of the nearest trial with clearance >= 0
    chosen = False
    v_chosen, omega_chosen = v_nom, omega_nom
    for i in range(ESCAPE_SPEEDS):
        for j in range(ESCAPE_TURNS):
            u_nom[0] = v_lo + (v_hi - v_lo) * i / (ESCAPE_SPEEDS - 1)
            u_nom[1] = omega_hi * (2.0 * j / (ESCAPE_TURNS - 1) - 1.0)
            if project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True) != OPTIMAL:
                continue
            score = predicted_clearance(u[0], u[1], v, omega, best, sectors, per_disc, l, rear, rho, rho_rear,
                                        discs == 2, speed, tau, horizon, mover_vx, mover_vy, mover_error)
            if score >= 0.0 and not relieved:
                distance = (u[0] - v_nom) ** 2 + (scale * (u[1] - omega_nom)) ** 2
                if distance < nearest:
                    nearest = distance
                    chosen = True
                    v_chosen, omega_chosen = u_nom[0], u_nom[1]
            elif nearest == np.inf and score > most:
                most = score
                chosen = True
                v_chosen, omega_chosen = u_nom[0], u_nom[1]
    if relieved and not chosen:  # the relief's rows again
        build_rows(best, sectors, velocity, config, G, h)
        floor_moving(best, sectors, h, floor)
    # the chosen command's projection again (or the one that came): u, slack and dual of one command
    u_nom[0], u_nom[1] = v_chosen, omega_chosen
    project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True)
    u_nom[0], u_nom[1] = v_nom, omega_nom
    return chosen
