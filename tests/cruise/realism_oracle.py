"""PROTOTYPE of the real robot's rows (docs/design.md, section 10): a test oracle, not the tick.

Interface (what the lead compiles later):

Inputs per tick, :meth:`RealRows.rows`:
    ``t``        the tick time [s]; the command chosen now is sent at ``t``;
    ``stamp``    the odometry's stamp [s] (``<= t``); ``p, v`` its measured state;
    ``p_f, v_f`` the front's state at ``t``;
    the commands already sent (``self.sent``: ``(t_j, u_j)``, appended by :meth:`step`).
Configuration: the plant set (``tau`` in ``[tau_lo, tau_hi]``, ``k`` in ``[k_lo, k_hi]``, a
second pole in ``[0, tau2_max]``), the command delay in ``[delay_lo, delay_hi]``, the noise
bounds, ``front_decel_max`` (the front brakes at most this hard and stops for good), ``U``.
Output: rows ``u <= h_j`` (``g_j = 1``), one per checked (plant, delay); :meth:`step` returns the
projection ``min(u_nom, min_j h_j)`` clipped to ``U``, or ``u_min`` with ``RELAXED`` when
``u_min`` violates a row (the state is outside the invariant: e.g. ``U`` without a stop behind
a front that may stop).

Each row says: for that plant and delay, with the commands already sent in force as they will
be, ``u`` in force for one hold after them and then ``u_min`` for good, the ego stays
``delta/xi`` behind the worst front (braking at ``front_decel_max`` from its measured state to a
stop and staying there) at every instant. The ego's position is affine in ``u`` with a
non-negative slope, so the condition is ``u <= h`` in closed form (no search).

Assumptions (stated, not proved here; the proof plan is section 10):
- the plant set is checked on a grid (``k = k_hi``, ``tau`` on ``tau_points`` values, ``tau2``
  in ``{0, tau2_max}``, the delay on ``delay_points`` values), not at every plant;
- each command sent has its own delay (kept in order); those that may switch after the stamp
  are checked at both ends of the interval, the new command and the stop after it on the grid;
- time is checked on a grid of ``step`` s, with the margin ``v_max*step`` for the instants
  between; the tail after ``horizon`` by the ego's final position ``p + tau2*v + tau*w``;
- the unmeasured ``w`` (second pole) of each checked plant is its own exact ``w`` from the
  commands in force since 0 (``w(0) = v0``), not a bound over the set;
- ``u_min >= 0`` (the ego's position is non-decreasing in every command).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.linalg import expm

from safefilter.names import OPTIMAL, RELAXED


def _generator(tau, k, tau2):
    """``[p, w, v, u]' = F [p, w, v, u]`` (tau2 = 0: the first-order plant, w = v)."""
    F = np.zeros((4, 4))
    F[0, 2] = 1.0
    F[1, 1], F[1, 3] = -1.0 / tau, k / tau
    if tau2 > 0.0:
        F[2, 1], F[2, 2] = 1.0 / tau2, -1.0 / tau2
    else:
        F[2, 2], F[2, 3] = -1.0 / tau, k / tau
    return F


class _Plant:
    """Exact maps of one plant: ``x(h) = Phi(h)[:, :3] x + Phi(h)[:, 3] u`` (cached per length)."""

    def __init__(self, tau, k, tau2, step, horizon):
        self.tau, self.k, self.tau2 = tau, k, tau2
        self.F = _generator(tau, k, tau2)
        self._cache = {}
        m = int(round(horizon / step))
        one = self.map(step)
        # powers of the step map on [x, u]: rows of p at j*step, j = 0..m
        powers = np.empty((m + 1, 4, 4))
        powers[0] = np.eye(4)
        for j in range(m):
            powers[j + 1] = one @ powers[j]
        self.grid_p = powers[:, 0, :]  # p(j*step) = grid_p[j] @ [x, u]

    def map(self, h):
        key = round(h, 12)
        found = self._cache.get(key)
        if found is None:
            found = expm(self.F * max(h, 0.0))
            self._cache[key] = found
        return found

    def flow(self, x, u, h):
        return (self.map(h) @ np.append(x, u))[:3]


class RealRows:
    """The prototype (module docstring). Bad values raise ``ValueError`` naming the field."""

    def __init__(self, params, *, tau2_max=0.0, delay=(0.0, 0.0), front_decel_max=1.5, tau_points=5,
                 delay_points=3, step=0.002, horizon=6.0, v0=0.0, per_command=True):
        if not (front_decel_max > 0.0 and math.isfinite(front_decel_max)):
            raise ValueError(f"front_decel_max must be > 0, got {front_decel_max!r}")
        if not (0.0 <= delay[0] <= delay[1] < horizon):
            raise ValueError(f"delay must be an interval within [0, horizon), got {delay!r}")
        if tau2_max < 0.0:
            raise ValueError(f"tau2_max must be >= 0, got {tau2_max!r}")
        self.params = params
        self.D = float(front_decel_max)
        self.grid_step, self.horizon = step, horizon
        # the ego's speed never exceeds this (a low-pass of k*u from v0), for the margin between grid points
        self.v_max = max(v0, params.k_hi * params.u_max) + params.v_noise_bound
        taus = np.linspace(params.tau_lo, params.tau_hi, tau_points)
        tau2s = (0.0, tau2_max) if tau2_max > 0.0 else (0.0,)
        self.plants = [_Plant(tau, params.k_hi, tau2, step, horizon) for tau in taus for tau2 in tau2s]
        self.delays = np.linspace(delay[0], delay[1], delay_points) if delay[1] > delay[0] else np.array([delay[0]])
        self.sent = []  # (t_j, u_j)
        self.per_command = per_command  # each command its own delay; False: one delay for the run
        self.v0 = v0
        self.relaxed = 0
        self.diagnostic = ""

    # -- the commands in force ------------------------------------------------
    def _in_force(self, plant, delays, t_from, t_to):
        """``[(start, end, u)]`` covering ``[t_from, t_to)``: the command in force on each piece, the
        command ``j`` sent coming into force ``delays[j]`` after it was sent (before the first: the
        robot cruised at ``v0``, i.e. ``v0/k`` for this plant)."""
        switches = [(-math.inf, self.v0 / plant.k)] + [(tj + d, uj) for (tj, uj), d in zip(self.sent, delays)]
        pieces = []
        for (s0, u0), (s1, _) in zip(switches, switches[1:] + [(math.inf, None)]):
            a, b = max(s0, t_from), min(s1, t_to)
            if b > a:
                pieces.append((a, b, u0))
        return pieces

    def _assignments(self, stamp):
        """Every delay of the commands sent that may switch after ``stamp``, each at an end of the
        interval (the earlier ones at ``delay_hi``): each command has its own delay."""
        lo, hi = float(self.delays[0]), float(self.delays[-1])
        free = [j for j, (tj, _) in enumerate(self.sent) if tj + hi > stamp]
        for ends in itertools.product((lo, hi), repeat=len(free)):
            delays = [hi] * len(self.sent)
            for j, d in zip(free, ends):
                delays[j] = d
            yield delays

    def _state_at(self, plant, delays, t, stamp, p, v):
        """The worst state at ``t`` (largest p, v, w) from the measurement at ``stamp``."""
        pn, vn = self.params.p_noise_bound, self.params.v_noise_bound
        w = self._w_at(plant, delays, stamp) if plant.tau2 > 0.0 else v + vn
        x = np.array([p + pn, w, v + vn])
        for a, b, u in self._in_force(plant, delays, stamp, t):
            x = plant.flow(x, u, b - a)
        return x

    def _w_at(self, plant, delays, t):
        """The unmeasured ``w`` of this plant at ``t``: its dynamics ``w' = (k*u - w)/tau`` do not
        involve ``v``, so the commands in force since 0 (``w(0) = v0``) give it exactly."""
        w = self.v0
        for a, b, u in self._in_force(plant, delays, 0.0, t):
            w = plant.k * u + (w - plant.k * u) * math.exp(-(b - a) / plant.tau)
        return w

    # -- the rows -------------------------------------------------------------
    def rows(self, t, stamp, p, v, p_f, v_f):
        """``h_j`` of the rows ``u <= h_j``, one per (plant, delays) checked (module docstring): the
        delays of the commands in flight (:meth:`_assignments`), of the new command (``d0``) and of
        the stop after it (``d1``), each on the delay grid, in order."""
        cp = self.params
        dt, xi = cp.dt, cp.xi
        m = self.plants[0].grid_p.shape[0]
        s = np.arange(m) * self.grid_step  # time from the start of the candidate hold
        margin = self.v_max * self.grid_step  # p rises at most this between grid points; the worst front never falls
        out = []
        for plant in self.plants:
            for delays, new_delays in self._cases(stamp):
                x_t = self._state_at(plant, delays, t, stamp, p, v)
                for d0, stops in new_delays:
                    # the commands already sent that come into force before the candidate
                    start = t + d0
                    x_start = x_t
                    for a, b, u in self._in_force(plant, delays, t, start):
                        x_start = plant.flow(x_start, u, b - a)
                    for d1 in stops:
                        if dt + d1 - d0 <= 1e-9:
                            continue  # the stop overtakes the command: it is never in force
                        out.append(self._row(plant, x_start, t, start, round((dt + d1 - d0) / self.grid_step),
                                             p_f, v_f, s, margin))
        return np.array(out)

    def _cases(self, stamp):
        """``(delays of the commands sent, [(d0, delays of the stop)])`` to check: every assignment
        and pair on the grid, or with ``per_command=False`` one delay for all on each grid point."""
        if not self.per_command:
            for d in self.delays:
                yield [float(d)] * len(self.sent), [(float(d), (float(d),))]
            return
        pairs = [(float(d0), tuple(float(d) for d in self.delays)) for d0 in self.delays]
        for delays in self._assignments(stamp):
            yield delays, pairs

    def _row(self, plant, x_start, t, start, n_hold, p_f, v_f, s, margin):
        """``h`` of one plant and delays: the candidate in force from ``start`` for ``n_hold`` grid
        steps, then ``u_min`` for good."""
        cp = self.params
        xi = cp.xi
        m = plant.grid_p.shape[0]
        # worst front at the times start + s
        tf = start - t + s
        t_stop = v_f / self.D
        front = np.where(tf < t_stop, p_f + v_f * tf - 0.5 * self.D * tf * tf, p_f + 0.5 * v_f * v_f / self.D)
        bound = front - cp.delta / xi - margin  # p(start + s) <= bound
        # p on the grid, affine in u: the candidate hold, then u_min for good
        alpha = np.empty(m)
        beta = np.empty(m)
        # inside the hold: p = grid_p[j] @ [x_start, u]
        alpha[: n_hold + 1] = plant.grid_p[: n_hold + 1, :3] @ x_start
        beta[: n_hold + 1] = plant.grid_p[: n_hold + 1, 3]
        hold = plant.map(n_hold * self.grid_step)
        x_end_const, x_end_slope = hold[:3, :3] @ x_start, hold[:3, 3]
        rest = plant.grid_p[1: m - n_hold]
        alpha[n_hold + 1:] = rest[:, :3] @ x_end_const + rest[:, 3] * cp.u_min
        beta[n_hold + 1:] = rest[:, :3] @ x_end_slope
        # the tail: the final position p + tau2*v + tau*w (u_min = 0), or no stop at all
        if cp.u_min > 0.0:
            tail_alpha, tail_beta = math.inf, 0.0  # never stops: unsafe behind a stopped front
        else:
            last = plant.map(self.horizon - n_hold * self.grid_step)[:3, :3]
            final = np.array([1.0, plant.tau, plant.tau2]) if plant.tau2 > 0.0 else np.array([1.0, 0.0, plant.tau])
            tail_alpha = float(final @ last @ x_end_const)
            tail_beta = float(final @ last @ x_end_slope)
        front_stop = p_f + 0.5 * v_f * v_f / self.D - cp.delta / xi
        alpha = np.append(alpha, tail_alpha)
        beta = np.append(beta, tail_beta)
        bound = np.append(bound, front_stop)
        with np.errstate(divide="ignore", invalid="ignore"):
            limit = np.where(beta > 1e-12, (bound - alpha) / beta, np.where(alpha <= bound, np.inf, -np.inf))
        return float(np.min(limit))

    def step(self, t, stamp, p, v, p_f, v_f, a_f=0.0, u_nom=None):
        """The filtered command ``(u, u_nom, status)`` (``u_nom`` default: ``u_max``, a pushy controller)."""
        cp = self.params
        u_nom = cp.u_max if u_nom is None else min(max(u_nom, cp.u_min), cp.u_max)
        h = float(np.min(self.rows(t, stamp, p, v, p_f, v_f)))
        if h < cp.u_min:
            u, status = cp.u_min, RELAXED
            self.relaxed += 1
            self.diagnostic = ("U has no stop (u_min > 0): no command is safe behind a front that may stop"
                               if cp.u_min > 0.0 else f"outside the invariant by {cp.u_min - h:.3g} m/s of command")
        else:
            u, status = min(u_nom, h), OPTIMAL
        self.sent.append((t, u))
        return u, u_nom, status

    def parameter_box(self):
        cp = self.params
        return (cp.tau_lo, cp.tau_hi, cp.k_lo, cp.k_hi)
