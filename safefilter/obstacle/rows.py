"""The rows and their projection: one row per reduced point
``c * [n_x, l * n_y] @ u <= r - rho - (delta - relief) - extra - tau_max * max(n . w, 0)``, the moving
points' rows floored or dropped for the relief and the escape, and the projection in the metric
``omega_scale`` (:func:`safefilter.core.kernels.project_into`). docs/design.md, section 11.
"""

from __future__ import annotations

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core.kernels import project_feasible_planar_into, project_into
from safefilter.obstacle.layout import (CONFIG_C, CONFIG_DELTA, CONFIG_DISCS, CONFIG_LOOK_AHEAD, CONFIG_REAR, CONFIG_RELIEF,
                                        CONFIG_RHO, CONFIG_RHO_REAR, CONFIG_TAU_MAX)


@_kernel
def build_rows(best, sectors, velocity, config, G, h):
    """One row per non-empty sector (docs/design.md): ``c * [n_x, l*n_y] @ u <= r - rho - (delta - relief_k)
    - tau_max * max(n_x v + l n_y omega, 0)`` with ``(v, omega) = velocity`` measured and ``relief_k``
    the sector's (narrower sectors need less of delta's sector term); returns the row count."""
    delta = config[CONFIG_DELTA]
    c = config[CONFIG_C]
    tau = config[CONFIG_TAU_MAX]
    per_disc = sectors // int(config[CONFIG_DISCS])
    rows = 0
    for k in range(sectors):
        # the front point (the look-ahead point) or the rear one: its x in the base frame and its disc
        if k < per_disc:
            l = config[CONFIG_LOOK_AHEAD]
            rho = config[CONFIG_RHO]
            relief = config[CONFIG_RELIEF + k]
        else:
            l = config[CONFIG_REAR]
            rho = config[CONFIG_RHO_REAR]
            relief = config[CONFIG_RELIEF + k - per_disc]
        r = best[k, 0]
        if r == np.inf:
            continue
        if r > 0.0:
            nx = best[k, 1] / r
            ny = best[k, 2] / r
        else:  # on the look-ahead point itself: any direction; straight ahead
            nx = 1.0
            ny = 0.0
        gx = nx
        gy = l * ny
        approach = gx * velocity[0] + gy * velocity[1]
        if approach < 0.0:
            approach = 0.0
        G[rows, 0] = c * gx
        G[rows, 1] = c * gy
        h[rows] = r - rho - (delta - relief) - best[k, 3] - tau * approach
        rows += 1
    return rows


@_kernel_inline
def floor_moving(best, sectors, h, floor):
    """``h = max(h, floor)`` in the rows (in :func:`build_rows`' order) of moving points
    (``floor <= 0``): a row short of its margin by more than ``-floor`` asks only that much; no row
    is loosened beyond its own margin. Returns the largest shortfall ``-h`` of those rows before
    (0 when none falls short)."""
    row = 0
    worst = 0.0
    for k in range(sectors):
        if best[k, 0] == np.inf:
            continue
        if best[k, 3] > 0.0:
            if -h[row] > worst:
                worst = -h[row]
            if h[row] < floor:
                h[row] = floor
        row += 1
    return worst


@_kernel_inline
def drop_short_moving(best, sectors, h):
    """The rows (in :func:`build_rows`' order) of moving points short of their margin: off
    (``h = inf``); the others, static or with margin to spare, stay."""
    row = 0
    for k in range(sectors):
        if best[k, 0] == np.inf:
            continue
        if best[k, 3] > 0.0 and h[row] < 0.0:
            h[row] = np.inf
        row += 1


@_kernel_inline
def any_moving(best, sectors):
    """Whether a sector's point is a moving one (a pass over the sectors: the clearance is ten)."""
    for k in range(sectors):
        if best[k, 0] != np.inf and best[k, 3] > 0.0:
            return True
    return False


@_kernel_inline
def project_scaled(u_nom, lb, ub, G, h, rows, u, slack, dual, fwork, iwork, scale, feasible_only=False):
    """The projection in the metric ``(v - v_nom)^2 + (scale*(omega - omega_nom))^2``: the Euclidean
    one of ``z = (v, scale*omega)``, whose rows are ``G`` with the omega column over ``scale``. The
    rows are the same set, so the command meets them as before; ``u_nom`` and ``G`` are given back
    as they came (``G``'s omega column to rounding). ``feasible_only``: where the rows have no common
    point, RELAXED without the least-violating command (``project_feasible_planar_into``; the same
    OPTIMAL answers): the least violation of 64 rows costs milliseconds, and a RELAXED tick needs it
    only when the relief cannot be used."""
    omega_nom = u_nom[1]
    u_nom[1] = omega_nom * scale
    lb[1] *= scale
    ub[1] *= scale
    for j in range(rows):
        G[j, 1] /= scale
    if feasible_only:
        status = project_feasible_planar_into(u_nom, lb, ub, G[:rows], h[:rows], u, slack[:rows], dual[:rows + 2],
                                              fwork, iwork)
    else:
        status = project_into(u_nom, lb, ub, G[:rows], h[:rows], u, slack[:rows], dual[:rows + 2], fwork, iwork)
    for j in range(rows):
        G[j, 1] *= scale
    u_nom[1] = omega_nom
    lb[1] /= scale
    ub[1] /= scale
    u[1] /= scale
    return status
