"""OSQP backend of the projection, and a one-shot path through qpsolvers.

Both solve the problem of :mod:`safefilter.core` and return the same ``(u, status, slack)`` with the
same status codes, plus ``INACCURATE`` (OSQP's point misses a row by more than 1e-9 relative).
OSQP runs at ``eps = 1e-9`` with polishing and a fixed ``adaptive_rho_interval`` (its defaults
overshoot rows by ~5e-3, and its rho adaptation is not reproducible); infeasible problems are
answered like the core's ``RELAXED``. The settings and why: docs/core.md ("The OSQP backend").
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from safefilter.core import INVALID_INPUT, OPTIMAL, RELAXED, check_problem, check_sizes
from safefilter.core.fallback import fallback_point
# INACCURATE: OSQP stopped without meeting the tolerance, or its point violates
# a row by more than 1e-9 relative: do not trust the rows.
from safefilter.names import INACCURATE

#: The settings described in the module docstring.
OSQP_SETTINGS = dict(
    eps_abs=1e-9,
    eps_rel=1e-9,
    polishing=True,
    polish_refine_iter=10,
    adaptive_rho_interval=25,
    max_iter=20000,
    verbose=False,
)

#: Largest row violation accepted as OPTIMAL, relative to the row's scale.
ROW_TOLERANCE = 1e-9
_RELAX_EPS = 1e-8


def row_violation(G, h, u):
    """``max_i (G_i u - h_i) / max(1, |h_i|, ||G_i|| ||u||)``, or 0 without rows."""
    if G.shape[0] == 0:
        return 0.0
    finite = np.isfinite(h)
    if not finite.any():
        return 0.0
    residual = G[finite] @ u - h[finite]
    scale = np.maximum.reduce(
        [np.ones(residual.shape), np.abs(h[finite]), np.linalg.norm(G[finite], axis=1) * np.linalg.norm(u)]
    )
    return float(np.max(residual / scale))


def _slack(G, h, u):
    slack = np.zeros(G.shape[0])
    finite = np.isfinite(h)
    slack[finite] = np.maximum(G[finite] @ u - h[finite], 0.0)
    return slack


def _is_invalid(u_nom, lb, ub, G, h) -> bool:
    return bool(
        not np.all(np.isfinite(u_nom))
        or not np.all(np.isfinite(G))
        or np.any(np.isnan(h))
        or np.any(h == -np.inf)
        or np.any(np.isnan(lb))
        or np.any(np.isnan(ub))
        or np.any(lb == np.inf)
        or np.any(ub == -np.inf)
        or np.any(lb > ub)
    )


def _invalid_answer(lb, ub, m):
    u = np.zeros(lb.shape[0])
    fallback_point(lb, ub, u)
    return u, INVALID_INPUT, np.zeros(m)


def _accept(G, h, lb, ub, x):
    """Clip to the box (exact) and grade the rows."""
    u = np.clip(x, lb, ub)
    return u, (OPTIMAL if row_violation(G, h, u) <= ROW_TOLERANCE else INACCURATE)


class OsqpProjector:
    """A persistent OSQP workspace for problems of size ``(n, m)``.

    Set up once with a dense pattern for ``G`` (so any values can be loaded
    later), then per call: ``update(q, l, u, Ax)`` and ``solve()``, status
    checked each call (module docstring). Warm-started from the previous
    answer, which is what a control loop wants.
    """

    _infeasible = {osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE, osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE}

    def __init__(self, n: int, m: int, **settings):
        self.n, self.m = n, m = check_sizes(n, m)
        self.settings = {**OSQP_SETTINGS, **settings}
        self._solver = self._setup(n, m, np.eye(n))
        self._relaxed_solver = None  # built on the first infeasible problem
        self._Ax = np.empty(n * (m + 1))
        self._last_G = None
        self.last_osqp_status = None

    def _setup(self, n, m, P):
        pattern = sp.csc_matrix(np.vstack([np.ones((m, n)), np.eye(n)]))
        solver = osqp.OSQP()
        solver.setup(
            P=sp.csc_matrix(np.triu(P)),
            q=np.zeros(P.shape[0]),
            A=pattern,
            l=np.full(m + n, -np.inf),
            u=np.full(m + n, np.inf),
            **self.settings,
        )
        return solver

    def _column_major(self, G, identity_size):
        """The values of ``[G; I]`` in CSC order: each column is G[:, j], then 1."""
        n, m = identity_size, G.shape[0]
        Ax = self._Ax.reshape(n, m + 1)
        Ax[:, :m] = G.T
        Ax[:, m] = 1.0
        return self._Ax

    def _solve_box(self, u_nom, lb, ub, G, h):
        solver = self._solver
        if self._last_G is None or not np.array_equal(G, self._last_G):
            solver.update(Ax=self._column_major(G, self.n))
            self._last_G = G.copy()
        solver.update(
            q=-u_nom,
            l=np.concatenate([np.full(self.m, -np.inf), lb]),
            u=np.concatenate([h, ub]),
        )
        result = solver.solve(raise_error=False)
        self.last_osqp_status = result.info.status_val
        return result

    def solve(self, u_nom, lb, ub, G, h):
        """Project; returns ``(u, status, slack)`` (new arrays)."""
        u_nom, lb, ub, G, h = check_problem(u_nom, lb, ub, G, h)
        if u_nom.shape[0] != self.n or G.shape[0] != self.m:
            raise ValueError(f"problem has n={u_nom.shape[0]}, m={G.shape[0]}; projector is n={self.n}, m={self.m}")
        if _is_invalid(u_nom, lb, ub, G, h):
            return _invalid_answer(lb, ub, self.m)
        result = self._solve_box(u_nom, lb, ub, G, h)
        if result.info.status_val in self._infeasible:
            return self._solve_relaxed(u_nom, lb, ub, G, h)
        u, status = _accept(G, h, lb, ub, result.x)
        if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            status = INACCURATE
        return u, status, _slack(G, h, u)

    def _solve_relaxed(self, u_nom, lb, ub, G, h):
        n, m = self.n, self.m
        live = np.isfinite(h)
        if self._relaxed_solver is None:
            # variables (u, s): cost eps/2 ||u - u_nom||^2 + 1/2 ||s||^2
            P = np.diag(np.concatenate([np.full(n, _RELAX_EPS), np.ones(m)]))
            solver = osqp.OSQP()
            solver.setup(
                P=sp.csc_matrix(P),
                q=np.zeros(n + m),
                A=sp.csc_matrix(np.vstack([np.hstack([np.ones((m, n)), -np.eye(m)]), np.eye(n, n + m)])),
                l=np.full(m + n, -np.inf),
                u=np.full(m + n, np.inf),
                **self.settings,
            )
            self._relaxed_solver = solver
        solver = self._relaxed_solver
        # CSC values: u-columns hold [G[:, j]; e_j], s-columns hold -1
        Ax = np.concatenate([np.concatenate([G[:, j], [1.0]]) for j in range(n)] + [np.full(m, -1.0)])
        solver.update(Ax=Ax)
        solver.update(
            q=np.concatenate([-_RELAX_EPS * u_nom, np.zeros(m)]),
            l=np.concatenate([np.full(m, -np.inf), lb]),
            u=np.concatenate([np.where(live, h, np.inf), ub]),
        )
        stage1 = solver.solve(raise_error=False)
        u1 = np.clip(stage1.x[:n], lb, ub)
        s_star = _slack(G, h, u1)
        # stage 2, with a hair of room so that rounding cannot make it infeasible
        h2 = h + s_star + 1e-12 * np.maximum(1.0, np.abs(h))
        stage2 = self._solve_box(u_nom, lb, ub, G, h2)
        if stage2.info.status_val == osqp.SolverStatus.OSQP_SOLVED:
            u = np.clip(stage2.x, lb, ub)
        else:
            u = u1
        return u, RELAXED, _slack(G, h, u)


def project_qpsolvers(u_nom, lb, ub, G, h, **settings):
    """One-shot projection through ``qpsolvers.solve_qp(..., solver="osqp")``.

    The reference the tests compare the core against: a fresh OSQP problem per
    call (so ~0.5 ms), the settings of :data:`OSQP_SETTINGS`, the same answer
    checks and the same two-stage answer when infeasible. Returns
    ``(u, status, slack)``.
    """
    import qpsolvers

    u_nom, lb, ub, G, h = check_problem(u_nom, lb, ub, G, h)
    n, m = u_nom.shape[0], G.shape[0]
    if _is_invalid(u_nom, lb, ub, G, h):
        return _invalid_answer(lb, ub, m)
    # qpsolvers passes these to osqp.OSQP.setup as they are (osqp >= 1.0 names: polishing)
    options = {**OSQP_SETTINGS, **settings}
    live = np.isfinite(h)

    def solve(P, q, G_rows, h_rows, lower, upper):
        return qpsolvers.solve_qp(
            sp.csc_matrix(P), q, G=sp.csc_matrix(G_rows) if G_rows.shape[0] else None,
            h=h_rows if G_rows.shape[0] else None, lb=lower, ub=upper, solver="osqp", **options,
        )

    x = solve(np.eye(n), -u_nom, G[live], h[live], lb, ub)
    if x is not None:
        u, status = _accept(G, h, lb, ub, x)
        return u, status, _slack(G, h, u)
    Gl = G[live]
    ml = Gl.shape[0]
    P = np.diag(np.concatenate([np.full(n, _RELAX_EPS), np.ones(ml)]))
    x1 = solve(
        P,
        np.concatenate([-_RELAX_EPS * u_nom, np.zeros(ml)]),
        np.hstack([Gl, -np.eye(ml)]),
        h[live],
        np.concatenate([lb, np.full(ml, -np.inf)]),
        np.concatenate([ub, np.full(ml, np.inf)]),
    )
    if x1 is None:
        u = np.clip(u_nom, lb, ub)
        return u, INACCURATE, _slack(G, h, u)
    u1 = np.clip(x1[:n], lb, ub)
    h2 = h + _slack(G, h, u1) + 1e-12 * np.maximum(1.0, np.abs(h))
    x2 = solve(np.eye(n), -u_nom, G[live], h2[live], lb, ub)
    u = np.clip(x2, lb, ub) if x2 is not None else u1
    return u, RELAXED, _slack(G, h, u)
