"""The obstacle filter from Python (docs/obstacle.md)::

    from safefilter.obstacle import ObstacleFilter, ObstacleParams
    f = ObstacleFilter(ObstacleParams(footprint="[[0.16, 0.11], [0.16, -0.11], [-0.16, -0.11], [-0.16, 0.11]]"))
    f.set_scan_geometry(angle_min=-3.14, angle_increment=0.0087, count=720, range_min=0.1, range_max=8.0)
    r = f.filter(u_nom=(0.5, 0.0), velocity=(0.4, 0.0), ranges=ranges, age=0.03)
    r.u, r.status, r.rows, r.reason

One call runs the compiled :func:`safefilter.obstacle.tick.tick`; the scan's age is checked here
(stale or from the future: the stop, ``INVALID_INPUT``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from safefilter.core.kernels import INVALID_INPUT
from safefilter.names import STATUS_NAMES
from safefilter.obstacle import layout as _layout
from safefilter.obstacle import tick as _tick
from safefilter.obstacle.params import ObstacleParams

#: Why a tick took the fallback (``FilterResult.reason``).
REASONS = {
    _layout.REASON_NONE: "",
    _layout.REASON_COMMAND: "nominal command or measured velocity not finite",
    _layout.REASON_SCAN: "scan unusable (empty, too many invalid beams, or its description not finite)",
    _layout.REASON_SIZES: "scan size differs from its geometry",
}
#: Why a tick's command is not the nearest to the nominal, or a RELAXED tick's is what it is
#: (``info[INFO_MOVERS]``; docs/design.md, section 11).
MOVERS = {
    1: "a moving obstacle within its margin: closing in on none",
    2: "a moving obstacle within its margin: getting out of its way",
    3: "a moving obstacle coming: getting out of its way, every margin kept",
}
REASON_STALE = "scan too old"
REASON_FUTURE = "scan from the future"
REASON_NO_SCAN = "no scan yet"
#: A scan stamped up to this much after now is accepted (clocks of two hosts).
FUTURE_TOLERANCE = 0.01


class FilterResult(NamedTuple):
    u: tuple[float, float]  #: the command (v, omega)
    status: int  #: OPTIMAL / RELAXED / INVALID_INPUT
    rows: int  #: rows built from the scan
    invalid_beams: int  #: NaN or below-range_min beams
    reason: str  #: why the fallback was taken, or why a moving obstacle changed the command ("" when neither)

    @property
    def status_name(self) -> str:
        return STATUS_NAMES[self.status]


class ObstacleFilter:
    """The planar obstacle filter; one instance per robot (it owns its work arrays)."""

    def __init__(self, params: ObstacleParams, sensor_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        self.params = params
        self.sensor_pose = tuple(float(value) for value in sensor_pose)
        if not np.all(np.isfinite(self.sensor_pose)):
            raise ValueError(f"sensor_pose must be finite, got {sensor_pose!r}")
        self.config = _layout.pack_config(params, self.sensor_pose[0], self.sensor_pose[1])
        self.work = _layout.Work()
        self._u_nom = np.zeros(2)
        self._velocity = np.zeros(2)
        self._motion = np.zeros(3)
        self._lb = np.zeros(2)
        self._ub = np.zeros(2)
        self.beams = None
        self.geometry = None
        self.extra = None  # each beam's margin beyond delta (moving points), for the tick
        self.moving_points = None  # the classifier (params.detects_moving)
        self._classified_stamp = None

    def set_scan_geometry(self, angle_min: float, angle_increment: float, count: int,
                          range_min: float, range_max: float) -> None:
        """The scan's beams (a LaserScan's ``angle_min``, ``angle_increment``, ``len(ranges)``,
        ``range_min``, ``range_max``); ``ValueError`` naming the field if it cannot be a scan."""
        values = {"angle_min": angle_min, "angle_increment": angle_increment, "range_min": range_min}
        for name, value in values.items():
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if not (range_max > range_min):
            raise ValueError(f"range_max must be > range_min, got range_max={range_max!r}, range_min={range_min!r}")
        if range_min < 0.0:
            raise ValueError(f"range_min must be >= 0, got {range_min!r}")
        if int(count) < 1:
            raise ValueError(f"count must be >= 1 (an empty scan has no geometry), got {count!r}")
        self.geometry = (float(angle_min), float(angle_increment), int(count), float(range_min), float(range_max))
        self.beams = _layout.beam_table(angle_min, angle_increment, int(count), self.sensor_pose[2])
        self.extra = np.zeros(int(count))
        self.moving_points = None
        self._classified_stamp = None
        if self.params.detects_moving:
            from safefilter.obstacle.moving import MovingPoints

            self.moving_points = MovingPoints(self.params, self.beams, self.sensor_pose, angle_min, angle_increment)
            self.extra = self.moving_points.extra.copy()  # until a scan is classified: every point moving

    def matches(self, angle_min, angle_increment, count, range_min, range_max) -> bool:
        """Whether a scan has the geometry set last (else call :meth:`set_scan_geometry`)."""
        return self.geometry == (float(angle_min), float(angle_increment), int(count), float(range_min),
                                 float(range_max))

    def stop(self, reason: str) -> FilterResult:
        """The fallback: the stop, ``INVALID_INPUT``."""
        self.work.u[0] = 0.0
        self.work.u[1] = 0.0
        return FilterResult((0.0, 0.0), INVALID_INPUT, 0, 0, reason)

    def filter(self, u_nom, velocity, ranges, age: float = 0.0, motion=(0.0, 0.0, 0.0), scan_stamp=None,
               scan_pose=None) -> FilterResult:
        """The command nearest ``u_nom = (v, omega)`` that keeps the footprint clear.

        ``velocity``: the measured ``(v, omega)`` (odometry); ``ranges``: the scan (float64,
        the geometry of :meth:`set_scan_geometry`); ``age``: now minus the scan's stamp (s);
        ``motion``: the base's pose now in the base frame of the scan's time. With moving-point
        detection (``static_window > 0``), ``scan_stamp`` and ``scan_pose`` (the odometry pose
        ``(x, y, yaw)`` at the scan's time) classify each new scan; without them every point is
        taken as moving."""
        if self.beams is None:
            return self.stop(REASON_NO_SCAN)
        if not age <= self.params.max_scan_age:  # NaN too
            return self.stop(REASON_STALE if age == age else REASON_STALE + " (age not a number)")
        if age < -FUTURE_TOLERANCE:
            return self.stop(REASON_FUTURE)
        ranges = np.asarray(ranges, dtype=np.float64)
        if self.moving_points is not None:
            self.extra = self._margins(ranges, scan_stamp, scan_pose)
            self._mover_velocity(scan_pose, motion)
        self._u_nom[0], self._u_nom[1] = u_nom
        self._velocity[0], self._velocity[1] = velocity
        self._motion[0], self._motion[1], self._motion[2] = motion
        work = self.work
        _, _, _, range_min, range_max = self.geometry
        status = _tick.tick(self._u_nom, self._velocity, ranges, self.beams, range_min, range_max, self._motion,
                            self.config, self._lb, self._ub, work.best, work.G, work.h, work.u, work.slack,
                            work.dual, work.fwork, work.iwork, work.info, self.extra)
        info = work.info
        status = int(status)
        movers = info[_layout.INFO_MOVERS]
        if movers and status != INVALID_INPUT:
            reason = MOVERS[int(movers)]
        else:
            reason = REASONS[int(info[_layout.INFO_REASON])]
        return FilterResult((float(work.u[0]), float(work.u[1])), status, int(info[_layout.INFO_ROWS]),
                            int(info[_layout.INFO_INVALID]), reason)

    def _margins(self, ranges, scan_stamp, scan_pose) -> np.ndarray:
        """Each beam's extra margin: from the classification of this scan, or every point moving when the
        scan cannot be classified (no stamp or pose, a pose not finite, a size not the geometry's)."""
        all_moving = np.full(len(self.beams), self.moving_points.extra_moving)
        if scan_stamp is None or scan_pose is None or len(ranges) != len(self.beams):
            self._classified_stamp = None
            return all_moving
        if scan_stamp == self._classified_stamp:
            return self.extra
        pose = np.asarray(scan_pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)) or not np.isfinite(scan_stamp):
            self._classified_stamp = None
            return all_moving
        _, _, _, range_min, range_max = self.geometry
        self._classified_stamp = scan_stamp
        return self.moving_points.classify(ranges, range_min, range_max, float(scan_stamp), pose)

    def _mover_velocity(self, scan_pose, motion) -> None:
        """The classifier's estimate of the movers' velocity, turned from the odometry frame into the base
        frame now (the scan's yaw plus the motion's), into the tick's configuration; not known without a
        classified scan."""
        (vx, vy), error = self.moving_points.velocity, self.moving_points.velocity_error
        known = self._classified_stamp is not None and vx == vx and vy == vy
        yaw = float(scan_pose[2]) + float(motion[2]) if known else np.nan
        if not np.isfinite(yaw):
            _layout.set_mover_velocity(self.config, np.nan, np.nan, np.inf)
            return
        c, s = np.cos(yaw), np.sin(yaw)
        _layout.set_mover_velocity(self.config, c * vx + s * vy, -s * vx + c * vy, error)

    def active_rows(self) -> list[tuple[float, float, float]]:
        """The last tick's rows ``(G_v, G_omega, h)`` (for diagnostics)."""
        rows = int(self.work.info[_layout.INFO_ROWS])
        return [(float(self.work.G[i, 0]), float(self.work.G[i, 1]), float(self.work.h[i])) for i in range(rows)]
