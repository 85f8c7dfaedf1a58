"""The obstacle problem's parameters and the margins derived from them (docs/design.md, "The planar obstacle filter").

:class:`ObstacleParams` declares every field once (unit, check, description);
:meth:`ObstacleParams.derived` computes what the rows use: the radius ``rho``
of the disc around the look-ahead point that covers the footprint, the row
coefficient ``c``, and the total margin ``delta`` with its parts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from safefilter.core.kernels import M_MAX
from safefilter.parameters import parameter, validate_fields

#: The LIMO's footprint (base_link at the centre of its 0.322 m x 0.220 m body), nav2's convention.
LIMO_FOOTPRINT = ((0.161, 0.11), (0.161, -0.11), (-0.161, -0.11), (-0.161, 0.11))


def parse_footprint(value) -> tuple[tuple[float, float], ...]:
    """A footprint as nav2 writes it (``"[[x, y], ...]"``, a list of pairs, or ``""``/``()`` for none)
    as a tuple of vertices; ``ValueError`` naming ``footprint`` if it is not a simple polygon."""
    if isinstance(value, str):
        text = value.strip()
        if not text or text == "[]":
            return ()
        import yaml

        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ValueError(f"footprint must be a list of [x, y] points, got {text!r}: {error}") from None
    if value is None or len(value) == 0:
        return ()
    try:
        vertices = tuple((float(x), float(y)) for x, y in value)
    except (TypeError, ValueError):
        raise ValueError(f"footprint must be a list of [x, y] points, got {value!r}") from None
    if len(vertices) < 3:
        raise ValueError(f"footprint must have at least 3 points, got {len(vertices)}")
    if not all(math.isfinite(x) and math.isfinite(y) for x, y in vertices):
        raise ValueError(f"footprint points must be finite, got {vertices!r}")
    points = np.asarray(vertices)
    following = np.roll(points, -1, axis=0)
    area = 0.5 * float(np.sum(points[:, 0] * following[:, 1] - following[:, 0] * points[:, 1]))
    if abs(area) < 1e-9:
        raise ValueError(f"footprint must enclose an area, got {vertices!r} (area {area:g} m^2)")
    count = len(vertices)
    for i in range(count):
        for j in range(i + 1, count):
            if j == i + 1 or (i == 0 and j == count - 1):
                continue  # neighbouring edges share a vertex
            if _segments_cross(points[i], following[i], points[j], following[j]):
                raise ValueError(f"footprint must be a simple polygon: edges {i} and {j} cross, got {vertices!r}")
    if not _contains(points, 0.0, 0.0):
        raise ValueError(f"footprint must contain the base frame's origin, got {vertices!r}")
    return vertices


def sector_chords(sectors: int) -> np.ndarray:
    """The chord ``|n_q - n_p|`` of the widest pair of directions in each of ``sectors`` pseudo-angle sectors.

    The reduction's sector of a direction ``(x, y)`` is its pseudo-angle ``p`` (``|y| / (|x| + |y|)``
    mirrored into ``[0, 4)``, :func:`safefilter.obstacle.reduction._sector`) times ``sectors / 4``. In
    quadrant ``q`` the angle is ``theta(p) = q pi/2 + atan2(p - q, 1 - (p - q))``, monotone in ``p``,
    so a sector spans ``theta(p_end) - theta(p_start)``: about ``4.5 / sectors`` rad next to the axes,
    ``7.8 / sectors`` at the diagonals (never more than the ``8 / sectors`` of the steepest slope).
    Two unit vectors within an angle ``a`` differ by at most ``2 sin(a/2)``."""
    ends = np.arange(sectors + 1) * (4.0 / sectors)
    quadrant = np.minimum(np.floor(ends), 3.0)
    t = ends - quadrant
    theta = quadrant * (math.pi / 2.0) + np.arctan2(t, 1.0 - t)
    return 2.0 * np.sin(np.diff(theta) / 2.0)


def _segments_cross(a, b, c, d) -> bool:
    def side(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2, d3, d4 = side(c, d, a), side(c, d, b), side(a, b, c), side(a, b, d)
    return d1 * d2 <= 0.0 and d3 * d4 <= 0.0 and not (d1 == d2 == d3 == d4 == 0.0)


def _contains(points: np.ndarray, x: float, y: float) -> bool:
    inside = False
    count = len(points)
    for i in range(count):
        (x1, y1), (x2, y2) = points[i], points[(i + 1) % count]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _halves(polygon: np.ndarray, split: float) -> tuple[np.ndarray, np.ndarray]:
    """The vertices of ``polygon`` clipped to ``x >= split`` and to ``x <= split`` (with the crossings)."""
    front, rear = [], []
    count = len(polygon)
    for i in range(count):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % count]
        (front if x1 >= split else rear).append((x1, y1))
        if (x1 - split) * (x2 - split) < 0.0:
            crossing = (split, y1 + (split - x1) * (y2 - y1) / (x2 - x1))
            front.append(crossing)
            rear.append(crossing)
    return np.array(front or [(split, 0.0)]), np.array(rear or [(split, 0.0)])


class Derived(NamedTuple):
    """What the rows use (docs/design.md, "The planar obstacle filter")."""

    rho: float  #: radius of the disc around the look-ahead point covering the footprint (its front part with two discs) (m)
    c: float  #: row coefficient: dt + tau_max - phi_min (s)
    speed_bound: float  #: S: the largest speed of the look-ahead point (m/s)
    sector_width: float  #: the chord of the widest sector of the scan reduction (rad, of the unit circle)
    delta: float  #: the total margin (m)
    parts: dict  #: its parts, by name (m)
    cutoff: float  #: points farther than this from the look-ahead point cannot bind (m)
    moving_extra: float  #: the margin a point classified moving gets beyond delta (m; 0 without detection)
    rho_rear: float  #: radius of the rear disc around (-rear_look_ahead, 0) (m; 0: one disc)
    split: float  #: x in the base frame dividing the footprint between the two discs (m)
    #: per sector of one disc: how much of ``parts["sectors"]`` its row does not need, its directions
    #: spanning a narrower chord than the widest sector's (m)
    sector_relief: tuple = ()
    #: a moving point farther than this from both points cannot reach the robot within ``escape_horizon``, nor
    #: bind (m; ``cutoff`` without moving-point detection or escape)
    moving_cutoff: float = 0.0


@dataclass(frozen=True)
class ObstacleParams:
    """The planar obstacle filter of a unicycle (a differential-drive robot).

    Inputs ``u = (v, omega)`` in the box ``[v_min, v_max] x [-omega_max, omega_max]``;
    the footprint (``footprint``, else a circle of ``radius``) is kept ``margin`` away from
    every obstacle point; the look-ahead point ``look_ahead`` ahead of the base gives
    both inputs relative degree one. The lag is first order with a time constant in
    ``[tau_min, tau_max]``, the same for both wheels (so for ``v`` and ``omega``).
    """

    dt: float = parameter(0.05, unit="s", check="positive", description="control period: a command is held this long")
    look_ahead: float = parameter(0.1, unit="m", check="positive", description="distance l of the look-ahead point ahead of the base frame's origin")
    rear_look_ahead: float = parameter(0.0, unit="m", check="nonnegative", description="a second point this far behind the origin: two discs cover the footprint's front and rear halves, half the sectors each (0: one disc)")
    footprint: str = parameter("", check="string", description="robot footprint polygon \"[[x, y], ...]\" in the base frame (nav2's footprint); empty: a circle of radius")
    radius: float = parameter(0.2, unit="m", check="positive", description="robot radius when no footprint polygon is given (nav2's robot_radius)")
    margin: float = parameter(0.05, unit="m", check="nonnegative", description="clearance kept between the footprint and every obstacle point")
    v_min: float = parameter(-0.3, unit="m/s", check="finite", description="lowest linear velocity command (<= 0: reverse allowed)")
    v_max: float = parameter(0.5, unit="m/s", check="finite", description="highest linear velocity command")
    omega_max: float = parameter(1.0, unit="rad/s", check="positive", description="largest angular velocity command (both signs)")
    tau_min: float = parameter(0.02, unit="s", check="positive", description="smallest time constant of the velocity lag")
    tau_max: float = parameter(0.15, unit="s", check="positive", description="largest time constant of the velocity lag")
    range_noise: float = parameter(0.02, unit="m", check="nonnegative", description="bound on the range error of a scan beam")
    velocity_noise: float = parameter(0.02, unit="m/s", check="nonnegative", description="bound on the error of the measured linear velocity (and of omega, in rad/s)")
    obstacle_speed: float = parameter(0.0, unit="m/s", check="nonnegative", description="bound on the speed of moving obstacles (0: static world)")
    max_scan_age: float = parameter(0.2, unit="s", check="positive", description="largest age of a scan that is used; older: the fallback stop")
    sectors: int = parameter(64, check="count", description="angular sectors of the scan reduction: at most this many rows")
    static_window: float = parameter(0.0, unit="s", check="nonnegative", description="moving-point detection: a point is static if it lies within static_tolerance of the scans static_window/3, 2/3 and 1x ago; others get the obstacle_speed margin (0: every point gets it)")
    static_tolerance: float = parameter(0.06, unit="m", check="positive", description="how far a point may lie from an earlier scan's outline and still count as static (range noise, odometry drift)")
    moving_extent: float = parameter(0.4, unit="m", check="nonnegative", description="points within this distance of a moving point are moving too (the size of a moving obstacle)")
    max_invalid_fraction: float = parameter(0.5, check="nonnegative", description="largest fraction of NaN / below-range_min beams in a scan; more: the fallback stop")
    escape_horizon: float = parameter(1.0, unit="s", check="nonnegative", description="getting out of moving obstacles' way, each predicted at its estimated velocity where the scans show one, else as coming straight at the robot at obstacle_speed: when the command, held this long, would let one reach the robot, the command nearest the nominal that does not (every margin kept); when no command keeps every moving margin, of those that keep the static margins (and the moving ones with margin to spare), the one that keeps the most clearance over this horizon (0: off; the robot may stand still in a mover's path)")
    omega_scale: float = parameter(0.3, unit="m", check="positive", description="the projection's metric: it minimises (v - v_nom)^2 + (omega_scale*(omega - omega_nom))^2, a turn costing what the same speed change of a point omega_scale from the axle would; smaller turns rather than slows by an obstacle (fewer deadlocks), larger keeps the nominal's heading")

    def __post_init__(self):
        if not isinstance(self.footprint, str):  # a list of pairs from Python: nav2 writes it as a string
            object.__setattr__(self, "footprint", repr([list(map(float, point)) for point in self.footprint]))
        validate_fields(self)
        object.__setattr__(self, "_vertices", parse_footprint(self.footprint))
        if not self.v_min <= 0.0 <= self.v_max:
            raise ValueError(f"v_min <= 0 <= v_max is needed (the stop is admissible), got v_min={self.v_min!r}, v_max={self.v_max!r}")
        if self.tau_min > self.tau_max:
            raise ValueError(f"tau_min must be <= tau_max, got {self.tau_min!r} > {self.tau_max!r}")
        if self.sectors > M_MAX:
            raise ValueError(f"sectors must be <= {M_MAX}, got {self.sectors!r}")
        if self.sectors % 4:
            raise ValueError(f"sectors must be a multiple of 4 (sectors per quadrant), got {self.sectors!r}")
        if self.rear_look_ahead > 0.0 and self.sectors % 8:
            raise ValueError(f"sectors must be a multiple of 8 with rear_look_ahead > 0 (two discs), got {self.sectors!r}")
        if self.max_invalid_fraction > 1.0:
            raise ValueError(f"max_invalid_fraction must be <= 1, got {self.max_invalid_fraction!r}")

    @property
    def vertices(self) -> tuple[tuple[float, float], ...]:
        """The footprint's vertices (empty: the circle of ``radius``)."""
        return self._vertices

    def outline(self, count: int = 24) -> np.ndarray:
        """The footprint as a polygon ``(k, 2)`` (the circle as a ``count``-gon around it)."""
        if self.vertices:
            return np.asarray(self.vertices, dtype=float)
        angles = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
        # circumscribed: the polygon contains the circle
        scale = self.radius / math.cos(math.pi / count)
        return scale * np.column_stack([np.cos(angles), np.sin(angles)])

    def derived(self) -> Derived:
        l = self.look_ahead
        rho_rear, split = 0.0, 0.0
        if self.rear_look_ahead > 0.0:
            split = 0.5 * (l - self.rear_look_ahead)
            front, rear = _halves(self.outline(72), split)
            rho = max(math.hypot(x - l, y) for x, y in front)
            rho_rear = max(math.hypot(x + self.rear_look_ahead, y) for x, y in rear)
            l = max(l, self.rear_look_ahead)  # the margins below take the faster of the two points
        elif self.vertices:
            rho = max(math.hypot(x - l, y) for x, y in self.vertices)
        else:
            rho = self.radius + l
        dt, tau_max = self.dt, self.tau_max
        # phi(tau) = tau_max - (tau_max - tau)(1 - exp(-dt/tau)): its least value on [tau_min, tau_max]
        taus = np.linspace(self.tau_min, tau_max, 401)
        phi_min = float(np.min(tau_max - (tau_max - taus) * (1.0 - np.exp(-dt / taus))))
        c = dt + tau_max - max(phi_min, 0.0)
        speed = max(-self.v_min, self.v_max) + l * self.omega_max
        # the terms that multiply the look-ahead point's velocity w = (v, l omega) by a vector take its
        # Euclidean norm (the cutoff keeps the larger |v| + l |omega|)
        norm_speed = math.hypot(max(-self.v_min, self.v_max), l * self.omega_max)
        chords = sector_chords(self.sectors // 2 if self.rear_look_ahead > 0.0 else self.sectors)
        sector_width = float(chords.max())
        horizon = dt + tau_max
        parts = {
            "margin": self.margin,
            "range_noise": self.range_noise,
            "rotation": norm_speed * self.omega_max * horizon * horizon / 2.0,
            "sectors": (c + tau_max) * sector_width * norm_speed,
            "velocity_noise": tau_max * self.velocity_noise * (1.0 + l),
            "moving_obstacles": self.obstacle_speed * (self.max_scan_age + horizon),
        }
        moving_extra = 0.0
        if self.detects_moving:
            # every point keeps the margin of an obstacle too slow to be told from a static one
            slow = min(self.obstacle_speed, self.static_tolerance / self.static_window)
            full = parts["moving_obstacles"]
            parts["moving_obstacles"] = slow * (self.max_scan_age + horizon)
            moving_extra = full - parts["moving_obstacles"]
        delta = float(sum(parts.values()))
        cutoff = max(rho, rho_rear) + delta + moving_extra + (c + tau_max) * speed
        relief = tuple(float(x) for x in (c + tau_max) * norm_speed * (sector_width - chords))
        moving_cutoff = cutoff
        if self.detects_moving:
            # the escape's clearance (escape.py) of a point at r is at least r - rho - (obstacle_speed + S) * horizon
            moving_cutoff = max(cutoff, max(rho, rho_rear) + (self.obstacle_speed + speed) * self.escape_horizon)
        return Derived(rho, c, speed, sector_width, delta, parts, cutoff, moving_extra, rho_rear, split, relief,
                       moving_cutoff)

    @property
    def detects_moving(self) -> bool:
        """Whether points are classified moving or static (docs/design.md, section 11, "Moving points")."""
        return self.obstacle_speed > 0.0 and self.static_window > 0.0
