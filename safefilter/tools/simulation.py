"""Closed-loop simulation of the cruise-control filter on the exact plant.

:func:`simulate` runs ``CruiseFilter.step`` at ``t_i = i*dt`` on measurements (the ego with optional
uniform bounded noise), holds each command over ``dt`` on the true plant (exact zero-order hold) and
integrates the paper's ``J_act`` exactly within each hold. Details: docs/cruise.md ("Simulation and
the paper's experiment", "Implementation notes").

A scenario with the real robot's conditions (a command delay, a second pole, odometry latency or a
rate of its own: ``Scenario.realistic``) runs instead on :class:`safefilter.cruise.true_plant.TruePlant`,
exact between events, the filter given the newest odometry that has arrived (docs/realism.md);
``c`` is also checked at :data:`FINE` points per hold (``Trajectory.c_fine``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from safefilter.names import BACKENDS, MODES
from safefilter.cruise.params import CruiseParams, Scenario
from safefilter.cruise.plant import front_state, front_trajectory, step_cost, zoh_step
from safefilter.cruise.true_plant import TruePlant

__all__ = ["Trajectory", "simulate", "simulate_law", "controller_params", "rollout"]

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
    #: ``c`` at ``FINE`` points per hold, ``t_fine = j*dt/FINE``, ``j = 0 .. N*FINE`` (samples included).
    t_fine: np.ndarray | None = field(default=None, repr=False)
    c_fine: np.ndarray | None = field(default=None, repr=False)
    #: Length ``N + 1``: the stamp of the odometry the filter was given at each tick (``t`` when exact).
    odom_stamp: np.ndarray | None = field(default=None, repr=False)
    #: ``adaptive``, ``falsify_recovery="relearn"``: falsifications recovered from (docs/design.md 6.4).
    recoveries: int = 0

    @property
    def max_c(self) -> float:
        """Largest sampled ``c`` [m]; ``> 0`` means the gap fell below ``delta/xi``."""
        return float(np.max(self.c))

    @property
    def max_c_between(self) -> float:
        """Largest ``c`` [m] over the samples and ``FINE`` points per hold."""
        return float(max(np.max(self.c), np.max(self.c_fine)))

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
    command=None,
) -> Trajectory:
    """Run ``CruiseFilter(params, mode, backend)`` in closed loop on the scenario's plant.

    ``controller = (tau, k)`` overrides the controller's model (the plant is
    always ``(scenario.tau_hat, scenario.k_hat)``); ``params`` replaces
    ``scenario.params`` for the controller and the constraint. E.g.
    ``simulate(PAPER, mode="paper", controller=(0.3, 1.2))`` is the paper's
    model-based run, ``controller=(0.1, 1.4)`` its "optimal" run.
    ``command``: an external nominal command filtered each tick
    (``CruiseFilter.filter_command``) instead of the filter's own law: a number
    (e.g. ``params.u_max``, a controller that always pushes) or a function of
    the tick time.

    A scenario with the real robot's conditions (``Scenario.realistic``: a
    command delay, a second pole, odometry latency or a rate of its own) runs on
    :class:`safefilter.cruise.true_plant.TruePlant` (docs/realism.md).

    Raises ``ValueError`` naming the field for an unknown ``mode`` or
    ``backend``, a bad ``controller`` or ``command``, or a horizon shorter than one tick.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    cp = controller_params(scenario, controller, params)
    dt, n = cp.dt, int(round(cp.T / cp.dt))
    if n < 1:
        raise ValueError(f"T must be at least one sample time dt={dt!r}, got T={cp.T!r}")
    nominal = _command(command)

    from safefilter.cruise.filter import CruiseFilter  # numba kernels load on first simulation

    filt = CruiseFilter(cp, mode=mode, backend=backend)
    filt.reset(v0=scenario.v0)

    def tick(t_i, p_m, v_m, pf_i, vf_i, af_i, stamp=None):
        # the real robot's row is told the odometry's age, as the node tells it from the stamp
        age = 0.0 if stamp is None else t_i - stamp
        if nominal is None:
            return filt.step(t_i, p_m, v_m, pf_i, vf_i, af_i, age)
        return filt.filter_command(nominal(t_i), p_m, v_m, pf_i, vf_i, af_i, age)

    if scenario.realistic:
        out = _run_true_plant(scenario, cp, n, filt, tick, with_stamp=cp.real_rows)
    else:
        out = _run_ideal(scenario, cp, n, filt, tick)
    return Trajectory(
        t=out["t"],
        p=out["p"],
        v=out["v"],
        p_f=out["pf"],
        v_f=out["vf"],
        a_f=out["af"],
        c=cp.delta - cp.xi * (out["pf"] - out["p"]),
        c_dot=cp.xi * (out["v"] - out["vf"]),
        u_nom=out["u_nom"],
        u=out["u"],
        status=out["status"],
        slack=out["slack"],
        J_act=float(out["cost"]),
        mode=mode,
        p_meas=out["p_meas"],
        v_meas=out["v_meas"],
        box=out["box"],
        falsified=filt.model_falsified,
        controller=(cp.tau, cp.k),
        plant=(scenario.tau_hat, scenario.k_hat),
        params=cp,
        horizon_fallbacks=filt.horizon_fallbacks,
        braking_fallbacks=filt.braking_fallbacks,
        t_fine=out["t_fine"],
        c_fine=out["c_fine"],
        odom_stamp=out["odom_stamp"],
        recoveries=filt.model_recoveries,
    )


#: Points per hold at which ``c`` is checked between samples (``Trajectory.c_fine``).
FINE = 20


def _command(command):
    """The external nominal command as a function of the tick time (``None``: the filter's own law)."""
    if command is None or callable(command):
        return command
    try:
        value = float(command)
    except (TypeError, ValueError):
        raise ValueError(f"command must be None, a number or a function of t, got {command!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"command must be finite, got {command!r}")
    return lambda t: value


def _arrays(n):
    return dict(
        t=np.arange(n + 1) * 0.0, p=np.empty(n + 1), v=np.empty(n + 1), pf=np.empty(n + 1), vf=np.empty(n + 1),
        af=np.empty(n + 1), u_nom=np.empty(n), u=np.empty(n), status=np.empty(n, dtype=np.int64), slack=np.zeros(n),
        box=np.empty((n, 4)), p_meas=np.empty(n + 1), v_meas=np.empty(n + 1), cost=0.0,
    )


def _record(out, i, res, filt):
    out["u"][i], out["u_nom"][i], out["status"][i] = res.u, res.u_nom, res.status
    out["box"][i] = filt.parameter_box()
    s = np.asarray(res.slack, dtype=float)
    out["slack"][i] = float(np.max(s)) if s.size else 0.0


def _run_ideal(scenario, cp, n, filt, tick):
    """The paper's plant measured at the tick: closed-form ZOH per hold."""
    dt = cp.dt
    tau_hat, k_hat, front = scenario.tau_hat, scenario.k_hat, scenario.front
    out = _arrays(n)
    t = out["t"] = np.arange(n + 1) * dt
    p, v, pf, vf, af = out["p"], out["v"], out["pf"], out["vf"], out["af"]
    p[0], v[0] = scenario.p0, scenario.v0
    # the noise is drawn up front, so that a run is a function of (scenario, seed)
    rng = np.random.default_rng(scenario.seed)
    n_p = rng.uniform(-1.0, 1.0, n + 1) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, n + 1) * scenario.v_noise
    cost = 0.0
    for i in range(n + 1):
        pf[i], vf[i], af[i] = front_state(front, t[i])
        out["p_meas"][i], out["v_meas"][i] = p[i] + n_p[i], v[i] + n_v[i]
        if i == n:
            break
        res = tick(float(t[i]), float(out["p_meas"][i]), float(out["v_meas"][i]), float(pf[i]), float(vf[i]),
                   float(af[i]))
        _record(out, i, res, filt)
        cost += step_cost(v[i], out["u"][i], dt, tau_hat, k_hat, cp.q, cp.r, cp.v_ref)
        p[i + 1], v[i + 1] = zoh_step(p[i], v[i], out["u"][i], dt, tau_hat, k_hat)
    out["cost"] = cost + cp.h * (v[n] - cp.v_ref) ** 2
    # c between samples: the same closed form from each sample over a fraction of the hold
    frac = np.arange(FINE) * (dt / FINE)
    p_in, _ = zoh_step(p[:n, None], v[:n, None], out["u"][:, None], frac[None, :], tau_hat, k_hat)
    out["t_fine"] = (np.arange(n * FINE + 1) / FINE) * dt  # ticks at exactly i*dt
    pf_fine, _, _ = front_trajectory(front, out["t_fine"])
    p_fine = np.append(np.asarray(p_in).ravel(), p[n])
    out["c_fine"] = cp.delta - cp.xi * (pf_fine - p_fine)
    out["odom_stamp"] = t.copy()
    return out


def _odometry(scenario, n, dt, rng):
    """Stamps, arrival times and noise of the odometry messages (docs/realism.md)."""
    latency, jitter = scenario.odom_latency, scenario.odom_jitter
    if scenario.odom_rate == 0.0:
        # one message per tick, arriving with it: stamped latency (+ jitter) before the tick
        count = n + 1
        n_p = rng.uniform(-1.0, 1.0, count) * scenario.p_noise
        n_v = rng.uniform(-1.0, 1.0, count) * scenario.v_noise
        extra = rng.uniform(0.0, 1.0, count) * jitter if jitter > 0.0 else np.zeros(count)
        arrival = np.arange(count) * dt
        return arrival - latency - extra, arrival, n_p, n_v
    period = 1.0 / scenario.odom_rate
    first = -int(math.ceil((latency + jitter) / period)) - 1
    last = int(math.floor(n * dt / period)) + 1
    stamp = np.arange(first, last + 1) * period
    count = stamp.size
    n_p = rng.uniform(-1.0, 1.0, count) * scenario.p_noise
    n_v = rng.uniform(-1.0, 1.0, count) * scenario.v_noise
    extra = rng.uniform(0.0, 1.0, count) * jitter if jitter > 0.0 else np.zeros(count)
    return stamp, stamp + latency + extra, n_p, n_v


def simulate_law(scenario: Scenario, law, params: CruiseParams | None = None) -> Trajectory:
    """Closed loop of a controller written in Python on the scenario's true plant (a prototype's).

    ``law.step(t, stamp, p, v, p_f, v_f, a_f)`` returns ``(u, u_nom, status)``: the tick time, the
    odometry's stamp and measured state, the front's state at the tick. ``law.parameter_box()``
    is recorded in ``box``. Trajectory fields as :func:`simulate` (``falsified`` False, no fallbacks)."""
    cp = controller_params(scenario, None, params)
    n = int(round(cp.T / cp.dt))
    if n < 1:
        raise ValueError(f"T must be at least one sample time dt={cp.dt!r}, got T={cp.T!r}")

    class _Result:
        __slots__ = ("u", "u_nom", "status", "slack")

    def tick(t_i, p_m, v_m, pf_i, vf_i, af_i, stamp):
        res = _Result()
        res.u, res.u_nom, res.status = law.step(t_i, stamp, p_m, v_m, pf_i, vf_i, af_i)
        res.slack = 0.0
        return res

    out = _run_true_plant(scenario, cp, n, law, tick, with_stamp=True)
    return Trajectory(
        t=out["t"], p=out["p"], v=out["v"], p_f=out["pf"], v_f=out["vf"], a_f=out["af"],
        c=cp.delta - cp.xi * (out["pf"] - out["p"]), c_dot=cp.xi * (out["v"] - out["vf"]), u_nom=out["u_nom"],
        u=out["u"], status=out["status"], slack=out["slack"], J_act=float(out["cost"]), mode="law",
        p_meas=out["p_meas"], v_meas=out["v_meas"], box=out["box"], falsified=False, controller=(cp.tau, cp.k),
        plant=(scenario.tau_hat, scenario.k_hat), params=cp, t_fine=out["t_fine"], c_fine=out["c_fine"],
        odom_stamp=out["odom_stamp"],
    )


def _run_true_plant(scenario, cp, n, filt, tick, with_stamp=False):
    """The real robot: :class:`TruePlant`, stale odometry at its own rate, ``c`` checked ``FINE`` times a hold."""
    dt = cp.dt
    plant = TruePlant(scenario.tau_hat, scenario.k_hat, scenario.tau2, scenario.cmd_delay, scenario.p0, scenario.v0,
                      cp.q, cp.r, cp.v_ref)
    out = _arrays(n)
    rng = np.random.default_rng(scenario.seed)
    stamp, arrival, n_p, n_v = _odometry(scenario, n, dt, rng)
    measured = np.full((stamp.size, 2), np.nan)
    for j in np.flatnonzero(stamp <= 0.0):
        measured[j] = plant.before_start(stamp[j])
    later = np.flatnonzero(stamp > 0.0)
    later = later[np.argsort(stamp[later], kind="stable")]
    by_arrival = np.argsort(arrival, kind="stable")
    next_stamp = next_arrival = 0
    newest = -1  # the message with the latest stamp among those arrived
    t_fine = (np.arange(n * FINE + 1) / FINE) * dt  # ticks at exactly i*dt
    pf_fine, _, _ = front_trajectory(scenario.front, t_fine)
    c_fine = np.empty(t_fine.size)
    odom_stamp = np.empty(n + 1)
    for f, t_f in enumerate(t_fine):
        while next_stamp < later.size and stamp[later[next_stamp]] <= t_f + 1e-12:
            j = later[next_stamp]
            plant.advance(stamp[j])
            measured[j] = plant.p, plant.v
            next_stamp += 1
        plant.advance(t_f)
        c_fine[f] = cp.delta - cp.xi * (pf_fine[f] - plant.p)
        if f % FINE:
            continue
        i = f // FINE
        t_i = float(t_f)
        out["t"][i] = t_i
        out["p"][i], out["v"][i] = plant.p, plant.v
        out["pf"][i], out["vf"][i], out["af"][i] = front_state(scenario.front, t_i)
        while next_arrival < by_arrival.size and arrival[by_arrival[next_arrival]] <= t_i + 1e-12:
            j = by_arrival[next_arrival]
            if newest < 0 or stamp[j] > stamp[newest]:
                newest = j
            next_arrival += 1
        if newest < 0:  # nothing has arrived yet: the oldest message is what the robot had
            newest = int(np.argmin(stamp))
        odom_stamp[i] = stamp[newest]
        out["p_meas"][i] = measured[newest, 0] + n_p[newest]
        out["v_meas"][i] = measured[newest, 1] + n_v[newest]
        if i == n:
            break
        args = (t_i, float(out["p_meas"][i]), float(out["v_meas"][i]), float(out["pf"][i]), float(out["vf"][i]),
                float(out["af"][i]))
        res = tick(*args, float(odom_stamp[i])) if with_stamp else tick(*args)
        _record(out, i, res, filt)
        plant.command(t_i, float(out["u"][i]))
    out["cost"] = plant.cost + cp.h * (out["v"][n] - cp.v_ref) ** 2
    out["t_fine"], out["c_fine"], out["odom_stamp"] = t_fine, c_fine, odom_stamp
    return out


def rollout(scenario: Scenario, u, params: CruiseParams | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Open-loop run of the input sequence ``u`` (length ``N``) on the scenario's plant.

    Returns ``(p, v, J_act)`` with ``p, v`` of length ``N + 1`` (exact ZOH) and the
    exact plant cost of the module docstring; ``params`` defaults to ``scenario.params``.
    A command delay or a second pole (``Scenario.cmd_delay, tau2``) runs on
    :class:`~safefilter.cruise.true_plant.TruePlant` (``u_i`` sent at ``t_i``).
    """
    cp = controller_params(scenario, None, params)
    u = np.asarray(u, dtype=float)
    if u.ndim != 1 or u.size < 1 or not np.all(np.isfinite(u)):
        raise ValueError(f"u must be a non-empty 1-D array of finite numbers, got shape {u.shape}")
    n = u.size
    p = np.empty(n + 1)
    v = np.empty(n + 1)
    p[0], v[0] = scenario.p0, scenario.v0
    if scenario.cmd_delay > 0.0 or scenario.tau2 > 0.0:
        plant = TruePlant(scenario.tau_hat, scenario.k_hat, scenario.tau2, scenario.cmd_delay, scenario.p0,
                          scenario.v0, cp.q, cp.r, cp.v_ref)
        for i in range(n):
            plant.command(i * cp.dt, u[i])
            plant.advance((i + 1) * cp.dt)
            p[i + 1], v[i + 1] = plant.p, plant.v
        return p, v, float(plant.cost + cp.h * (v[n] - cp.v_ref) ** 2)
    cost = 0.0
    for i in range(n):
        cost += step_cost(v[i], u[i], cp.dt, scenario.tau_hat, scenario.k_hat, cp.q, cp.r, cp.v_ref)
        p[i + 1], v[i + 1] = zoh_step(p[i], v[i], u[i], cp.dt, scenario.tau_hat, scenario.k_hat)
    return p, v, float(cost + cp.h * (v[n] - cp.v_ref) ** 2)
