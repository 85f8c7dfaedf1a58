"""What the ``safety_filter`` node measures, free of ROS: one slot per input and the estimators behind them.

Data path: a received message -> a slot (latest value, header stamp, node-clock
receipt time) -> the tick reads ``problem(now, timeout)`` (``None`` = usable)
and the value. All times are integer nanoseconds; receipt times are on the node
clock (see :mod:`safefilter.ros.logic` for why receipt, not the header stamp,
decides staleness).

- :class:`InputSlot`: an odometry (``p``, ``v``).
- :class:`NominalSlot`: an external nominal command (``nominal_cmd_topic``): its
  ``linear.x`` is the ``u_nom`` the filter projects; the message itself is kept
  so the node can pass every other field (``angular.z`` above all) through.
- :class:`ScanWindow` and :class:`ScanFront`: the front robot seen by a range
  sensor (``front_source = "scan"``): the gap is the nearest valid return within
  ``half_angle`` of straight ahead plus ``scan_offset``; the front speed is the
  rate of the front position ``p + gap`` (:class:`RateEstimator`).
- :class:`RateEstimator`: a low-passed finite difference over header stamps
  (the front speed from scans, the front acceleration from speeds).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["InputSlot", "NominalSlot", "RateEstimator", "AccelEstimator", "ScanWindow", "ScanFront"]


class _Received:
    """Age and usability of an input by its node-clock receipt time ``received_ns`` (``None``:
    nothing received yet). A subclass says what else makes its value unusable (:meth:`_why`)."""

    __slots__ = ()

    def age(self, now_ns: int) -> float:
        """Seconds since receipt (``inf`` before the first message)."""
        if self.received_ns is None:
            return math.inf
        return (now_ns - self.received_ns) * 1e-9

    def problem(self, now_ns: int, timeout: float) -> str | None:
        """``None`` if usable, else ``"missing"``, ``"stale"`` (older than ``timeout`` [s], or received
        after ``now_ns``) or the value's own problem (e.g. ``"non-finite"``).

        A negative age means the clock went back since the receipt: the value is from another
        time line (a slot that a clock jump did not clear) and never counts as fresh."""
        if self.received_ns is None:
            return "missing"
        age = self.age(now_ns)
        if age > timeout or age < 0.0:
            return "stale"
        return self._why()

    def _why(self) -> str | None:
        raise NotImplementedError


class InputSlot(_Received):
    """The latest odometry of one robot: ``p, v``, header stamp and node-clock receipt time [ns]."""

    __slots__ = ("p", "v", "stamp_ns", "received_ns")

    def __init__(self):
        self.clear()

    def clear(self):
        """Forget the input (a clock jump): ``missing`` until the next message."""
        self.p = math.nan
        self.v = math.nan
        self.stamp_ns = 0
        self.received_ns: int | None = None

    def update(self, p, v, stamp_ns: int, received_ns: int) -> bool:
        """Store a message; returns whether it is finite."""
        self.p, self.v = float(p), float(v)
        self.stamp_ns, self.received_ns = int(stamp_ns), int(received_ns)
        return self.finite

    @property
    def finite(self) -> bool:
        return math.isfinite(self.p) and math.isfinite(self.v)

    def _why(self) -> str | None:
        return None if self.finite else "non-finite"


class NominalSlot(_Received):
    """The latest external nominal command: ``u`` (its ``linear.x``) and the message, kept as received.

    ``finite`` is whether *every* numeric field of the message is finite: a NaN
    in a field the filter does not touch (``angular.z``) would otherwise be
    passed through to the robot.
    """

    __slots__ = ("u", "msg", "stamp_ns", "received_ns", "_finite")

    def __init__(self):
        self.clear()

    def clear(self):
        self.u = math.nan
        self.msg = None
        self.stamp_ns = 0
        self.received_ns: int | None = None
        self._finite = False

    def update(self, u, msg, stamp_ns: int, received_ns: int, finite: bool) -> None:
        self.u = float(u)
        self.msg = msg
        self.stamp_ns, self.received_ns = int(stamp_ns), int(received_ns)
        self._finite = bool(finite) and math.isfinite(self.u)

    def _why(self) -> str | None:
        return None if self._finite else "non-finite"


class RateEstimator:
    """The rate of a sampled signal: finite difference over header stamps, low-passed with ``tau`` [s].

    ``r <- r + (1 - exp(-dt/tau)) * ((x - x_prev)/dt - r)``; the first difference
    after a (re)start is taken as it is. Non-finite samples, a gap between stamps
    longer than ``max_gap`` [s] restart it (``value`` 0 and ``primed`` false until
    the next pair of samples); a stamp that does not advance is ignored.
    """

    def __init__(self, tau: float, max_gap: float):
        self.tau = float(tau)
        self.max_gap = float(max_gap)
        self.reset()

    def reset(self):
        self.value = 0.0
        self.primed = False
        self._x = None
        self._stamp = None

    def update(self, x: float, stamp_ns: int) -> float:
        x = float(x)
        if not math.isfinite(x):
            self.reset()
            return self.value
        if self._stamp is not None:
            dt = (int(stamp_ns) - self._stamp) * 1e-9
            if dt <= 0.0:
                return self.value  # duplicate / out-of-order stamp: keep the estimate
            if dt > self.max_gap:
                self.reset()
            else:
                raw = (x - self._x) / dt
                if not self.primed:
                    self.value, self.primed = raw, True
                else:
                    self.value += -math.expm1(-dt / self.tau) * (raw - self.value)
        self._x, self._stamp = x, int(stamp_ns)
        return self.value


#: The front acceleration ``a_f`` is the rate of the front speed (``front_accel = "estimate"``).
AccelEstimator = RateEstimator


class ScanWindow:
    """The nearest valid return of a ``sensor_msgs/LaserScan`` within ``half_angle`` [rad] of straight ahead.

    Beam ``i`` points at ``angle_min + i*angle_increment`` (wrapped to
    ``[-pi, pi)``, so scans over ``[0, 2*pi)`` work too). A return is valid when it
    is finite and within ``[range_min, range_max]`` (REP 117: ``+inf`` = nothing
    within range, NaN = an erroneous beam). The beam mask is computed once per
    scan geometry and reused.
    """

    def __init__(self, half_angle: float):
        self.half_angle = float(half_angle)
        self._key = None
        self._mask = None

    def _beams(self, angle_min: float, angle_increment: float, n: int) -> np.ndarray:
        key = (angle_min, angle_increment, n)
        if key != self._key:
            angles = angle_min + angle_increment * np.arange(n)
            angles = np.mod(angles + math.pi, 2.0 * math.pi) - math.pi
            self._mask = np.flatnonzero(np.abs(angles) <= self.half_angle)
            self._key = key
        return self._mask

    def nearest(self, angle_min, angle_increment, range_min, range_max, ranges) -> tuple[float, str | None]:
        """``(range, None)`` of the nearest valid return in the window, or ``(nan, why)``."""
        values = (angle_min, angle_increment, range_min, range_max)
        if not all(math.isfinite(float(x)) for x in values) or float(angle_increment) == 0.0:
            return math.nan, "invalid (non-finite or zero angle geometry)"
        r = np.asarray(ranges, dtype=float)
        if r.size == 0:
            return math.nan, "empty"
        beams = self._beams(float(angle_min), float(angle_increment), r.size)
        if beams.size == 0:
            return math.nan, f"no beam within scan_half_angle {self.half_angle:g} rad"
        window = r[beams]
        valid = window[np.isfinite(window) & (window >= float(range_min)) & (window <= float(range_max))]
        if valid.size == 0:
            return math.nan, "no valid return ahead"
        return float(valid.min()), None


class ScanFront(_Received):
    """The front robot from range scans: the gap ``p_f - p`` and the front speed ``v_f``.

    ``gap = nearest return within the window + offset`` (``offset`` = ``scan_offset``:
    the distance the lidar sits ahead of the ego's reference point, plus, for a gap
    measured between reference points as with odometry, the distance from the
    front robot's rear to its reference point).

    ``v_f`` is the rate of the front position ``q = p(t_scan) + gap``
    (:class:`RateEstimator`, low-pass ``speed_tau``), i.e. the ego's displacement
    rate plus the gap rate, with ``p(t_scan)`` the ego odometry extrapolated to
    the scan's stamp with its speed. Filtering ``q`` rather than adding the
    instantaneous ego speed to a low-passed gap rate keeps the estimate free of
    the ego's own accelerations (a low-pass would lag them by ``speed_tau``), so
    for a front robot at constant speed the estimate is exact after two scans.
    Until then (``v_f`` not yet estimated) the slot reports ``"no speed estimate
    yet"``; a gap that lost its estimate (a bad scan) restarts it.
    """

    def __init__(self, half_angle: float, offset: float, speed_tau: float, max_gap: float):
        self.window = ScanWindow(half_angle)
        self.offset = float(offset)
        self.speed = RateEstimator(speed_tau, max_gap)
        self.clear()

    def clear(self):
        self.gap = math.nan
        self.range = math.nan
        self.stamp_ns = 0
        self.received_ns: int | None = None
        self.why: str | None = None
        self.speed.reset()

    @property
    def v_f(self) -> float:
        return self.speed.value if self.speed.primed else math.nan

    def update(self, scan, stamp_ns: int, received_ns: int, ego_p: float, ego_v: float, ego_stamp_ns: int) -> bool:
        """Store one scan (``scan`` = ``(angle_min, angle_increment, range_min, range_max, ranges)``) and the
        ego odometry at hand; returns whether the scan gave a gap."""
        self.stamp_ns, self.received_ns = int(stamp_ns), int(received_ns)
        rng, why = self.window.nearest(*scan)
        self.range = rng
        if why is not None:
            self.gap, self.why = math.nan, why
            self.speed.reset()
            return False
        self.gap, self.why = rng + self.offset, None
        p_at_scan = float(ego_p) + float(ego_v) * (int(stamp_ns) - int(ego_stamp_ns)) * 1e-9
        if math.isfinite(p_at_scan) and abs(int(stamp_ns) - int(ego_stamp_ns)) * 1e-9 <= self.speed.max_gap:
            self.speed.update(p_at_scan + self.gap, stamp_ns)
        else:  # no ego odometry near the scan's time: the front position is unknown
            self.speed.reset()
        return True

    def _why(self) -> str | None:
        """Why the gap or the speed is not usable, once a fresh scan is there."""
        if self.why is not None:
            return self.why
        if not self.speed.primed:
            return "no speed estimate yet"
        return None
