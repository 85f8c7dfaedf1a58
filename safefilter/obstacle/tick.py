"""The obstacle filter's compiled tick: scan to rows to command (docs/design.md, "The planar obstacle filter").

``tick`` reduces the scan (:mod:`.reduction`), writes the rows (:mod:`.rows`), projects the
nominal onto them, and where no command keeps every margin relieves the moving points' rows; the
escape (:mod:`.escape`) may then choose another command. Nothing allocates; nothing raises: bad data
is a status. The arrays' layout: :mod:`.layout`.
"""

from __future__ import annotations

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core.kernels import INVALID_INPUT, M_MAX, OPTIMAL, RELAXED
from safefilter.obstacle.escape import escape
from safefilter.obstacle.layout import (CONFIG_MAX_INVALID, CONFIG_OMEGA_MAX, CONFIG_OMEGA_SCALE, CONFIG_SECTORS,
                                        CONFIG_SIZE, CONFIG_V_MAX, CONFIG_V_MIN, INFO_INVALID, INFO_MOVERS, INFO_POINTS,
                                        INFO_REASON, INFO_ROWS, INFO_SIZE, REASON_COMMAND, REASON_NONE, REASON_SCAN,
                                        REASON_SIZES)
from safefilter.obstacle.reduction import reduce_scan
from safefilter.obstacle.rows import build_rows, floor_moving, project_scaled


#: Bisection steps for the least relief of the moving points' rows (RELAXED ticks only).
RELIEF_STEPS = 12


@_kernel_inline
def _relieve_moving(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual, fwork, iwork):
    """No command keeps every margin: the least relief of the moving points' rows with which the
    static points' rows are kept. The short rows of moving points get ``h = max(h, floor)``, the
    lowest ``floor <= 0`` that makes the rows feasible, found by bisection (``floor = 0``: each only
    forbids closing in); the command of that relief. A row is never loosened beyond its margin, so a
    static point taken for a moving one (near a mover) keeps its own. Returns the status (``RELAXED``
    also when the static rows alone cannot be kept; :data:`ESCAPED` when :func:`.escape.escape` then chose
    another command) or -1 when no moving point's row is short."""
    scale = config[CONFIG_OMEGA_SCALE]
    top = floor_moving(best, sectors, h, 0.0)
    if top <= 0.0:
        return -1  # no moving point's row was short: h is as it was
    status = project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True)
    if status != OPTIMAL:
        # the static points' margins cannot be kept either: their least violation
        return project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale)
    lo, hi = -top, 0.0  # infeasible, feasible
    at_hi = True  # the rows and the command are those of the floor hi
    for _ in range(RELIEF_STEPS):
        mid = 0.5 * (lo + hi)
        build_rows(best, sectors, velocity, config, G, h)
        floor_moving(best, sectors, h, mid)
        at_hi = project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, True) == OPTIMAL
        if at_hi:
            hi = mid
        else:
            lo = mid
    if not at_hi:  # the last step was infeasible: back to the floor hi
        build_rows(best, sectors, velocity, config, G, h)
        floor_moving(best, sectors, h, hi)
        status = project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale)
    if status == OPTIMAL and escape(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual,
                                     fwork, iwork, True, hi):
        return ESCAPED
    return RELAXED if status == OPTIMAL else status


#: :func:`_relieve_moving`'s answer when the escape chose the command (the tick's status is RELAXED).
ESCAPED = 100


@_kernel
def _stop(config, u):
    u[0] = 0.0
    u[1] = 0.0
    if config[CONFIG_V_MIN] > 0.0:
        u[0] = config[CONFIG_V_MIN]
    if config[CONFIG_V_MAX] < 0.0:
        u[0] = config[CONFIG_V_MAX]


@_kernel
def tick(u_nom, velocity, ranges, beams, range_min, range_max, motion, config, lb, ub,
         best, G, h, u, slack, dual, fwork, iwork, info, extra):
    """Scan to rows to command: the status (OPTIMAL / RELAXED / INVALID_INPUT), ``u`` written,
    ``info`` (``INFO_*``) filled. ``lb, ub`` (2,) are the box (written here from ``config``).

    Bad data never raises: non-finite commands, velocity, motion or scan description, too
    many invalid beams, or inconsistent sizes give ``INVALID_INPUT`` and the stop (with
    ``info[INFO_REASON]``)."""
    info[INFO_ROWS] = 0
    info[INFO_INVALID] = 0
    info[INFO_POINTS] = 0
    info[INFO_REASON] = REASON_NONE
    sectors = int(config[CONFIG_SECTORS]) if config.shape[0] >= CONFIG_SIZE else 0
    if (config.shape[0] < CONFIG_SIZE or u.shape[0] != 2 or u_nom.shape[0] != 2 or velocity.shape[0] != 2
            or motion.shape[0] != 3 or beams.shape[0] != ranges.shape[0] or beams.shape[1] != 2
            or extra.shape[0] != ranges.shape[0]
            or sectors < 1 or sectors > M_MAX or best.shape[0] < sectors or best.shape[1] < 4 or G.shape[0] < sectors
            or h.shape[0] < sectors or slack.shape[0] < sectors or dual.shape[0] < sectors + 2
            or lb.shape[0] != 2 or ub.shape[0] != 2 or info.shape[0] < INFO_SIZE):
        info[INFO_REASON] = REASON_SIZES
        if u.shape[0] == 2 and config.shape[0] >= CONFIG_SIZE:
            _stop(config, u)
        return INVALID_INPUT
    info[INFO_MOVERS] = 0
    finite = np.isfinite(u_nom[0]) and np.isfinite(u_nom[1]) and np.isfinite(velocity[0]) and np.isfinite(velocity[1])
    if not finite:
        info[INFO_REASON] = REASON_COMMAND
        _stop(config, u)
        return INVALID_INPUT
    if not (np.isfinite(motion[0]) and np.isfinite(motion[1]) and np.isfinite(motion[2])
            and np.isfinite(range_min) and range_max == range_max and range_min >= 0.0):
        info[INFO_REASON] = REASON_SCAN
        _stop(config, u)
        return INVALID_INPUT
    reduce_scan(ranges, beams, range_min, range_max, motion, config, best, info, extra)
    count = ranges.shape[0]
    if count == 0 or info[INFO_INVALID] > config[CONFIG_MAX_INVALID] * count:
        info[INFO_REASON] = REASON_SCAN
        _stop(config, u)
        return INVALID_INPUT
    rows = build_rows(best, sectors, velocity, config, G, h)
    info[INFO_ROWS] = rows
    lb[0] = config[CONFIG_V_MIN]
    ub[0] = config[CONFIG_V_MAX]
    lb[1] = -config[CONFIG_OMEGA_MAX]
    ub[1] = config[CONFIG_OMEGA_MAX]
    # the rows' common point if there is one; the least violation only if the relief below cannot be used
    status = project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, config[CONFIG_OMEGA_SCALE],
                             True)
    if status == OPTIMAL:
        if escape(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual, fwork, iwork, False, 0.0):
            info[INFO_MOVERS] = 3
    elif status == RELAXED:
        # No command keeps every margin. The least-violating one may trade a static obstacle's
        # margin for a moving one's (back into a wall, away from a disc): never. The moving
        # points' rows give up the least they must for the static ones to hold (section 11).
        relieved = _relieve_moving(u_nom, lb, ub, best, sectors, velocity, config, G, h, rows, u, slack, dual,
                                   fwork, iwork)
        if relieved >= 0:
            info[INFO_MOVERS] = 1
            if relieved == ESCAPED:
                info[INFO_MOVERS] = 2
                relieved = RELAXED
            status = relieved
        else:  # no moving point's row falls short: the least-violating command of all rows
            status = project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork,
                                     config[CONFIG_OMEGA_SCALE])
    if status == INVALID_INPUT:
        info[INFO_REASON] = REASON_COMMAND
        _stop(config, u)
    return status
