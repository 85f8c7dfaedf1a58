"""Compiled geometry of the emulator: the lidar's ray cast and the footprint's collision test (:mod:`.world`)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def ray_cast(ox, oy, angles, segments, discs, max_range, out):
    """``out[i]``: the distance from ``(ox, oy)`` along ``angles[i]`` to the nearest segment
    (``segments`` (k, 4)) or disc (``discs`` (d, 3): x, y, radius); ``inf`` beyond ``max_range``."""
    for i in range(angles.shape[0]):
        dx = np.cos(angles[i])
        dy = np.sin(angles[i])
        best = np.inf
        for j in range(segments.shape[0]):
            ax = segments[j, 0]
            ay = segments[j, 1]
            ex = segments[j, 2] - ax
            ey = segments[j, 3] - ay
            denom = dx * ey - dy * ex
            if abs(denom) < 1e-12:
                continue
            wx = ax - ox
            wy = ay - oy
            t = (wx * ey - wy * ex) / denom
            s = (wx * dy - wy * dx) / denom
            if t > 0.0 and 0.0 <= s <= 1.0 and t < best:
                best = t
        for j in range(discs.shape[0]):
            fx = ox - discs[j, 0]
            fy = oy - discs[j, 1]
            b = dx * fx + dy * fy
            q = fx * fx + fy * fy - discs[j, 2] * discs[j, 2]
            root = b * b - q
            if root >= 0.0:
                t = -b - np.sqrt(root)
                if 0.0 < t < best:
                    best = t
        out[i] = best if best <= max_range else np.inf


@njit(cache=True, nogil=True)
def _segments_touch(ax, ay, bx, by, cx, cy, dx, dy):
    d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    return d1 * d2 <= 0.0 and d3 * d4 <= 0.0


@njit(cache=True, nogil=True)
def _inside(xs, ys, count, x, y):
    inside = False
    for i in range(count):
        j = (i + 1) % count
        if (ys[i] > y) != (ys[j] > y):
            if x < xs[i] + (y - ys[i]) * (xs[j] - xs[i]) / (ys[j] - ys[i]):
                inside = not inside
    return inside


@njit(cache=True, nogil=True)
def collides(outline, poses, segments, disc_centers, radii):
    """Whether the polygon ``outline`` (k, 2) placed at any pose ``(p, 3)`` touches a segment or
    a disc (``disc_centers`` (p, d, 2): the discs at each pose's time): edges crossing, a segment's
    end inside the footprint, or a disc nearer than its radius to an edge (or its centre inside)."""
    k = outline.shape[0]
    xs = np.empty(k)
    ys = np.empty(k)
    for p in range(poses.shape[0]):
        c = np.cos(poses[p, 2])
        s = np.sin(poses[p, 2])
        for i in range(k):
            xs[i] = poses[p, 0] + c * outline[i, 0] - s * outline[i, 1]
            ys[i] = poses[p, 1] + s * outline[i, 0] + c * outline[i, 1]
        for j in range(segments.shape[0]):
            ax, ay, bx, by = segments[j, 0], segments[j, 1], segments[j, 2], segments[j, 3]
            for i in range(k):
                n = (i + 1) % k
                if _segments_touch(xs[i], ys[i], xs[n], ys[n], ax, ay, bx, by):
                    return True
            if _inside(xs, ys, k, ax, ay):
                return True
        for j in range(radii.shape[0]):
            cx = disc_centers[p, j, 0]
            cy = disc_centers[p, j, 1]
            if _inside(xs, ys, k, cx, cy):
                return True
            r2 = radii[j] * radii[j]
            for i in range(k):
                n = (i + 1) % k
                ex = xs[n] - xs[i]
                ey = ys[n] - ys[i]
                length2 = ex * ex + ey * ey
                t = ((cx - xs[i]) * ex + (cy - ys[i]) * ey) / length2 if length2 > 0.0 else 0.0
                t = min(max(t, 0.0), 1.0)
                qx = xs[i] + t * ex - cx
                qy = ys[i] + t * ey - cy
                if qx * qx + qy * qy <= r2:
                    return True
    return False
