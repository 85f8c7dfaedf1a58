"""Reading a run and resampling it to the command ticks (see :mod:`safefilter.tools.identify`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MIN_SAMPLES = 10

#: A pair of consecutive commands further apart than ``dt`` by more than this fraction is not one tick.
TICK_TOLERANCE = 0.25

#: The prior box of the set-membership estimate when none is given: wide enough for any wheeled robot
#: (a lag between 1 ms and 1000 s, a gain between 1e-3 and 1e3); it only closes the polygon.
DEFAULT_PRIOR = (1e-3, 1e3, 1e-3, 1e3)


class IdentificationError(ValueError):
    """The input cannot identify the plant (missing topic, too few samples, no excitation, falsified)."""


@dataclass
class Run:
    """Speeds and commands on the command ticks.

    ``t[j]`` [s] (from the start of the bag, or the scenario time of a ``limo-sim`` log),
    ``v[j]`` the measured speed there [m/s],
    ``u[j]`` the command held over ``[t[j], t[j+1])``; ``pair_ok[j]`` is true
    when ``(v[j], u[j], v[j+1])`` is a valid triple (one tick apart, all finite).
    """

    t: np.ndarray
    v: np.ndarray
    u: np.ndarray
    pair_ok: np.ndarray
    dt: float
    source: str
    notes: list = field(default_factory=list)
    #: the odometry's timing from its header stamps (:func:`safefilter.tools.identify.bounds.odometry_timing`), when known
    odom_timing: dict | None = None

    def triples(self):
        """``(v_k, u_k, v_{k+1}, t_k)`` of the valid triples."""
        ok = self.pair_ok
        return self.v[:-1][ok], self.u[:-1][ok], self.v[1:][ok], self.t[:-1][ok]

    def window(self, start: float | None, end: float | None) -> "Run":
        """The triples whose tick lies in ``[start, end]`` (seconds on ``t``); others marked invalid."""
        ok = self.pair_ok.copy()
        if start is not None:
            ok &= self.t[:-1] >= start - 1e-9
        if end is not None:
            ok &= self.t[1:] <= end + 1e-9
        return Run(self.t, self.v, self.u, ok, self.dt, self.source, list(self.notes), self.odom_timing)


def resample(odom_t, odom_v, cmd_t, cmd_u, dt: float | None = None, source: str = "") -> Run:
    """Resample odometry ``(odom_t, odom_v)`` to the command times ``cmd_t`` (same clock, seconds).

    ``dt``: the tick [s]; ``None`` = the median spacing of the commands. Consecutive commands
    whose spacing differs from ``dt`` by more than :data:`TICK_TOLERANCE` (a missed tick,
    a duplicate) do not form a triple; nor do command times outside the odometry's span or
    where the odometry has a gap longer than 1.5 ticks.

    The speed at a command's time is exact when an odometry sample has that time (the
    node's own bag, stamped at its ticks; ``limo-sim``); between samples it is linear in
    time, which misses the lag's curvature right after a command change: record the
    odometry at several times the command rate, or at the command ticks. The command is
    taken to act from its own time stamp (no actuation delay).
    """
    odom_t = np.asarray(odom_t, dtype=float)
    odom_v = np.asarray(odom_v, dtype=float)
    cmd_t = np.asarray(cmd_t, dtype=float)
    cmd_u = np.asarray(cmd_u, dtype=float)
    if cmd_t.size < 2:
        raise IdentificationError(f"too few samples: {cmd_t.size} command(s) in {source or 'the input'}, need a run")
    if odom_t.size < 2:
        raise IdentificationError(f"too few samples: {odom_t.size} odometry message(s) in {source or 'the input'}")
    order = np.argsort(cmd_t, kind="stable")
    cmd_t, cmd_u = cmd_t[order], cmd_u[order]
    order = np.argsort(odom_t, kind="stable")
    odom_t, odom_v = odom_t[order], odom_v[order]
    # one speed per time (the last one received), finite only: np.interp needs increasing abscissae
    keep = np.isfinite(odom_v)
    odom_t, odom_v = odom_t[keep], odom_v[keep]
    last = np.append(np.diff(odom_t) > 0.0, True)
    odom_t, odom_v = odom_t[last], odom_v[last]
    if odom_t.size < 2:
        raise IdentificationError(f"too few samples: {odom_t.size} finite odometry speed(s) in {source or 'the input'}")
    if dt is None:
        spacing = np.diff(cmd_t)
        spacing = spacing[spacing > 0.0]
        if spacing.size == 0:
            raise IdentificationError("too few samples: every command has the same time stamp")
        dt = float(np.median(spacing))
    if not (math.isfinite(dt) and dt > 0.0):
        raise IdentificationError(f"dt must be a positive number, got {dt!r}")

    v = np.interp(cmd_t, odom_t, odom_v)
    # valid speed: inside the odometry's span, on a sample or between two samples at most 1.5 ticks apart
    i = np.searchsorted(odom_t, cmd_t, side="right") - 1
    inside = (i >= 0) & (cmd_t <= odom_t[-1] + 1e-9 * dt)
    i_c = np.clip(i, 0, odom_t.size - 1)
    on_sample = inside & (np.abs(odom_t[i_c] - cmd_t) <= 1e-6 * dt)
    nxt = np.clip(i_c + 1, 0, odom_t.size - 1)
    short_gap = inside & (odom_t[nxt] - odom_t[i_c] <= 1.5 * dt)
    v = np.where(on_sample | short_gap, v, np.nan)

    spacing = np.diff(cmd_t)
    one_tick = np.abs(spacing - dt) <= TICK_TOLERANCE * dt
    pair_ok = one_tick & np.isfinite(v[:-1]) & np.isfinite(v[1:]) & np.isfinite(cmd_u[:-1])
    run = Run(cmd_t, v, cmd_u, pair_ok, float(dt), source)
    n_bad_u = int(np.count_nonzero(~np.isfinite(cmd_u[:-1])))
    if n_bad_u:
        run.notes.append(f"{n_bad_u} non-finite command(s) skipped")
    n_gap = int(np.count_nonzero(~one_tick))
    if n_gap:
        run.notes.append(f"{n_gap} command interval(s) not one tick of {dt:g} s skipped")
    n_no_v = int(np.count_nonzero(~np.isfinite(v)))
    if n_no_v:
        run.notes.append(f"{n_no_v} command tick(s) without odometry around them skipped")
    return run


def load_npz(path, dt: float | None = None) -> Run:
    """A ``limo-sim`` log (``log_path``): ticks ``t``, commands ``u``, speeds ``v_meas`` (published) or ``v``."""
    path = Path(path)
    with np.load(path) as data:
        missing = [k for k in ("t", "u") if k not in data.files]
        if "v_meas" not in data.files and "v" not in data.files:
            missing.append("v")
        if missing:
            raise IdentificationError(f"{str(path)!r} is not a limo-sim log: no {', '.join(missing)} array")
        t = np.asarray(data["t"], dtype=float)
        u = np.asarray(data["u"], dtype=float)
        key = "v_meas" if "v_meas" in data.files else "v"
        v = np.asarray(data[key], dtype=float)
    if not (t.shape == u.shape == v.shape):
        raise IdentificationError(f"{str(path)!r}: t, u and {key} differ in length")
    if t.size < 2:
        raise IdentificationError(f"too few samples: {t.size} tick(s) in {str(path)!r}")
    tick = float(np.median(np.diff(t)))
    if dt is not None and abs(dt - tick) > 1e-6 * tick:
        raise IdentificationError(f"--dt {dt:g} s differs from the log's tick {tick:g} s")
    one_tick = np.abs(np.diff(t) - tick) <= TICK_TOLERANCE * tick
    pair_ok = one_tick & np.isfinite(v[:-1]) & np.isfinite(v[1:]) & np.isfinite(u[:-1])
    return Run(t, v, u, pair_ok, tick, f"{path} (limo-sim log, speeds {key})")


def load_bag(path, *, ego_topic=None, cmd_topic=None, dt=None, time_base: str = "auto") -> Run:
    """The ego speed and the commands of a rosbag2 bag, resampled to the command ticks.

    Topics: as given, else chosen by :func:`safefilter.ros.bag.select_topics` (the node's
    diagnostics, the default names, or the only topic of the type). ``time_base``:
    ``"receipt"`` (the bag's time stamps for both), ``"stamp"`` (the odometry's header
    stamps; the commands have none), ``"auto"``: the header stamps when they are on the
    recording clock (median offset below 1 s, not all zero), else the receipt times. The
    stamps are better when they are on that clock: the odometry's receipt can lag its
    measurement by a tick (the node's bag under sim time, where the clock follows the
    odometry), which shifts every speed against its command.
    """
    from safefilter.ros import bag as bagmod

    topics = bagmod.select_topics(path, ego=ego_topic, cmd=cmd_topic, need=("ego", "cmd"))
    ego, cmd = topics["ego"], topics["cmd"]
    data = bagmod.read_topics(path, {ego.name: ego.kind, cmd.name: cmd.kind})
    odom, cmds = data[ego.name], data[cmd.name]
    if odom["t"].size == 0:
        raise IdentificationError(f"ego odometry topic {ego.name!r} holds no message")
    if cmds["t"].size == 0:
        raise IdentificationError(f"command topic {cmd.name!r} holds no message")
    if time_base not in ("auto", "stamp", "receipt"):
        raise IdentificationError(f"time base must be auto, stamp or receipt, got {time_base!r}")
    offset = float(np.median(np.abs(odom["stamp_ns"] - odom["t_ns"]))) * 1e-9
    stamped = np.any(odom["stamp_ns"] != 0)  # all zero: a publisher that leaves the header empty
    use_stamp = time_base == "stamp" or (time_base == "auto" and offset < 1.0 and stamped)
    # seconds from the start of the bag, from integer nanoseconds (float epoch seconds round to 0.2 us)
    origin = bagmod.bag_start_ns(path)
    odom_t = ((odom["stamp_ns"] if use_stamp else odom["t_ns"]) - origin) * 1e-9
    run = resample(odom_t, odom["v"], (cmds["t_ns"] - origin) * 1e-9, cmds["u"], dt, source=str(path))
    if stamped:
        from safefilter.tools.identify.bounds import odometry_timing

        run.odom_timing = odometry_timing(odom["stamp_ns"] * 1e-9, odom["t_ns"] * 1e-9)
    run.source = (f"{path}: ego odometry {ego.name} ({ego.reason}), commands {cmd.name} ({cmd.reason}), "
                  f"odometry time: {'header stamps' if use_stamp else 'bag receipt times'}")
    return run


def load_run(path, *, ego_topic=None, cmd_topic=None, dt=None, time_base: str = "auto") -> Run:
    """:func:`load_npz` for a ``.npz`` file, else :func:`load_bag`."""
    path = Path(path)
    if not path.exists():
        raise IdentificationError(f"{str(path)!r} does not exist")
    if path.suffix == ".npz":
        return load_npz(path, dt)
    return load_bag(path, ego_topic=ego_topic, cmd_topic=cmd_topic, dt=dt, time_base=time_base)


