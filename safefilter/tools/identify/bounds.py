"""The real robot's bounds from a recorded run: command delay, disturbance bound, odometry timing.

docs/realism.md describes the conditions. With a command delay ``d = m*dt + r``
(``0 <= r < dt``) the first-order plant sampled at the ticks is exactly

    v_{j+1} = a*v_j + k*(beta1*u_{j-m-1} + beta2*u_{j-m}),
    beta1 = (1 - exp(-r/tau))*exp(-(dt - r)/tau),   beta2 = 1 - exp(-(dt - r)/tau),

so :func:`fit_delay` scans a grid of delays and, for each, the lag ``tau``
(bounded scalar search; ``k`` is then linear least squares), and keeps the
delay of least residual. :func:`disturbance_bound` is the least ``w`` [m/s per
hold] for which some plant of the prior box explains every tick of the model
the filter uses (no delay) within ``(1 + a)*W + w`` (a linear programme in
``(a, b, w)``: the prior box is a quadrilateral in ``(a, b)``).
:func:`odometry_timing` reads latency (receipt minus header stamp) and jitter
from the odometry's stamps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safefilter.tools.identify.data import DEFAULT_PRIOR, MIN_SAMPLES, IdentificationError, Run

__all__ = ["DelayFit", "fit_delay", "disturbance_bound", "odometry_timing", "MARGIN"]

#: The bounds written for the filter are the run's own times this: a held-out run of the same
#: plant meets other commands and other noise (tests/tools/test_identify_bounds.py).
MARGIN = 1.5


@dataclass(frozen=True)
class DelayFit:
    """``delay`` [s] of least residual over ``grid``; ``tau, k`` of that fit; ``rms`` per delay."""

    delay: float
    tau: float
    k: float
    grid: np.ndarray
    rms: np.ndarray


def _history(run: Run, lag: int):
    """Indices ``j`` whose triple and the ``lag`` commands before it lie on one unbroken stretch of ticks."""
    ok = np.asarray(run.pair_ok, dtype=bool)
    out = []
    for j in range(lag, ok.size):
        if ok[j - lag:j + 1].all() and np.isfinite(run.u[j - lag:j + 1]).all():
            out.append(j)
    return np.array(out, dtype=int)


def _fit_at(run: Run, delay: float, tau_range):
    from scipy.optimize import minimize_scalar

    dt = run.dt
    m = int(math.floor(delay / dt + 1e-9))
    r = delay - m * dt
    j = _history(run, m + 1)
    if j.size < MIN_SAMPLES:
        raise IdentificationError(f"too few samples: {j.size} ticks with {m + 1} commands of history for delay {delay:g} s")
    x, y = run.v[j], run.v[j + 1]
    u1, u2 = run.u[j - m - 1], run.u[j - m]

    def residual(log_tau):
        tau = math.exp(log_tau)
        a = math.exp(-dt / tau)
        beta1 = -math.expm1(-r / tau) * math.exp(-(dt - r) / tau)
        beta2 = -math.expm1(-(dt - r) / tau)
        z = beta1 * u1 + beta2 * u2
        target = y - a * x
        k = float(z @ target / (z @ z)) if z @ z > 0.0 else 0.0
        err = target - k * z
        return float(err @ err), k

    lo, hi = (math.log(t) for t in tau_range)
    best = minimize_scalar(lambda s: residual(s)[0], bounds=(lo, hi), method="bounded",
                           options=dict(xatol=1e-6))
    sse, k = residual(best.x)
    return math.sqrt(sse / j.size), math.exp(best.x), k


def fit_delay(run: Run, grid=None, tau_range=(0.01, 2.0)) -> DelayFit:
    """The command delay of ``run`` (module docstring); ``grid`` [s] default 0 .. 0.2 s by 5 ms."""
    grid = np.arange(0.0, 0.2 + 1e-12, 0.005) if grid is None else np.asarray(grid, dtype=float)
    if grid.size < 1 or not np.all(np.isfinite(grid)) or np.any(grid < 0.0):
        raise IdentificationError(f"delay grid must be finite numbers >= 0, got {grid!r}")
    fits = [_fit_at(run, float(d), tau_range) for d in grid]
    rms = np.array([f[0] for f in fits])
    best = int(np.argmin(rms))
    return DelayFit(float(grid[best]), fits[best][1], fits[best][2], grid, rms)


def disturbance_bound(run: Run, noise_bound: float, prior=DEFAULT_PRIOR) -> float:
    """The least ``w >= 0`` [m/s per hold] with which the set of the first-order, undelayed model is not empty.

    ``min w`` over ``(a, b)`` in the prior quadrilateral (``a = exp(-dt/tau)`` in
    ``[a(tau_lo), a(tau_hi)]``, ``k_lo*(1 - a) <= b <= k_hi*(1 - a)``) subject to
    ``|v_{j+1} - a*v_j - b*u_j| <= (1 + a)*noise_bound + w`` on every triple.
    """
    from scipy.optimize import linprog

    if not (math.isfinite(noise_bound) and noise_bound >= 0.0):
        raise IdentificationError(f"noise bound must be a finite number >= 0, got {noise_bound!r}")
    x, u, y, _ = run.triples()
    if x.size < MIN_SAMPLES:
        raise IdentificationError(f"too few samples: {x.size} valid triples, need at least {MIN_SAMPLES}")
    tau_lo, tau_hi, k_lo, k_hi = (float(p) for p in prior)
    a_lo, a_hi = math.exp(-run.dt / tau_lo), math.exp(-run.dt / tau_hi)
    W = noise_bound
    # variables (a, b, w):  y - a x - b u <= (1 + a) W + w  and  -(y - a x - b u) <= (1 + a) W + w
    A_ub = np.concatenate([
        np.column_stack([-x - W, -u, -np.ones_like(x)]),
        np.column_stack([x - W, u, -np.ones_like(x)]),
        [[-k_lo, -1.0, 0.0], [k_hi, 1.0, 0.0]],  # b >= k_lo*(1 - a), b <= k_hi*(1 - a)
    ])
    b_ub = np.concatenate([W - y, W + y, [-k_lo, k_hi]])
    res = linprog([0.0, 0.0, 1.0], A_ub=A_ub, b_ub=b_ub, bounds=[(a_lo, a_hi), (None, None), (0.0, None)],
                  method="highs")
    if res.status != 0:
        raise IdentificationError(f"the disturbance bound's linear programme failed: {res.message}")
    return float(res.x[2])


def odometry_timing(stamp_t, receipt_t) -> dict:
    """Latency (receipt minus stamp: median, largest) and jitter (its spread, largest minus smallest),
    and the odometry's period (median stamp interval) and the spread of its intervals, in s."""
    stamp_t = np.asarray(stamp_t, dtype=float)
    receipt_t = np.asarray(receipt_t, dtype=float)
    keep = np.isfinite(stamp_t) & np.isfinite(receipt_t)
    stamp_t, receipt_t = stamp_t[keep], receipt_t[keep]
    if stamp_t.size < 2:
        raise IdentificationError(f"too few odometry stamps: {stamp_t.size}")
    latency = receipt_t - stamp_t
    intervals = np.diff(np.sort(stamp_t))
    intervals = intervals[intervals > 0.0]
    return dict(
        odom_latency_median=float(np.median(latency)),
        odom_latency_max=float(np.max(latency)),
        odom_jitter=float(np.max(latency) - np.min(latency)),
        odom_period=float(np.median(intervals)) if intervals.size else math.nan,
        odom_period_spread=float(np.max(intervals) - np.min(intervals)) if intervals.size else math.nan,
    )
