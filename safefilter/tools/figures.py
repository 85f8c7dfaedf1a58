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

__all__ = ["control_inputs", "positions", "inputs_figure", "positions_figure"]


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
