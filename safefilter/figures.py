"""The paper's two figures (Sec. V), headless, from plain arrays.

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

__all__ = ["control_inputs", "positions"]


def _hold(t, u):
    """Extend ``u`` (one value per tick, ``len(t) - 1`` or ``len(t)`` of them) to ``len(t)`` for a post-step plot."""
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    if u.size == t.size - 1:
        u = np.append(u, u[-1] if u.size else np.nan)
    elif u.size != t.size:
        raise ValueError(f"u must have len(t) or len(t) - 1 = {t.size - 1} samples, got {u.size}")
    return t, u


def control_inputs(t, u_opt, u_mb, u_min: float, u_max: float, path, title: str | None = None):
    """Plot ``u_opt`` and ``u_mb`` [m/s] against ``t`` [s] with ``U``; save to ``path`` (PNG)."""
    t1, uo = _hold(t, u_opt)
    _, um = _hold(t, u_mb)
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    ax.step(t1, uo, where="post", label=r"$u_\mathrm{opt}$", lw=2.0)
    ax.step(t1, um, where="post", label=r"$u_\mathrm{mb}$", lw=1.2, ls="--")
    for bound, name in ((u_min, r"$u_\mathrm{min}$"), (u_max, r"$u_\mathrm{max}$")):
        ax.axhline(bound, color="0.5", lw=0.8, ls=":")
        ax.annotate(name, (t1[-1], bound), xytext=(2, 0), textcoords="offset points", va="center", fontsize=8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u [m/s]")
    ax.set_title(title or "Control inputs")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def positions(t, p_opt, p_mb, p_front, delta: float, xi: float, path, title: str | None = None):
    """Plot ``p_opt``, ``p_mb``, ``p_front`` [m] and the safety line ``p_front - delta/xi``; save to ``path``."""
    t = np.asarray(t, dtype=float)
    p_front = np.asarray(p_front, dtype=float)
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    ax.plot(t, p_opt, label=r"$p_\mathrm{opt}$", lw=2.0)
    ax.plot(t, p_mb, label=r"$p_\mathrm{mb}$", lw=1.2, ls="--")
    ax.plot(t, p_front, label=r"$p_\mathrm{front}$", color="k", lw=1.2)
    ax.plot(t, p_front - delta / xi, label=r"$p_\mathrm{front} - \delta/\xi$", color="r", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("p [m]")
    ax.set_title(title or "Positions")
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
