"""A 2-D world of obstacles for the emulator: walls, boxes, discs (one may move), from YAML (docs/obstacle.md).

::

    walls: [[x1, y1, x2, y2], ...]           # segments (m)
    boxes: [{center: [x, y], size: [w, h], yaw: 0.0}, ...]
    discs: [{center: [x, y], radius: r, to: [x, y], speed: s}, ...]   # to/speed: moves back and forth
    start: [x, y, theta]
    goal: [x, y]

:meth:`World.ray_cast` is a vectorised lidar; :meth:`World.collides` tests the true footprint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from safefilter.obstacle import geometry


@dataclass
class Disc:
    center: np.ndarray
    radius: float
    to: np.ndarray | None = None
    speed: float = 0.0

    def position(self, time: float) -> np.ndarray:
        if self.to is None or self.speed <= 0.0:
            return self.center
        span = self.to - self.center
        length = float(np.hypot(*span))
        if length == 0.0:
            return self.center
        travelled = (self.speed * time) % (2.0 * length)
        fraction = travelled / length if travelled <= length else 2.0 - travelled / length
        return self.center + fraction * span


@dataclass
class World:
    segments: np.ndarray  # (k, 4): x1, y1, x2, y2
    discs: list = field(default_factory=list)
    start: tuple = (0.0, 0.0, 0.0)
    goal: tuple | None = None
    kind: str = ""  #: what random_world drew (clutter, corridor, doorway, moving); "" from YAML

    @classmethod
    def from_dict(cls, data: dict) -> "World":
        segments = [list(map(float, wall)) for wall in data.get("walls", [])]
        for index, wall in enumerate(segments):
            if len(wall) != 4 or not np.all(np.isfinite(wall)):
                raise ValueError(f"walls[{index}] must be [x1, y1, x2, y2] (finite), got {wall!r}")
        for index, box in enumerate(data.get("boxes", [])):
            try:
                cx, cy = map(float, box["center"])
                w, h = map(float, box["size"])
                yaw = float(box.get("yaw", 0.0))
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"boxes[{index}] needs center [x, y], size [w, h] and an optional yaw, got {box!r}") from None
            if not (w > 0.0 and h > 0.0):
                raise ValueError(f"boxes[{index}].size must be positive, got {box['size']!r}")
            corners = np.array([[w, h], [-w, h], [-w, -h], [w, -h]]) / 2.0
            rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
            corners = corners @ rotation.T + [cx, cy]
            for i in range(4):
                segments.append([*corners[i], *corners[(i + 1) % 4]])
        discs = []
        for index, disc in enumerate(data.get("discs", [])):
            try:
                center = np.array(disc["center"], dtype=float)
                radius = float(disc["radius"])
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"discs[{index}] needs center [x, y] and radius, got {disc!r}") from None
            if not radius > 0.0:
                raise ValueError(f"discs[{index}].radius must be > 0, got {radius!r}")
            to = np.array(disc["to"], dtype=float) if "to" in disc else None
            discs.append(Disc(center, radius, to, float(disc.get("speed", 0.0))))
        start = tuple(map(float, data.get("start", (0.0, 0.0, 0.0))))
        goal = tuple(map(float, data["goal"])) if data.get("goal") is not None else None
        return cls(np.ascontiguousarray(np.array(segments, dtype=float).reshape(-1, 4)), discs, start, goal)

    @classmethod
    def from_yaml(cls, path) -> "World":
        import yaml

        with open(path) as stream:
            return cls.from_dict(yaml.safe_load(stream) or {})

    @property
    def moving(self) -> bool:
        return any(disc.to is not None and disc.speed > 0.0 for disc in self.discs)

    def _discs_at(self, time: float) -> np.ndarray:
        return np.array([[*disc.position(time), disc.radius] for disc in self.discs], dtype=float).reshape(-1, 3)

    def ray_cast(self, origin, angles, time: float = 0.0, max_range: float = 12.0) -> np.ndarray:
        """The distance from ``origin`` along each world angle to the nearest obstacle (``inf``: none within max_range)."""
        out = np.empty(len(angles))
        geometry.ray_cast(float(origin[0]), float(origin[1]), np.ascontiguousarray(angles, dtype=float),
                          self.segments, self._discs_at(time), float(max_range), out)
        return out

    def collides(self, outline: np.ndarray, poses: np.ndarray, time=0.0, moving: bool = True) -> bool:
        """Whether the footprint ``outline`` (k, 2, base frame) at any pose of ``poses`` (p, 3) touches an obstacle.

        ``time``: a scalar or one time per pose (moving discs); ``moving=False``: the static obstacles only."""
        poses = np.ascontiguousarray(np.atleast_2d(poses), dtype=float)
        times = np.broadcast_to(np.asarray(time, dtype=float), (len(poses),))
        discs = self.discs if moving else [disc for disc in self.discs if disc.to is None or disc.speed <= 0.0]
        centers = np.array([[disc.position(t) for disc in discs] for t in times], dtype=float)
        centers = centers.reshape(len(poses), len(discs), 2)
        radii = np.array([disc.radius for disc in discs], dtype=float)
        return bool(geometry.collides(np.ascontiguousarray(outline, dtype=float), poses, self.segments, centers, radii))


#: The thickness of a random world's inner walls (m). A wall of none, seen end-on, falls between the beams of
#: any scan (docs/design.md, "Scan conventions": the guarantee covers objects wider than the beam spacing).
WALL_THICKNESS = 0.1


def random_world(rng: np.random.Generator, kind: str | None = None) -> World:
    """A random world in a 6 m x 4 m room: clutter (boxes), a corridor, a doorway, or a moving disc,
    with a start on the left and a goal on the right. The corridor's and the doorway's walls are
    boxes ``WALL_THICKNESS`` thick (the corridor's outside its width)."""
    kinds = ("clutter", "corridor", "doorway", "moving")
    kind = kind or kinds[int(rng.integers(len(kinds)))]
    width, height = 6.0, 4.0
    walls = [[0, 0, width, 0], [width, 0, width, height], [width, height, 0, height], [0, height, 0, 0]]
    boxes, discs, inner = [], [], []
    start = (0.6, float(rng.uniform(1.0, 3.0)), float(rng.uniform(-0.5, 0.5)))
    goal = (5.4, float(rng.uniform(1.0, 3.0)))
    if kind == "corridor":
        gap = float(rng.uniform(0.9, 1.3))
        centre = float(rng.uniform(1.5, 2.5))
        for side in (-1.0, 1.0):
            inner.append({"center": [3.0, centre + side * (gap + WALL_THICKNESS) / 2], "size": [2.4, WALL_THICKNESS]})
        start, goal = (0.6, centre, 0.0), (5.4, centre)
    elif kind == "doorway":
        gap = float(rng.uniform(0.85, 1.2))
        door = float(rng.uniform(1.0, 3.0))
        low, high = door - gap / 2, door + gap / 2
        inner += [{"center": [3.0, low / 2], "size": [WALL_THICKNESS, low]},
                  {"center": [3.0, (high + height) / 2], "size": [WALL_THICKNESS, height - high]}]
    count = int(rng.integers(3, 9)) if kind in ("clutter", "moving") else int(rng.integers(0, 3))
    for _ in range(count):
        for _attempt in range(20):
            center = (float(rng.uniform(1.3, 4.7)), float(rng.uniform(0.4, 3.6)))
            far = all(np.hypot(center[0] - p[0], center[1] - p[1]) > 0.8 for p in (start, goal))
            if far and not (kind == "doorway" and abs(center[0] - 3.0) < 0.6):
                boxes.append({"center": center, "size": [float(rng.uniform(0.2, 0.7)), float(rng.uniform(0.2, 0.7))],
                              "yaw": float(rng.uniform(0.0, np.pi))})
                break
    if kind == "moving":
        y0 = float(rng.uniform(0.8, 3.2))
        discs.append({"center": [3.0, y0], "radius": 0.15, "to": [3.0, 4.0 - y0], "speed": float(rng.uniform(0.1, 0.3))})
    world = World.from_dict({"walls": walls, "boxes": boxes + inner, "discs": discs, "start": start, "goal": goal})
    world.kind = kind
    return world
