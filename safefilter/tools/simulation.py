"""Closed-loop simulation of the cruise-control filter on the exact plant.

:func:`simulate` runs ``CruiseFilter.step`` at ``t_i = i*dt`` on measurements (the ego with optional
uniform bounded noise), holds each command over ``dt`` on the true plant (exact zero-order hold) and
integrates the paper's ``J_act`` exactly within each hold. Details: docs/cruise.md ("Simulation and
the paper's experiment", "Implementation notes").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from safefilter.names import BACKENDS, MODES
from safefilter.cruise.params import CruiseParams, Scenario
from safefilter.cruise.plant import front_state, step_cost, zoh_step

__all__ = ["Trajectory", "simulate", "controller_params", "rollout"]

@dataclass
class Trajectory:
    """One closed-loop run. ``N`` ticks; sampled arrays include the final state at ``N*dt``.

    Length ``N + 1`` (samples at ``t_i = i*dt``, ``i = 0..N``): ``t, p, v, p_f, v_f, a_f, c, c_dot``
    (the true state) with ``c = delta - xi*(p_f - p)`` and ``c_dot = xi*(v - v_f)``;
    ``p_meas, v_meas``: what the filter measured (with the scenario's noise).
    ``box`` (``N x 4``): the filter's ``parameter_box()`` after each tick (the set
    the rows of that tick used, in ``adaptive`` mode); ``falsified``: the
    filter's ``model_falsified`` at the end.
    Length ``N`` (ticks, command held over ``[t_i, t_i + dt)``): ``u_nom, u, status``
    (``safefilter.core`` codes) and ``slack`` (the tick's largest row violation, 0 when feasible).
    ``J_act``: the plant's exact cost (module docstring).
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    p_f: np.ndarray
    v_f: np.ndarray
    a_f: np.ndarray
    c: np.ndarray
    c_dot: np.ndarray
    u_nom: np.ndarray
    u: np.ndarray
    status: np.ndarray
    slack: np.ndarray
    J_act: float
    mode: str
    p_meas: np.ndarray = field(repr=False)
    v_meas: np.ndarray = field(repr=False)
    box: np.ndarray = field(repr=False)
    falsified: bool
    controller: tuple[float, float]
    plant: tuple[float, float]
    params: CruiseParams = field(repr=False)
    #: ``nominal="predictive"``: ticks whose horizon QP fell back to the PMP law.
    horizon_fallbacks: int = 0
    #: ``invariant="braking"``: ticks whose rows fell back to the lag rows (docs/design.md 4.7).
    braking_fallbacks: int = 0

    @property
    def max_c(self) -> float:
        """Largest sampled ``c`` [m]; ``> 0`` means the gap fell below ``delta/xi``."""
        return float(np.max(self.c))

    @property
    def n_violations(self) -> int:
        """Samples (of ``N + 1``) with ``c > 0``."""
        return int(np.count_nonzero(self.c > 0.0))

    @property
    def final_gap(self) -> float:
        """``p_f - p`` at the end [m]."""
        return float(self.p_f[-1] - self.p[-1])

    def first_tick(self, condition: np.ndarray) -> float | None:
        """Time of the first tick where ``condition`` (length ``N`` or ``N + 1``) holds, else ``None``."""
        idx = np.flatnonzero(np.asarray(condition)[: len(self.u)])
        return float(self.t[idx[0]]) if idx.size else None


def controller_params(scenario: Scenario, controller=None, params: CruiseParams | None = None) -> CruiseParams:
    """The controller's :class:`CruiseParams`: ``params`` (default ``scenario.params``), with the
    model replaced by ``controller = (tau, k)`` when given. Bad values raise ``ValueError``."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if params is None:
        params = scenario.params
    elif not isinstance(params, CruiseParams):
        raise ValueError(f"params must be a CruiseParams or None, got {type(params).__name__}")
    if controller is not None:
        try:
            tau, k = (float(x) for x in controller)
        except (TypeError, ValueError):
            raise ValueError(f"controller must be a pair (tau, k) of positive numbers, got {controller!r}") from None
        if not (math.isfinite(tau) and math.isfinite(k) and tau > 0.0 and k > 0.0):
            raise ValueError(f"controller must be a pair (tau, k) of positive numbers, got {controller!r}")
        params = params.replace(tau=tau, k=k)
    return params


def simulate(
    scenario: Scenario,
    mode: str = "hocbf",
    controller=None,
    backend: str = "numba",
    params: CruiseParams | None = None,
) -> Trajectory:
    """Run ``CruiseFilter(params, mode, backend)`` in closed loop on the scenario's plant.

    ``controller = (tau, k)`` overrides the controller's model (the plant is
    always ``(scenario.tau_hat, scenario.k_hat)``); ``params`` replaces
    ``scenario.params`` for the controller and the constraint. E.g.
    ``simulate(PAPER, mode="paper", controller=(0.3, 1.2))`` is the paper's
    model-based run, ``controller=(0.1, 1.4)`` its "optimal" run.

    Raises ``ValueError`` naming the field for an unknown ``mode`` or
    ``backend``, a bad ``controller`` or a horizon shorter than one tick.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    cp = controller_params(scenario, controller, params)
    dt, n = cp.dt, int(round(cp.T / cp.dt))
    if n < 1:
        raise ValueError(f"T must be at least one sample time dt={dt!r}, got T={cp.T!r}")

    from safefilter.cruise.filter import CruiseFilter  # numba kernels load on first simulation

    filt = CruiseFilter(cp, mode=mode, backend=backend)
    filt.reset(v0=scenario.v0)

    tau_hat, k_hat, front = scenario.tau_hat, scenario.k_hat, scenario.front
    t = np.arange(n + 1) * dt
    p = np.empty(n + 1)
    v = np.empty(n + 1)
    pf = np.empty(n + 1)
    vf = np.empty(n + 1)
    af = np.empty(n + 1)
    u_nom = np.empty(n)
    u = np.empty(n)
    status = np.empty(n, dtype=np.int64)
    slack = np.zeros(n)
    p[0], v[0] = scenario.p0, scenario.v0
    # the noise is drawn up front, so that a run is a function of (scenario, seed)
    rng = np.random.default_rng(scenario.seed)
    n_p = rng.uniform(-1.0, 1.0, n + 1) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, n + 1) * scenario.v_noise
    box = np.empty((n, 4))
    p_meas = np.empty(n + 1)
    v_meas = np.empty(n + 1)
    cost = 0.0
    for i in range(n + 1):
        pf[i], vf[i], af[i] = front_state(front, t[i])
        p_meas[i], v_meas[i] = p[i] + n_p[i], v[i] + n_v[i]
        if i == n:
            break
        res = filt.step(float(t[i]), float(p_meas[i]), float(v_meas[i]), float(pf[i]), float(vf[i]), float(af[i]))
        u[i], u_nom[i], status[i] = res.u, res.u_nom, res.status
        box[i] = filt.parameter_box()
        s = np.asarray(res.slack, dtype=float)
        slack[i] = float(np.max(s)) if s.size else 0.0
        cost += step_cost(v[i], u[i], dt, tau_hat, k_hat, cp.q, cp.r, cp.v_ref)
        p[i + 1], v[i + 1] = zoh_step(p[i], v[i], u[i], dt, tau_hat, k_hat)
    cost += cp.h * (v[n] - cp.v_ref) ** 2
    return Trajectory(
        t=t,
        p=p,
        v=v,
        p_f=pf,
        v_f=vf,
        a_f=af,
        c=cp.delta - cp.xi * (pf - p),
        c_dot=cp.xi * (v - vf),
        u_nom=u_nom,
        u=u,
        status=status,
        slack=slack,
        J_act=float(cost),
        mode=mode,
        p_meas=p_meas,
        v_meas=v_meas,
        box=box,
        falsified=filt.model_falsified,
        controller=(cp.tau, cp.k),
        plant=(tau_hat, k_hat),
        params=cp,
        horizon_fallbacks=filt.horizon_fallbacks,
        braking_fallbacks=filt.braking_fallbacks,
    )


def rollout(scenario: Scenario, u, params: CruiseParams | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Open-loop run of the input sequence ``u`` (length ``N``) on the scenario's plant.

    Returns ``(p, v, J_act)`` with ``p, v`` of length ``N + 1`` (exact ZOH) and the
    exact plant cost of the module docstring; ``params`` defaults to ``scenario.params``.
    """
    cp = controller_params(scenario, None, params)
    u = np.asarray(u, dtype=float)
    if u.ndim != 1 or u.size < 1 or not np.all(np.isfinite(u)):
        raise ValueError(f"u must be a non-empty 1-D array of finite numbers, got shape {u.shape}")
    n = u.size
    p = np.empty(n + 1)
    v = np.empty(n + 1)
    p[0], v[0] = scenario.p0, scenario.v0
    cost = 0.0
    for i in range(n):
        cost += step_cost(v[i], u[i], cp.dt, scenario.tau_hat, scenario.k_hat, cp.q, cp.r, cp.v_ref)
        p[i + 1], v[i + 1] = zoh_step(p[i], v[i], u[i], cp.dt, scenario.tau_hat, scenario.k_hat)
    return p, v, float(cost + cp.h * (v[n] - cp.v_ref) ** 2)
