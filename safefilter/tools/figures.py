"""The paper's two figures (Sec. V), and a 2-D run over its world, headless, from plain arrays.

:func:`control_inputs`: ``u_opt(t)`` and ``u_mb(t)`` as zero-order-hold steps
with the admissible set ``U = [u_min, u_max]``. :func:`positions`: ``p_opt``,
``p_mb``, ``p_front`` and the safety line ``p_front - delta/xi`` (the ego is
safe while below it). Both take numpy arrays (a simulation, a CSV or a ROS
bag), write a PNG and return its path.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # headless: CI and robots have no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["control_inputs", "positions", "inputs_figure", "positions_figure", "planar_figure", "scan_points_in_world"]


def _hold(t, u):
    """Extend ``u`` (one value per tick, ``len(t) - 1`` or ``len(t)`` of them) to ``len(t)`` for a post-step plot."""
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    if u.size == t.size - 1:
        u = np.append(u, u[-1] if u.size else np.nan)
    elif u.size != t.size:
        raise ValueError(f"u must have len(t) or len(t) - 1 = {t.size - 1} samples, got {u.size}")
    return t, u


# the first curve solid and bold, the others thinner and dashed, as in the paper's figures
_STYLES = (dict(lw=2.0), dict(lw=1.2, ls="--"), dict(lw=1.2, ls="-."))


def inputs_figure(t, curves, path, u_min=None, u_max=None, title: str | None = None):
    """Commands [m/s] against ``t`` [s] as zero-order-hold steps; ``curves`` is a
    sequence of ``(label, u)``; ``U = [u_min, u_max]`` drawn when given. Saves a PNG."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    t1 = np.asarray(t, dtype=float)
    for (label, u), style in zip(curves, _STYLES):
        t1, held = _hold(t, u)
        ax.step(t1, held, where="post", label=label, **style)
    for bound, name in ((u_min, r"$u_\mathrm{min}$"), (u_max, r"$u_\mathrm{max}$")):
        if bound is not None:
            ax.axhline(bound, color="0.5", lw=0.8, ls=":")
            ax.annotate(name, (t1[-1], bound), xytext=(2, 0), textcoords="offset points", va="center", fontsize=8)
    return _finish(fig, ax, "u [m/s]", title or "Control inputs", path)


def positions_figure(t, curves, path, p_front=None, delta=None, xi=None, title: str | None = None):
    """Ego positions [m] against ``t`` [s] (``curves``: ``(label, p)``), the front car
    and, with ``delta`` and ``xi``, the safety line ``p_front - delta/xi``. Saves a PNG."""
    t = np.asarray(t, dtype=float)
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    for (label, p), style in zip(curves, _STYLES):
        ax.plot(t, p, label=label, **style)
    if p_front is not None:
        p_front = np.asarray(p_front, dtype=float)
        ax.plot(t, p_front, label=r"$p_\mathrm{front}$", color="k", lw=1.2)
        if delta is not None and xi is not None:
            ax.plot(t, p_front - delta / xi, label=r"$p_\mathrm{front} - \delta/\xi$", color="r", lw=0.8, ls=":")
    return _finish(fig, ax, "p [m]", title or "Positions", path)


def control_inputs(t, u_opt, u_mb, u_min: float, u_max: float, path, title: str | None = None):
    """The paper's control-input figure: ``u_opt`` and ``u_mb`` [m/s] with ``U``; save to ``path`` (PNG)."""
    curves = ((r"$u_\mathrm{opt}$", u_opt), (r"$u_\mathrm{mb}$", u_mb))
    return inputs_figure(t, curves, path, u_min, u_max, title)


def positions(t, p_opt, p_mb, p_front, delta: float, xi: float, path, title: str | None = None):
    """The paper's position figure: ``p_opt``, ``p_mb``, ``p_front`` [m] and the safety line; save to ``path``."""
    curves = ((r"$p_\mathrm{opt}$", p_opt), (r"$p_\mathrm{mb}$", p_mb))
    return positions_figure(t, curves, path, p_front, delta, xi, title)


def _finish(fig, ax, ylabel, title, path):
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _save(fig, path):
    path = os.fspath(path)
    try:
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path


def scan_points_in_world(scan, pose, sensor_pose=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A LaserScan ``(stamp, angle_min, angle_increment, range_min, range_max, ranges)`` taken at the base
    pose ``(x, y, yaw)``, its valid returns as world points (k, 2). ``sensor_pose``: the lidar in the base frame."""
    _, angle_min, increment, range_min, range_max, ranges = scan
    ranges = np.asarray(ranges, dtype=float)
    angles = angle_min + increment * np.arange(len(ranges))
    valid = np.isfinite(ranges) & (ranges >= range_min) & (ranges <= range_max)
    sx, sy, syaw = sensor_pose
    local_x = sx + ranges[valid] * np.cos(angles[valid] + syaw)
    local_y = sy + ranges[valid] * np.sin(angles[valid] + syaw)
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([x + c * local_x - s * local_y, y + s * local_x + c * local_y])


def planar_figure(world, truth, odometry, scan_points, outline, path, every: float = 1.0, title: str | None = None):
    """A 2-D run over its world: walls and boxes, discs (a mover's track dashed), the true path and the
    odometry's, the footprint ``outline`` every ``every`` s on the true path, and ``scan_points`` (world
    frame). ``truth``/``odometry``: ``{"t", "pose"}``. Saves a PNG."""
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    for x1, y1, x2, y2 in world.segments:
        ax.plot([x1, x2], [y1, y2], color="0.2", lw=1.5)
    end = float(truth["t"][-1]) if len(truth["t"]) else 0.0
    for disc in world.discs:
        ax.add_patch(plt.Circle(disc.position(end), disc.radius, color="0.5", alpha=0.5))
        if disc.to is not None and disc.speed > 0.0:
            ax.plot([disc.center[0], disc.to[0]], [disc.center[1], disc.to[1]], color="0.5", ls=":", lw=1.0)
    if len(scan_points):
        ax.scatter(scan_points[:, 0], scan_points[:, 1], s=2, color="tab:red", alpha=0.4, label="scan (odometry frame)")
    if len(odometry["t"]):
        ax.plot(odometry["pose"][:, 0], odometry["pose"][:, 1], color="tab:orange", ls="--", lw=1.0, label="odometry")
    if len(truth["t"]):
        poses = truth["pose"]
        ax.plot(poses[:, 0], poses[:, 1], color="tab:blue", lw=2.0, label="true path")
        marks = np.searchsorted(truth["t"], np.arange(truth["t"][0], end + 1e-9, every))
        for x, y, yaw in poses[np.unique(np.minimum(marks, len(poses) - 1))]:
            c, s = np.cos(yaw), np.sin(yaw)
            body = np.asarray(outline, dtype=float) @ np.array([[c, s], [-s, c]]) + [x, y]
            ax.fill(body[:, 0], body[:, 1], facecolor="none", edgecolor="tab:blue", lw=0.8)
    ax.plot(*world.start[:2], "go", label="start")
    if world.goal is not None:
        ax.plot(*world.goal, "g*", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or "2-D run (recorded)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return os.fspath(path)
