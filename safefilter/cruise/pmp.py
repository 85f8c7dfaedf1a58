"""The closed-form PMP law of the cruise-control problem (paper Sec. V; docs/design.md, section 2).

The unconstrained arc of ``J = int_0^T q*(v - v_ref)^2 + r*a^2 dt + h*(v(T) - v_ref)^2`` and the
command ``u*(s) = (v*(s) + tau*a*(s))/k`` that produces it through the model; on the constrained
arc ``u*(s) = (v_f + tau*a_f)/k``. Evaluated in a decaying-exponential basis, accurate to a few ulps
for any ``omega*T`` (``q = 0`` is its linear limit); ``s`` is clipped to ``[0, T]``. Two variants:
``open_loop`` (planned once at arming, the paper) and ``receding`` (re-planned each tick).
The formulas and why this basis: docs/cruise.md ("Implementation notes").
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from safefilter.cruise.params import CruiseParams

# Below this omega the exponential form loses its digits to underflow in
# 1 + rho and 1 - E^2 (both ~ omega); the linear limit is then exact to
# O((omega*T)^2), far below double precision.
_OMEGA_LINEAR = 1e-150


@njit(cache=True, nogil=True)
def omega_of(q, r):
    """``omega = sqrt(q/r)`` [1/s]."""
    return math.sqrt(q / r)


@njit(cache=True, nogil=True)
def pmp_plan(T, omega, r, h):
    """The constants of the open-loop law that depend on neither ``w0`` nor ``s``.

    Returns ``(1 + rho, 1 - rho, E, coef)`` with ``E = exp(-omega*T)`` and
    ``coef = 1/(1 + rho*E^2)`` (so ``A = coef*w0``); for ``omega = 0``
    ``(0, 0, 0, -h/(r + h*T))`` (so ``b = coef*w0``).
    """
    if omega < _OMEGA_LINEAR:
        return 0.0, 0.0, 0.0, -h / (r + h * T)
    ro = r * omega
    one_p = 2.0 * ro / (ro + h)  # 1 + rho
    one_m = 2.0 * h / (ro + h)  # 1 - rho
    E = math.exp(-omega * T)
    e2 = -math.expm1(-2.0 * omega * T)  # 1 - E^2
    return one_p, one_m, E, 1.0 / (e2 + one_p * E * E)


@njit(cache=True, nogil=True)
def pmp_wa_planned(w0, s, T, omega, one_p, one_m, E, coef):
    """:func:`pmp_wa` with the constants of :func:`pmp_plan` (two transcendental calls)."""
    if s > T:
        s = T
    if s < 0.0:
        s = 0.0
    if omega < _OMEGA_LINEAR:
        b = coef * w0
        return w0 + b * s, b
    e_s = math.exp(-omega * s)
    em = math.expm1(-omega * (T - s))  # exp(-omega*(T-s)) - 1, in (-1, 0]
    return pmp_wa_terms(w0, omega, one_p, one_m, E, coef, e_s, em, 1.0 + em)


@njit(cache=True, nogil=True, inline="always")
def pmp_wa_terms(w0, omega, one_p, one_m, E, coef, e_s, em, e_far):
    """:func:`pmp_wa_planned` from its exponentials ``e_s = exp(-omega*s)``,
    ``em = expm1(-omega*(T - s))`` and ``e_far = exp(-omega*(T - s)) = 1 + em``
    (``omega > 0``), however they were obtained (the compiled tick advances them by a
    recurrence when ``s`` advances by ``dt``, ``e_far`` multiplicatively: ``1 + em``
    loses its relative accuracy where it is small)."""
    far = E * e_far  # exp(-omega*(2T - s)) <= 1
    gap = -em * (2.0 + em)  # 1 - exp(-2*omega*(T - s)) >= 0, no cancellation
    A = w0 * coef
    return A * (e_s * gap + one_p * far), -omega * A * (e_s * gap + one_m * far)


@njit(cache=True, nogil=True)
def pmp_wa(w0, s, T, omega, r, h):
    """Open-loop arc at time ``s`` from arming: ``(w*(s), a*(s))``.

    ``w* = v* - v_ref`` [m/s], ``a* = dv*/ds`` [m/s^2]; ``w0 = v(0) - v_ref``.
    ``s`` is clipped to ``[0, T]`` (the law holds its value at ``T``).
    """
    one_p, one_m, E, coef = pmp_plan(T, omega, r, h)
    return pmp_wa_planned(w0, s, T, omega, one_p, one_m, E, coef)


@njit(cache=True, nogil=True)
def pmp_a0(w0, H, omega, r, h):
    """Initial acceleration ``a*(0)`` of the law planned from ``w0`` over horizon ``H``.

    ``a*(0) = omega*B = -omega*w0*(eta + tanh(omega*H))/(1 + eta*tanh(omega*H))``
    with ``eta = h/(r*omega)``; this is the receding-horizon nominal
    (``H = T - s``, clipped to ``>= 0``).
    """
    if H < 0.0:
        H = 0.0
    if omega < _OMEGA_LINEAR:
        return -h * w0 / (r + h * H)
    ro = r * omega
    one_p = 2.0 * ro / (ro + h)
    one_m = 2.0 * h / (ro + h)
    m = -math.expm1(-2.0 * omega * H)  # 1 - exp(-2*omega*H)
    e2 = 1.0 - m
    return -omega * w0 * (m + one_m * e2) / (m + one_p * e2)


@njit(cache=True, nogil=True)
def _wa_many(w0, s, T, omega, r, h, out_w, out_a):
    for i in range(s.shape[0]):
        out_w[i], out_a[i] = pmp_wa(w0, s[i], T, omega, r, h)


def _as_times(s):
    arr = np.asarray(s, dtype=np.float64)
    if np.isnan(arr).any():
        raise ValueError("s must not be NaN")
    return arr


def _check_params(params):
    if not isinstance(params, CruiseParams):
        raise ValueError(f"params must be a CruiseParams, got {type(params).__name__}")


def _check_finite(name, value):
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def pmp_B(v0: float, params: CruiseParams) -> float:
    """The paper's coefficient ``B`` (eq. cc-B) for ``w0 = v0 - v_ref``, ``omega > 0``.

    Computed as ``B = -w0*(eta + tanh(omega*T))/(1 + eta*tanh(omega*T))``,
    ``eta = h/(r*omega)``, which is finite for any ``omega*T``.
    ``q = 0`` has no ``B`` (the ``sinh`` basis degenerates): ``ValueError``.
    """
    _check_params(params)
    w0 = _check_finite("v0", v0) - params.v_ref
    omega = omega_of(params.q, params.r)
    if omega < _OMEGA_LINEAR:
        raise ValueError("q must be > 0 for B to exist (omega = sqrt(q/r) = 0)")
    # a*(0) = omega*B; pmp_a0 evaluates it in the overflow-free form.
    return pmp_a0(w0, params.T, omega, params.r, params.h) / omega


def _wa(s, v0, params):
    _check_params(params)
    w0 = _check_finite("v0", v0) - params.v_ref
    arr = _as_times(s)
    flat = np.ascontiguousarray(arr.reshape(-1))
    w = np.empty_like(flat)
    a = np.empty_like(flat)
    _wa_many(w0, flat, params.T, omega_of(params.q, params.r), params.r, params.h, w, a)
    if arr.ndim == 0:
        return float(w[0]), float(a[0])
    return w.reshape(arr.shape), a.reshape(arr.shape)


def v_star(s, v0: float, params: CruiseParams):
    """Planned velocity ``v*(s) = v_ref + w0*cosh(omega*s) + B*sinh(omega*s)`` [m/s].

    ``s`` (scalar or array) [s] from arming, clipped to ``[0, T]``; ``v0 = v(0)``.
    """
    w, _ = _wa(s, v0, params)
    return w + params.v_ref


def a_star(s, v0: float, params: CruiseParams):
    """Planned acceleration ``a*(s) = omega*(w0*sinh(omega*s) + B*cosh(omega*s))`` [m/s^2]."""
    return _wa(s, v0, params)[1]


def u_unconstrained(s, v0: float, params: CruiseParams):
    """Open-loop unconstrained arc ``u*(s) = (v*(s) + tau*a*(s))/k`` (not clamped to ``U``)."""
    w, a = _wa(s, v0, params)
    return (w + params.v_ref + params.tau * a) / params.k


def u_receding(s, v: float, params: CruiseParams):
    """Receding-horizon arc: the law re-planned from the measured ``v`` over ``T - s``.

    ``u = (v + tau*a*(0; w0 = v - v_ref, H = T - s))/k`` (not clamped to ``U``).
    """
    _check_params(params)
    v = _check_finite("v", v)
    arr = _as_times(s)
    omega = omega_of(params.q, params.r)
    flat = arr.reshape(-1)
    a = np.array([pmp_a0(v - params.v_ref, params.T - si, omega, params.r, params.h) for si in flat])
    u = (v + params.tau * a) / params.k
    return float(u[0]) if arr.ndim == 0 else u.reshape(arr.shape)


def u_constrained(v_f, a_f, params: CruiseParams):
    """Constrained arc ``u*(s) = (v_f + tau*a_f)/k``: copy the front car (not clamped)."""
    _check_params(params)
    u = (np.asarray(v_f, dtype=np.float64) + params.tau * np.asarray(a_f, dtype=np.float64)) / params.k
    return float(u) if u.ndim == 0 else u
