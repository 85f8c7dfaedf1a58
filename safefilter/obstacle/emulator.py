"""The 2-D emulator: a differential-drive LIMO with a first-order velocity lag, its lidar and odometry, in a :class:`World`.

Lockstep: :meth:`Emulator.step` holds one command for ``dt`` (the pose integrated on a fine
grid, the true footprint checked at ``checks_per_hold`` instants), a scan is taken every
``scan_period`` (ray-cast, with range noise, dropouts and the beams' real spacing), odometry
reports the velocity with bounded noise and a pose integrated from it. docs/obstacle.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safefilter.obstacle.world import World
from safefilter.parameters import parameter, validate_fields


@dataclass(frozen=True)
class LimoModel:
    """The emulated robot and its sensors (defaults: the LIMO and its EAI X2L lidar)."""

    dt: float = parameter(0.05, unit="s", check="positive", description="command period (hold)")
    tau_min: float = parameter(0.04, unit="s", check="positive", description="smallest time constant of the wheels' lag")
    tau_max: float = parameter(0.15, unit="s", check="positive", description="largest time constant of the wheels' lag")
    beams: int = parameter(430, check="count", description="beams per scan (360 degrees)")
    scan_period: float = parameter(0.1, unit="s", check="positive", description="time between scans")
    range_min: float = parameter(0.12, unit="m", check="nonnegative", description="lidar's smallest range")
    range_max: float = parameter(8.0, unit="m", check="positive", description="lidar's largest range")
    range_noise: float = parameter(0.01, unit="m", check="nonnegative", description="standard deviation of the range noise (clipped at 2x)")
    dropout: float = parameter(0.02, check="nonnegative", description="fraction of beams returned as 0 (invalid)")
    sensor_x: float = parameter(0.1, unit="m", check="finite", description="lidar position ahead of base_link")
    velocity_noise: float = parameter(0.01, unit="m/s", check="nonnegative", description="bound of the odometry's velocity noise (uniform)")
    checks_per_hold: int = parameter(20, check="count", description="instants per hold at which the true footprint is checked")

    def __post_init__(self):
        validate_fields(self)
        if self.tau_min > self.tau_max:
            raise ValueError(f"tau_min must be <= tau_max, got {self.tau_min!r} > {self.tau_max!r}")


class Scan:
    """One LaserScan: ``ranges`` and its stamp, in the sensor frame (angle 0 ahead)."""

    def __init__(self, ranges, stamp, angle_min, angle_increment, range_min, range_max):
        self.ranges, self.stamp = ranges, stamp
        self.angle_min, self.angle_increment = angle_min, angle_increment
        self.range_min, self.range_max = range_min, range_max


class Emulator:
    """One robot in one world; ``tau`` is drawn in ``[tau_min, tau_max]`` per run (both wheels)."""

    _FINE = 5  # integration points per check interval

    def __init__(self, world: World, model: LimoModel, outline: np.ndarray, rng: np.random.Generator):
        self.world, self.model, self.outline, self.rng = world, model, np.asarray(outline, float), rng
        self.tau = float(rng.uniform(model.tau_min, model.tau_max))
        self.pose = np.array(world.start, dtype=float)  # x, y, theta (true)
        self.velocity = np.zeros(2)  # v, omega (true)
        self.time = 0.0
        self.odometry_pose = self.pose.copy()
        self.angles = -np.pi + 2.0 * np.pi / model.beams * np.arange(model.beams)
        self.scan = None
        self.scan_pose = None  # odometry pose at the last scan
        self._next_scan = 0.0
        self.collided = False
        self.collided_static = False  # touched a static obstacle (not only a moving one)
        self._take_scan()

    def measured_velocity(self) -> np.ndarray:
        bound = self.model.velocity_noise
        return self.velocity + self.rng.uniform(-bound, bound, 2)

    def motion_since_scan(self) -> tuple[float, float, float]:
        """The base's odometry pose now in the base frame of the last scan."""
        x0, y0, t0 = self.scan_pose
        x1, y1, t1 = self.odometry_pose
        c, s = np.cos(t0), np.sin(t0)
        dx, dy = x1 - x0, y1 - y0
        return (c * dx + s * dy, -s * dx + c * dy, float(np.arctan2(np.sin(t1 - t0), np.cos(t1 - t0))))

    def _take_scan(self):
        m = self.model
        x, y, theta = self.pose
        origin = (x + m.sensor_x * np.cos(theta), y + m.sensor_x * np.sin(theta))
        true = self.world.ray_cast(origin, self.angles + theta, self.time, m.range_max)
        noise = np.clip(self.rng.normal(0.0, m.range_noise, true.shape), -2 * m.range_noise, 2 * m.range_noise)
        ranges = true + noise
        ranges[self.rng.random(true.shape) < m.dropout] = 0.0
        self.scan = Scan(ranges, self.time, float(self.angles[0]), 2.0 * np.pi / m.beams, m.range_min, m.range_max)
        self.scan_pose = self.odometry_pose.copy()

    def step(self, command) -> bool:
        """Hold ``command = (v, omega)`` for ``dt``; True if the footprint touched an obstacle during the hold."""
        m = self.model
        v_c, w_c = float(command[0]), float(command[1])
        count = m.checks_per_hold * self._FINE
        t = np.linspace(0.0, m.dt, count + 1)
        decay = np.exp(-t / self.tau)
        v = v_c + (self.velocity[0] - v_c) * decay
        theta = self.pose[2] + w_c * t + (self.velocity[1] - w_c) * self.tau * (1.0 - decay)
        step = m.dt / count
        speed_x, speed_y = v * np.cos(theta), v * np.sin(theta)
        x = self.pose[0] + np.concatenate([[0.0], np.cumsum((speed_x[1:] + speed_x[:-1]) * step / 2.0)])
        y = self.pose[1] + np.concatenate([[0.0], np.cumsum((speed_y[1:] + speed_y[:-1]) * step / 2.0)])
        checks = np.arange(self._FINE, count + 1, self._FINE)
        poses = np.column_stack([x[checks], y[checks], theta[checks]])
        hit = self.world.collides(self.outline, poses, self.time + t[checks])
        # odometry: the hold's mean velocity, with the odometry's bounded noise, integrated
        old_velocity = self.velocity.copy()
        self.velocity = np.array([v[-1], w_c + (self.velocity[1] - w_c) * decay[-1]])
        bound = m.velocity_noise
        noise = self.rng.uniform(-bound, bound, 2)
        mean_v = 0.5 * (old_velocity[0] + self.velocity[0]) + noise[0]
        mean_w = 0.5 * (old_velocity[1] + self.velocity[1]) + noise[1]
        ot = self.odometry_pose[2]
        self.odometry_pose += [mean_v * np.cos(ot + mean_w * m.dt / 2) * m.dt,
                               mean_v * np.sin(ot + mean_w * m.dt / 2) * m.dt, mean_w * m.dt]
        self.pose = np.array([x[-1], y[-1], theta[-1]])
        self.time += m.dt
        if self.time + 1e-9 >= self._next_scan + m.scan_period:
            self._next_scan += m.scan_period
            self._take_scan()
        self.collided |= hit
        if hit and not self.collided_static:
            self.collided_static = self.world.collides(self.outline, poses, self.time - m.dt + t[checks], moving=False)
        return hit

    def scan_points(self) -> np.ndarray:
        """The last scan's valid points in the base frame now (odometry-corrected), for the baselines."""
        scan = self.scan
        r = scan.ranges
        valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
        angles = self.angles[valid]
        px = self.model.sensor_x + r[valid] * np.cos(angles)
        py = r[valid] * np.sin(angles)
        dx, dy, dyaw = self.motion_since_scan()
        c, s = np.cos(dyaw), np.sin(dyaw)
        return np.column_stack([c * (px - dx) + s * (py - dy), -s * (px - dx) + c * (py - dy)])
