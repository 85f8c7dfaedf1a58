"""The ego robot's plant and the front car, in closed form.

The plant ``p' = v``, ``v' = (k*u - v)/tau`` under zero-order hold, integrated exactly over a hold
(:func:`zoh_step`, without cancellation for tiny ``dt/tau``), the stage cost of ``J_act`` over one
hold in closed form (:func:`step_cost`), and the front car's exact piecewise-polynomial motion
(:func:`front_state`, right-continuous acceleration). Pure functions that broadcast over numpy
arrays. The formulas: docs/cruise.md ("Implementation notes").
"""

from __future__ import annotations

import math

import numpy as np

from safefilter.cruise.params import FrontCar

__all__ = [
    "zoh_step",
    "zoh_matrices",
    "step_cost",
    "step_cost_matrix",
    "front_state",
    "front_trajectory",
]

# Below this x = dt/tau the series of x - (1 - exp(-x)) is used; its first
# dropped term, x^8/8!, is below 1e-16 of the result there.
_SERIES_X = 1e-2


def _x_minus_one_minus_e(x):
    """``x - (1 - exp(-x)) = x + expm1(-x)``, accurate to full precision for every ``x >= 0``."""
    x = np.asarray(x, dtype=float)
    direct = x + np.expm1(-x)
    # Horner form of x^2/2 - x^3/6 + x^4/24 - x^5/120 + x^6/720 - x^7/5040.
    series = x * x * (1 / 2 - x * (1 / 6 - x * (1 / 24 - x * (1 / 120 - x * (1 / 720 - x / 5040)))))
    out = np.where(x < _SERIES_X, series, direct)
    return out[()] if out.ndim == 0 else out


def zoh_step(p, v, u, dt, tau, k):
    """Exact state after holding ``u`` for ``dt`` seconds: ``(p(dt), v(dt))``.

    Solves ``p' = v, v' = (k*u - v)/tau`` in closed form (see the module
    docstring). ``dt >= 0``, ``tau > 0``; inputs broadcast like numpy arrays.
    """
    x = np.divide(dt, tau)
    v_ss = np.multiply(k, u)
    d = np.subtract(v, v_ss)
    v_next = np.add(v, d * np.expm1(-x))  # v_ss + d*e = v + d*(e - 1)
    p_next = p + np.multiply(v, dt) - d * np.multiply(tau, _x_minus_one_minus_e(x))
    if np.ndim(p_next) == 0 and np.ndim(v_next) == 0:
        return float(p_next), float(v_next)
    return p_next, v_next


def zoh_matrices(dt: float, tau: float, k: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the exact discretisation ``x_{i+1} = A x_i + B u_i``, ``x = [p, v]``.

    ``A = [[1, tau*(1 - e)], [0, e]]``, ``B = [k*(dt - tau*(1 - e)), k*(1 - e)]``,
    ``e = exp(-dt/tau)`` (i.e. ``expm`` of the augmented matrix, in closed form).
    """
    x = dt / tau
    one_minus_e = -math.expm1(-x)
    A = np.array([[1.0, tau * one_minus_e], [0.0, 1.0 - one_minus_e]])
    B = np.array([k * tau * float(_x_minus_one_minus_e(x)), k * one_minus_e])
    return A, B


def step_cost(v, u, dt, tau, k, q, r, v_ref):
    """Exact ``int_0^dt q*(v(t) - v_ref)^2 + r*a(t)^2 dt`` for the hold of ``u`` from speed ``v``.

    ``a = (k*u - v)/tau`` is the plant's acceleration along the exact in-step
    trajectory (closed form, module docstring); ``p`` does not enter.
    """
    x = np.divide(dt, tau)
    one_minus_e = -np.expm1(-x)
    one_minus_e2 = -np.expm1(-2.0 * x)
    v_ss = np.multiply(k, u)
    w = v_ss - v_ref
    d = np.subtract(v, v_ss)
    out = q * (w * w * dt + 2.0 * w * d * tau * one_minus_e + d * d * tau / 2.0 * one_minus_e2) + (
        r * d * d / (2.0 * tau) * one_minus_e2
    )
    return float(out) if np.ndim(out) == 0 else out


def step_cost_matrix(dt: float, tau: float, k: float, q: float, r: float, v_ref: float) -> np.ndarray:
    """Symmetric ``M`` (3x3) with ``step_cost(v, u, ...) = z^T M z`` for ``z = [v, u, 1]``.

    From the closed form: ``w = [0, k, -v_ref] . z``, ``d = [1, -k, 0] . z`` and
    ``M = q*dt*w w^T + q*tau*(1 - e)*(w d^T + d w^T) + (q*tau/2 + r/(2*tau))*(1 - e^2)*d d^T``.
    """
    x = dt / tau
    one_minus_e = -math.expm1(-x)
    one_minus_e2 = -math.expm1(-2.0 * x)
    w = np.array([0.0, k, -v_ref])
    d = np.array([1.0, -k, 0.0])
    return (
        q * dt * np.outer(w, w)
        + q * tau * one_minus_e * (np.outer(w, d) + np.outer(d, w))
        + (q * tau / 2.0 + r / (2.0 * tau)) * one_minus_e2 * np.outer(d, d)
    )


def front_state(front: FrontCar, t: float) -> tuple[float, float, float]:
    """The front car's exact ``(p_f, v_f, a_f)`` at time ``t`` [s].

    ``constant``: ``p_f = p0 + v0*t``. ``braking``: constant until ``t_brake``,
    then ``a_f = -decel`` until it stops at ``t_brake + v0/decel`` and stands.
    ``stop_and_go``: as ``braking``, stands for ``stop_duration``, then
    ``a_f = +decel`` back to ``v0`` and cruises. Before ``t = 0`` the car is
    taken to cruise at ``v0``. ``a_f`` is right-continuous at breakpoints.
    """
    t = float(t)
    p0, v0, dec = front.p0, front.v0, front.decel
    if front.profile == "constant" or t < front.t_brake:
        return p0 + v0 * t, v0, 0.0
    t_b = front.t_brake
    p_b = p0 + v0 * t_b
    t_stop = t_b + v0 / dec
    if t < t_stop:
        s = t - t_b
        return p_b + v0 * s - 0.5 * dec * s * s, v0 - dec * s, -dec
    p_stop = p_b + 0.5 * v0 * v0 / dec
    t_go = t_stop + front.stop_duration
    if front.profile == "braking" or t < t_go or v0 == 0.0:
        return p_stop, 0.0, 0.0
    t_cruise = t_go + v0 / dec
    if t < t_cruise:
        s = t - t_go
        return p_stop + 0.5 * dec * s * s, dec * s, dec
    return p_stop + 0.5 * v0 * v0 / dec + v0 * (t - t_cruise), v0, 0.0


def front_trajectory(front: FrontCar, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`front_state` over an array of times: arrays ``(p_f, v_f, a_f)``."""
    t = np.asarray(t, dtype=float)
    out = np.array([front_state(front, ti) for ti in t.ravel()], dtype=float).reshape(t.shape + (3,))
    return out[..., 0], out[..., 1], out[..., 2]
