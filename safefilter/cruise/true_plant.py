"""The real robot as a simulation sees it: a command delay and a second pole, integrated exactly.

State ``x = [p, w, v]``, command ``u`` in force (held), plant ``(tau, k, tau2)``:

    p' = v,    w' = (k*u - w)/tau,    v' = (w - v)/tau2       (tau2 > 0)
    p' = v,    w' = (k*u - w)/tau,    v' = (k*u - v)/tau      (tau2 = 0: the first-order plant, w = v)

A command sent at ``t`` is in force from ``t + cmd_delay``; before the first
one the command ``v0/k`` (the robot cruising at ``v0``) is in force, and for
``t <= 0`` the robot has cruised at ``v0``. Between events the input is
constant, so each interval of length ``h`` is integrated exactly by the
matrix exponential of the generator of ``y = [p, w, v, u, 1]``; the cost
``int q*(v - v_ref)^2 + r*a^2 dt`` (``a = v'``) over the interval is
``y^T G(h) y`` with ``G`` from Van Loan's block exponential (1978) over a
fraction of ``h``, doubled (the block grows as ``exp(h/tau2)``). Maps are
cached per interval length, rounded to 1 ps (an error below 1e-12 m).
docs/realism.md describes the conditions this serves.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.linalg import expm

from safefilter.parameters import require_finite

__all__ = ["TAU2_MIN", "TruePlant"]

_KEY = 1e12  # cache key resolution: 1/_KEY seconds
#: Below this second pole the cost's a = (w - v)/tau2 cancels (w - v ~ tau2): 0 is the first-order plant.
TAU2_MIN = 1e-4


class TruePlant:
    """A delayed, possibly second-order plant driven by held commands (module docstring).

    ``command(t, u)`` sends ``u`` at time ``t`` (non-decreasing); ``advance(t)`` integrates to
    ``t`` through every command that comes into force on the way; ``p, w, v``, ``t`` and
    ``cost`` (the integral since 0) are the state. ``q, r, v_ref``: the cost's weights.
    Bad values raise ``ValueError`` naming the field.
    """

    def __init__(self, tau, k, tau2=0.0, cmd_delay=0.0, p0=0.0, v0=0.0, q=0.0, r=0.0, v_ref=0.0):
        tau, k, tau2, cmd_delay = (require_finite(n, x) for n, x in
                                   (("tau", tau), ("k", k), ("tau2", tau2), ("cmd_delay", cmd_delay)))
        for name, value in (("tau", tau), ("k", k)):
            if value <= 0.0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        for name, value in (("tau2", tau2), ("cmd_delay", cmd_delay)):
            if value < 0.0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if 0.0 < tau2 < TAU2_MIN:
            raise ValueError(f"tau2 must be 0 or >= {TAU2_MIN} s (a faster pole is the first-order plant), got {tau2!r}")
        self.tau, self.k, self.tau2, self.cmd_delay = tau, k, tau2, cmd_delay
        self.p0, self.v0 = require_finite("p0", p0), require_finite("v0", v0)
        self.t = 0.0
        self.x = np.array([self.p0, self.v0, self.v0])
        self.u = self.v0 / k
        self.cost = 0.0
        self._pending: deque = deque()
        self._last_sent = -math.inf
        gen = np.zeros((5, 5))
        gen[0, 2] = 1.0
        gen[1, 1], gen[1, 3] = -1.0 / tau, k / tau
        accel = np.zeros(5)
        if tau2 > 0.0:
            gen[2, 1], gen[2, 2] = 1.0 / tau2, -1.0 / tau2
        else:
            gen[2, 2], gen[2, 3] = -1.0 / tau, k / tau
        accel[:] = gen[2]
        speed_error = np.array([0.0, 0.0, 1.0, 0.0, -require_finite("v_ref", v_ref)])
        weight = q * np.outer(speed_error, speed_error) + r * np.outer(accel, accel)
        self._gen = gen
        self._rate = 1.0 / tau + (1.0 / tau2 if tau2 > 0.0 else 0.0)
        self._van_loan = np.block([[-gen.T, weight], [np.zeros((5, 5)), gen]])
        self._maps: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def p(self) -> float:
        return float(self.x[0])

    @property
    def w(self) -> float:
        return float(self.x[1])

    @property
    def v(self) -> float:
        return float(self.x[2])

    def before_start(self, t: float) -> tuple[float, float]:
        """``(p, v)`` at a time ``t <= 0``: the robot cruised at ``v0``."""
        return self.p0 + self.v0 * t, self.v0

    def command(self, t: float, u: float) -> None:
        """Send ``u`` at time ``t`` (``>= self.t`` and the last send); in force from ``t + cmd_delay``."""
        if not (t >= self.t - 1e-12 and t >= self._last_sent):
            raise ValueError(f"t must not go back (t={t!r}, plant at {self.t!r})")
        self._last_sent = t
        self._pending.append((t + self.cmd_delay, float(u)))

    def advance(self, t_end: float) -> None:
        """Integrate exactly to ``t_end`` (``>= t``), switching to each command as it comes into force."""
        while self._pending and self._pending[0][0] <= t_end:
            t_switch, u = self._pending.popleft()
            self._flow(t_switch)
            self.u = u
        self._flow(t_end)

    def _flow(self, t_to: float) -> None:
        h = t_to - self.t
        if h <= 0.0:
            return
        phi, gram = self._map(h)
        y = np.array([self.x[0], self.x[1], self.x[2], self.u, 1.0])
        self.cost += float(y @ gram @ y)
        self.x = phi @ y
        self.t = t_to

    def hold_map(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi, G)`` of a hold of length ``h``: ``x(h) = Phi y`` and ``int_0^h cost = y^T G y`` for
        ``y = [p, w, v, u, 1]`` at its start (``Phi`` 3x5, ``G`` 5x5 symmetric)."""
        return self._map(require_finite("h", h))

    def _map(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        key = int(round(h * _KEY))
        found = self._maps.get(key)
        if found is None:
            # Van Loan's block holds exp(+h/tau2) in its -F^T corner: take it over h/2^m with
            # h/2^m below the fastest time constant, then double (G(2h) = G(h) + Phi^T G(h) Phi)
            h = key / _KEY
            halvings = max(0, math.ceil(math.log2(max(h * self._rate, 1e-300))))
            block = expm(self._van_loan * (h / 2.0**halvings))
            phi = block[5:, 5:]
            gram = phi.T @ block[:5, 5:]
            for _ in range(halvings):
                gram = gram + phi.T @ gram @ phi
                phi = phi @ phi
            found = (np.ascontiguousarray(phi[:3]), 0.5 * (gram + gram.T))
            self._maps[key] = found
        return found
