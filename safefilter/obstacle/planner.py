"""The study's navigation stand-in: a grid A* path on the known static map and pure pursuit along it.

It plays nav2's planner and controller: the path keeps ``inflation`` from the static
obstacles; moving obstacles and the footprint's corners are the safety layer's business.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from safefilter.obstacle.world import World

RESOLUTION = 0.05


def plan(world: World, start, goal, inflation: float = 0.4, size=(6.0, 4.0), seen=None) -> np.ndarray | None:
    """A path ``(n, 2)`` from ``start`` to ``goal`` through cells at least ``inflation`` from a wall (and from
    the points ``seen``, ``(k, 2)`` in the world: the obstacles a scan showed, as nav2's obstacle layer), or None."""
    nx, ny = int(round(size[0] / RESOLUTION)), int(round(size[1] / RESOLUTION))
    occupied = np.zeros((nx, ny), dtype=bool)
    if seen is not None and len(seen):
        cells = np.floor(np.asarray(seen) / RESOLUTION).astype(int)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        occupied[cells[inside, 0], cells[inside, 1]] = True
    for x1, y1, x2, y2 in world.segments:
        steps = int(math.hypot(x2 - x1, y2 - y1) / (RESOLUTION / 2)) + 2
        xs = np.clip((np.linspace(x1, x2, steps) / RESOLUTION).astype(int), 0, nx - 1)
        ys = np.clip((np.linspace(y1, y2, steps) / RESOLUTION).astype(int), 0, ny - 1)
        occupied[xs, ys] = True
    free = distance_transform_edt(~occupied) * RESOLUTION > inflation

    def cell(point):
        return (min(max(int(point[0] / RESOLUTION), 0), nx - 1), min(max(int(point[1] / RESOLUTION), 0), ny - 1))

    source, target = cell(start), cell(goal)
    if not free[target]:
        return None
    if not free[source]:  # starting close to something seen: leave it by the nearest free cell
        options = np.argwhere(free)
        if not len(options):
            return None
        source = tuple(options[int(np.argmin(np.hypot(*(options - source).T)))])
    moves = [(dx, dy, math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    cost = {source: 0.0}
    parent = {source: None}
    frontier = [(0.0, source)]
    while frontier:
        _, current = heapq.heappop(frontier)
        if current == target:
            break
        for dx, dy, step in moves:
            nxt = (current[0] + dx, current[1] + dy)
            if not (0 <= nxt[0] < nx and 0 <= nxt[1] < ny) or not free[nxt]:
                continue
            new = cost[current] + step
            if new < cost.get(nxt, math.inf):
                cost[nxt], parent[nxt] = new, current
                heapq.heappush(frontier, (new + math.hypot(target[0] - nxt[0], target[1] - nxt[1]), nxt))
    if target not in parent:
        return None
    path, node = [], target
    while node is not None:
        path.append(((node[0] + 0.5) * RESOLUTION, (node[1] + 0.5) * RESOLUTION))
        node = parent[node]
    return np.array(path[::-1])


class PurePursuit:
    """Heading control towards the path point ``look_ahead`` ahead of the nearest one."""

    def __init__(self, path: np.ndarray, v_max: float, omega_max: float, look_ahead: float = 0.4):
        self.path, self.v_max, self.omega_max, self.look_ahead = path, v_max, omega_max, look_ahead
        self._index = 0

    def __call__(self, x, y, theta):
        distances = np.hypot(self.path[:, 0] - x, self.path[:, 1] - y)
        window = slice(self._index, min(self._index + 40, len(self.path)))
        self._index += int(np.argmin(distances[window]))
        ahead = self._index
        while ahead < len(self.path) - 1 and distances[ahead] < self.look_ahead:
            ahead += 1
        tx, ty = self.path[ahead]
        error = math.atan2(math.sin(math.atan2(ty - y, tx - x) - theta), math.cos(math.atan2(ty - y, tx - x) - theta))
        omega = float(np.clip(2.5 * error, -self.omega_max, self.omega_max))
        v = self.v_max * max(math.cos(error), 0.0) ** 2 if abs(error) < 1.0 else 0.0
        return (v, omega)
