"""The scan reduction: a scan to at most ``sectors`` points, the nearest to the look-ahead point per
sector of directions around it (with two discs, ``sectors / 2`` around each of the two points).
Compiled; nothing allocates; bad beams are counted, never raised. docs/design.md, section 11.
"""

from __future__ import annotations

import numpy as np

from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.obstacle.layout import (CONFIG_CUTOFF, CONFIG_DISCS, CONFIG_LOOK_AHEAD, CONFIG_MOVING_CUTOFF, CONFIG_REAR,
                                        CONFIG_SECTORS, CONFIG_SENSOR_X, CONFIG_SENSOR_Y, INFO_INVALID, INFO_POINTS)


@_kernel_inline
def _sector(dx, dy, sectors):
    """The sector of direction ``(dx, dy)``: a pseudo-angle in [0, 4) (no trigonometry; monotone in
    the angle), ``sectors / 4`` per quadrant."""
    ax = abs(dx)
    ay = abs(dy)
    total = ax + ay
    if total == 0.0:
        return 0
    t = ay / total
    if dx >= 0.0:
        p = t if dy >= 0.0 else 4.0 - t
    else:
        p = 2.0 - t if dy >= 0.0 else 2.0 + t
    k = int(p * (sectors * 0.25))
    if k >= sectors:
        k = sectors - 1
    return k


@_kernel_inline
def _keep(best, k, d2, dx, dy, e):
    """Keep ``(dx, dy)`` in sector ``k`` if it is nearer, by ``r - e``: the key ``(r - e) |r - e|`` is monotone in
    ``r - e`` and is ``r^2`` itself when ``e = 0`` (no square root per beam)."""
    if e == 0.0:
        key = d2
    else:
        key = np.sqrt(d2) - e
        key = key * abs(key)
    if key < best[k, 0]:
        best[k, 0] = key
        best[k, 1] = dx
        best[k, 2] = dy
        best[k, 3] = e


@_kernel_inline
def _reduce_one(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox, oy, cutoff2, moving_cutoff2, sectors,
                best, extra):
    """One disc: each beam's point relative to the look-ahead point ``(ox, oy)`` is the sensor's origin there."""
    invalid = 0
    points = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if r != r or r < range_min:
            if r == -np.inf:
                r = range_min
            else:
                invalid += 1
                continue
        if r > range_max:
            continue
        # the beam's point, rotated into the base frame now, relative to the look-ahead point
        bx = r * beams[i, 0]
        by = r * beams[i, 1]
        dx = cos_yaw * bx + sin_yaw * by + ox
        dy = -sin_yaw * bx + cos_yaw * by + oy
        d2 = dx * dx + dy * dy
        if d2 > moving_cutoff2 or (d2 > cutoff2 and not extra[i] > 0.0):  # moving_cutoff >= cutoff
            continue
        points += 1
        _keep(best, _sector(dx, dy, sectors), d2, dx, dy, extra[i])
    return invalid, points


@_kernel_inline
def _reduce_two(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox, ox_rear, oy, cutoff2, moving_cutoff2,
                per_disc, best, extra):
    """Two discs: sectors ``[0, per_disc)`` around the look-ahead point, ``[per_disc, 2 per_disc)`` around the rear one."""
    # the beam's checks are _reduce_one's, written out: as an inlined helper returning a flag range the
    # reduction of 720 beams measured slower (1.2-1.8 us against 2.0-2.2, bench_obstacle.py -k reduce)
    invalid = 0
    points = 0
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if r != r or r < range_min:
            if r == -np.inf:
                r = range_min
            else:
                invalid += 1
                continue
        if r > range_max:
            continue
        bx = r * beams[i, 0]
        by = r * beams[i, 1]
        rx = cos_yaw * bx + sin_yaw * by
        dy = -sin_yaw * bx + cos_yaw * by + oy
        dx = rx + ox
        d2 = dx * dx + dy * dy
        near = False
        if d2 <= cutoff2 or (d2 <= moving_cutoff2 and extra[i] > 0.0):  # moving_cutoff >= cutoff
            near = True
            _keep(best, _sector(dx, dy, per_disc), d2, dx, dy, extra[i])
        dx = rx + ox_rear
        d2 = dx * dx + dy * dy
        if d2 <= cutoff2 or (d2 <= moving_cutoff2 and extra[i] > 0.0):
            near = True
            _keep(best, _sector(dx, dy, per_disc) + per_disc, d2, dx, dy, extra[i])
        points += near
    return invalid, points


@_kernel
def reduce_scan(ranges, beams, range_min, range_max, motion, config, best, info, extra):
    """The nearest point to the look-ahead point per sector; returns the sector count used.

    ``extra`` (count,): each beam's margin beyond ``delta`` (a moving point's, from
    :mod:`safefilter.obstacle.moving`; zeros: every point has ``delta``). "Nearest" is then the
    least ``r - extra`` (docs/design.md, section 11: the point moved ``extra`` toward the
    look-ahead point, the same sector); ``best[k, 3]`` keeps the chosen point's extra.

    ``ranges`` (count,), ``beams`` (count, 2) from :func:`beam_table`; ``motion = (dx, dy, dyaw)``:
    the base's pose now in the base frame of the scan's time (odometry), so the points are
    moved to now. ``best[k] = (r, d_x, d_y, extra)``, ``r = inf`` for an empty sector. NaN ranges and
    ranges below ``range_min`` are invalid (counted in ``info[INFO_INVALID]``); ``+inf`` and ranges
    above ``range_max`` are no return; ``-inf`` is an object nearer than ``range_min`` (REP 117).
    """
    sectors = int(config[CONFIG_SECTORS])
    for k in range(sectors):
        best[k, 0] = np.inf
    discs = int(config[CONFIG_DISCS])
    per_disc = sectors // discs
    l = config[CONFIG_LOOK_AHEAD]
    sx = config[CONFIG_SENSOR_X]
    sy = config[CONFIG_SENSOR_Y]
    cutoff2 = config[CONFIG_CUTOFF] * config[CONFIG_CUTOFF]
    moving_cutoff2 = config[CONFIG_MOVING_CUTOFF] * config[CONFIG_MOVING_CUTOFF]
    cos_yaw = np.cos(motion[2])
    sin_yaw = np.sin(motion[2])
    # the sensor's origin now, in the scan-time base frame, relative to the look-ahead point (and to the rear one)
    ox = cos_yaw * (sx - motion[0]) + sin_yaw * (sy - motion[1])
    oy = -sin_yaw * (sx - motion[0]) + cos_yaw * (sy - motion[1])
    ox_rear = ox - config[CONFIG_REAR]
    if discs == 1:
        invalid, points = _reduce_one(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox - l, oy, cutoff2,
                                      moving_cutoff2, sectors, best, extra)
    else:
        invalid, points = _reduce_two(ranges, beams, range_min, range_max, cos_yaw, sin_yaw, ox - l, ox_rear, oy,
                                      cutoff2, moving_cutoff2, per_disc, best, extra)
    for k in range(sectors):
        if best[k, 0] < np.inf:
            best[k, 0] = np.sqrt(best[k, 1] * best[k, 1] + best[k, 2] * best[k, 2])
    info[INFO_INVALID] = invalid
    info[INFO_POINTS] = points
    return sectors
