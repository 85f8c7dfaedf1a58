"""The true optimum: the paper's Problem 1 on the true plant, solved over the whole horizon.

The closed-loop laws are judged against :func:`true_optimum`: the best sampled controller with full
knowledge of the plant and the front car's future, discretised exactly (zero-order hold, the exact
stage cost, so the objective is ``J_act``), ``c <= 0`` at the samples, one sparse QP solved by OSQP
at ``eps = 1e-9`` with polishing. A certified infeasible problem gets the least-violation optimum
(the core's ``RELAXED``, over the horizon). The QP written out: docs/cruise.md ("Implementation notes").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from safefilter.cruise.params import CruiseParams, Scenario
from safefilter.cruise.plant import front_trajectory, step_cost_matrix, zoh_matrices
from safefilter.tools.simulation import controller_params, rollout

__all__ = ["Optimum", "true_optimum"]

_SETTINGS = dict(
    eps_abs=1e-9,
    eps_rel=1e-9,
    eps_prim_inf=1e-7,
    eps_dual_inf=1e-7,
    polishing=True,
    polish_refine_iter=10,
    max_iter=200_000,
    verbose=False,
)
# Row slack given to phase 2 on top of phase 1's least violation, so that its
# feasible set is not empty by a solver rounding.
_PHASE2_MARGIN = 1e-9


@dataclass
class Optimum:
    """The horizon optimum. Arrays as in :class:`~safefilter.tools.simulation.Trajectory`:
    ``t, p, v, p_f, c`` of length ``N + 1``, ``u`` of length ``N``.

    ``feasible``: OSQP solved the hard problem (``c(x_i) <= 0`` for all ``i``);
    otherwise the fields hold the least-violation optimum. ``J``: the exact
    plant cost of ``u`` (re-integrated by :func:`~safefilter.tools.simulation.rollout`).
    ``status``: OSQP's status of the hard problem; ``max_violation = max(c)``.
    """

    feasible: bool
    J: float
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    p_f: np.ndarray
    c: np.ndarray
    u: np.ndarray
    status: str
    max_violation: float


def _solve(P, q, A, lo, hi, eps=None):
    settings = dict(_SETTINGS) if eps is None else dict(_SETTINGS, eps_abs=eps, eps_rel=eps)
    prob = osqp.OSQP()
    prob.setup(sp.triu(P, format="csc"), q, sp.csc_matrix(A), lo, hi, **settings)
    res = prob.solve(raise_error=False)  # statuses are checked by the caller
    return res, res.info.status_val


def true_optimum(scenario: Scenario, params: CruiseParams | None = None, front_decel_max: float = 0.0) -> Optimum:
    """Solve Problem 1 on ``scenario``'s plant (module docstring). ``params`` defaults to
    ``scenario.params`` (its ``tau, k`` are not used: this controller knows the plant).

    ``front_decel_max = D > 0`` gives the *braking floor*: the optimum among the controllers that
    could still keep ``c <= 0`` if the front began braking at ``D`` right after any tick (the front
    this run meets is still ``scenario.front``). Such a controller has sent ``u_0 .. u_i`` by then
    and can at best send ``u = 0`` from the next tick, so each tick ``i`` adds the row

        xi * (R_i + k * sum_{j <= i} u_j * s_ij) <= xi * (p_f(t_i) + v_f(t_i)^2 / (2 D)) - delta,

    where ``R = p + tau2*v + tau*w`` is the rest point of the true plant (``R' = k*u``), and
    ``s_ij = clip((j + 1 - i)*dt + d, 0, dt)`` the time ``u_j`` is still in force after ``t_i``
    under the command delay ``d``: where the ego comes to rest must be behind where that front
    stops. The rows only ask the final gap, so the floor is a lower bound on the cost of every
    causal controller that is safe against such a front (docs/realism.md). It needs ``u_min = 0``
    and a feasible start (``ValueError`` otherwise).
    """
    cp = controller_params(scenario, None, params)
    n = int(round(cp.T / cp.dt))
    if n < 1:
        raise ValueError(f"T must be at least one sample time dt={cp.dt!r}, got T={cp.T!r}")
    front_decel_max = float(front_decel_max)
    if not (math.isfinite(front_decel_max) and front_decel_max >= 0.0):
        raise ValueError(f"front_decel_max must be a finite number >= 0, got {front_decel_max!r}")
    if front_decel_max > 0.0 and cp.u_min != 0.0:
        raise ValueError(f"front_decel_max > 0 needs u_min = 0 (a stop), got u_min={cp.u_min!r}")
    t = np.arange(n + 1) * cp.dt
    p_f, v_f, _ = front_trajectory(scenario.front, t)
    braking_floor = front_decel_max > 0.0
    build = (_true_plant_problem if (scenario.cmd_delay > 0.0 or scenario.tau2 > 0.0 or braking_floor)
             else _first_order_problem)
    P, qvec, eq, eq_rhs, safe, safe_hi, box = build(scenario, cp, n, p_f)
    if braking_floor:
        stop, stop_hi = _stopping_rows(scenario, cp, n, p_f, v_f, front_decel_max)
        safe, safe_hi = sp.vstack([safe, stop]).tocsr(), np.concatenate([safe_hi, stop_hi])
    x0 = np.array([scenario.p0, scenario.v0])
    A_all = sp.vstack([eq.tocsr(), safe, box])
    lo = np.concatenate([eq_rhs, np.full(safe_hi.size, -np.inf), np.full(n, cp.u_min)])
    hi = np.concatenate([eq_rhs, safe_hi, np.full(n, cp.u_max)])

    res, status = _solve(P, qvec, A_all, lo, hi)
    status_name = osqp.SolverStatus(status).name
    c0 = cp.delta - cp.xi * (p_f[0] - x0[0])
    feasible = status == osqp.SolverStatus.OSQP_SOLVED and c0 <= 0.0
    if feasible:
        u = res.x[:n]
    elif status in (
        osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
        osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
    ) or c0 > 0.0:
        if braking_floor:
            raise ValueError(f"the braking floor is infeasible on {scenario.name!r}: the start is inside the gap "
                             f"a front braking at {front_decel_max} m/s^2 needs (OSQP: {status_name})")
        u = _least_violation(scenario, P, qvec, eq.tocsr(), eq_rhs, safe, safe_hi, box, cp, n, p_f)
    else:
        raise RuntimeError(f"OSQP did not solve the horizon QP: status {status_name}")
    u = np.clip(u, cp.u_min, cp.u_max)  # OSQP meets the box only to eps; the rollout must not leave U
    p, v, J = rollout(scenario, u, cp)
    c = cp.delta - cp.xi * (p_f - p)
    return Optimum(
        feasible=bool(feasible),
        J=J,
        t=t,
        p=p,
        v=v,
        p_f=p_f,
        c=c,
        u=u,
        status=status_name,
        max_violation=float(np.max(c)),
    )


def _least_violation(scenario, P, qvec, eq, eq_rhs, safe, safe_hi, box, cp, n, p_f):
    """Phase 1 in closed form, then phase 2 (min cost with ``c <= s* + margin``) by OSQP.

    Phase 1 needs no solver: ``A`` and ``B`` are entrywise nonnegative
    (``e = exp(-dt/tau_hat)`` in ``(0, 1)``, ``k_hat > 0``), so every ``p_i`` is
    nondecreasing in every ``u_j`` and ``u = u_min`` minimises each row's
    violation at once; ``s* = (c(x(u_min)))_+`` is the exact least violation
    for any monotone measure (sum of squares, maximum).
    """
    p_min, _, _ = rollout(scenario, np.full(n, cp.u_min), cp)
    s_star = np.maximum(cp.xi * p_min[1:] - safe_hi, 0.0)
    A2 = sp.vstack([eq, safe, box])
    lo2 = np.concatenate([eq_rhs, np.full(n, -np.inf), np.full(n, cp.u_min)])
    hi2 = np.concatenate([eq_rhs, safe_hi + s_star + _PHASE2_MARGIN, np.full(n, cp.u_max)])
    # Rows pinned at s* make this QP degenerate (they force u = u_min on a
    # stretch); OSQP may stall at 1e-9 there, so one looser attempt follows.
    for eps in (None, 1e-8):
        res2, st2 = _solve(P, qvec, A2, lo2, hi2, eps)
        if st2 == osqp.SolverStatus.OSQP_SOLVED:
            break
    if st2 != osqp.SolverStatus.OSQP_SOLVED:
        raise RuntimeError(f"OSQP failed on the fixed-violation phase: {osqp.SolverStatus(st2).name}")
    return res2.x[:n]


def _first_order_problem(scenario, cp, n, p_f):
    """The QP's pieces on the paper's plant: ``z = [u_0 .. u_{n-1}, p_1, v_1, .., p_n, v_n]``."""
    A_d, B_d = zoh_matrices(cp.dt, scenario.tau_hat, scenario.k_hat)
    M = step_cost_matrix(cp.dt, scenario.tau_hat, scenario.k_hat, cp.q, cp.r, cp.v_ref)
    x0 = np.array([scenario.p0, scenario.v0])

    # z = [u_0 .. u_{n-1}, p_1, v_1, .., p_n, v_n]
    nz = 3 * n
    iu = np.arange(n)
    ip = n + 2 * np.arange(n)  # p_{i+1}
    iv = ip + 1  # v_{i+1}

    # Objective 1/2 z'Pz + q'z: stage i couples (v_i, u_i); v_0 is data.
    rows, cols, vals = [], [], []
    qvec = np.zeros(nz)

    def add(i, j, val):
        rows.append(i)
        cols.append(j)
        vals.append(val)

    for i in range(n):
        add(iu[i], iu[i], 2.0 * M[1, 1])
        qvec[iu[i]] += 2.0 * M[1, 2]
        if i == 0:
            qvec[iu[0]] += 2.0 * M[0, 1] * x0[1]
        else:
            vi = iv[i - 1]
            add(vi, vi, 2.0 * M[0, 0])
            add(vi, iu[i], 2.0 * M[0, 1])
            add(iu[i], vi, 2.0 * M[0, 1])
            qvec[vi] += 2.0 * M[0, 2]
    add(iv[n - 1], iv[n - 1], 2.0 * cp.h)
    qvec[iv[n - 1]] += -2.0 * cp.h * cp.v_ref
    P = sp.coo_matrix((vals, (rows, cols)), shape=(nz, nz)).tocsc()

    # Dynamics: x_{i+1} - A x_i - B u_i = 0 (2n rows).
    eq = sp.lil_matrix((2 * n, nz))
    eq_rhs = np.zeros(2 * n)
    for i in range(n):
        for r in range(2):
            row = 2 * i + r
            eq[row, n + 2 * i + r] = 1.0
            eq[row, iu[i]] = -B_d[r]
            if i == 0:
                eq_rhs[row] = A_d[r] @ x0
            else:
                eq[row, n + 2 * (i - 1)] = -A_d[r, 0]
                eq[row, n + 2 * (i - 1) + 1] = -A_d[r, 1]
    # Safety rows xi*p_i <= xi*p_f(t_i) - delta, i = 1..n, and the input box.
    safe = sp.csr_matrix((np.full(n, cp.xi), (np.arange(n), ip)), shape=(n, nz))
    safe_hi = cp.xi * p_f[1:] - cp.delta
    box = sp.csr_matrix((np.ones(n), (np.arange(n), iu)), shape=(n, nz))
    return P, qvec, eq, eq_rhs, safe, safe_hi, box



def _true_plant_start(scenario):
    """The true plant before the run: ``x_0 = [p, w, v]`` (``w = v``: cruising) and the command in
    force before the first one, ``v0/k_hat``."""
    return np.array([scenario.p0, scenario.v0, scenario.v0]), scenario.v0 / scenario.k_hat


def _true_plant_state(n, i, j):
    """The index of ``x_i[j]`` (``i >= 1``) in ``z = [u_0 .. u_{n-1}, x_1 .. x_n]``."""
    return n + 3 * (i - 1) + j


def _true_plant_problem(scenario, cp, n, p_f):
    """The QP's pieces on a delayed, second-order plant (:class:`~safefilter.cruise.true_plant.TruePlant`).

    ``z = [u_0 .. u_{n-1}, x_1 .. x_n]``, ``x = [p, w, v]``. With ``cmd_delay = m*dt + r``
    (``0 <= r < dt``) the hold ``[t_i, t_{i+1})`` meets ``u_{i-m-1}`` over its first ``r`` seconds and
    ``u_{i-m}`` over the rest (``u_j = v0/k_hat`` for ``j < 0``: the command in force before the
    run), so ``x_{i+1} = Phi x_i + B1 u_{i-m-1} + B2 u_{i-m}`` and the hold's cost is a quadratic
    in ``[x_i, u_{i-m-1}, u_{i-m}, 1]``, both exact (Van Loan, :meth:`TruePlant.hold_map`).
    """
    from safefilter.cruise.true_plant import TruePlant

    plant = TruePlant(scenario.tau_hat, scenario.k_hat, scenario.tau2, scenario.cmd_delay, scenario.p0, scenario.v0,
                      cp.q, cp.r, cp.v_ref)
    dt = cp.dt
    m = int(math.floor(scenario.cmd_delay / dt + 1e-9))
    r = scenario.cmd_delay - m * dt
    if r < 1e-12 * dt:
        r = 0.0
    phi_b, gram_b = plant.hold_map(dt - r)
    # [x_i(3), u_a, u_b, 1] -> y over the first part and over the second part
    s2 = np.zeros((5, 6))
    s2[3, 4], s2[4, 5] = 1.0, 1.0
    if r > 0.0:
        phi_a, gram_a = plant.hold_map(r)
        s1 = np.zeros((5, 6))
        s1[:3, :3] = np.eye(3)
        s1[3, 3], s1[4, 5] = 1.0, 1.0
        s2[:3, :] = phi_a @ s1
        M = s1.T @ gram_a @ s1 + s2.T @ gram_b @ s2
    else:
        s2[:3, :3] = np.eye(3)
        M = s2.T @ gram_b @ s2
    step = phi_b @ s2  # x_{i+1} = step @ [x_i, u_a, u_b, 1]
    x0, u_before = _true_plant_start(scenario)
    nz = 4 * n

    def ix(i, j):
        return _true_plant_state(n, i, j)

    def entries(i):
        """``[x_i, u_{i-m-1}, u_{i-m}, 1]`` as (variable index or -1, constant)."""
        out = [(ix(i, j), 0.0) if i >= 1 else (-1, x0[j]) for j in range(3)]
        for j in (i - m - 1, i - m):
            out.append((j, 0.0) if 0 <= j < n else (-1, u_before))
        out.append((-1, 1.0))
        return out

    rows, cols, vals = [], [], []
    qvec = np.zeros(nz)
    eq = sp.lil_matrix((3 * n, nz))
    eq_rhs = np.zeros(3 * n)
    for i in range(n):
        z = entries(i)
        for a, (ia, ca) in enumerate(z):
            for b, (ib, cb) in enumerate(z):
                if ia >= 0 and ib >= 0:
                    rows.append(ia), cols.append(ib), vals.append(2.0 * M[a, b])
                elif ia >= 0:
                    qvec[ia] += M[a, b] * cb
                elif ib >= 0:
                    qvec[ib] += M[a, b] * ca
        for j in range(3):
            row = 3 * i + j
            eq[row, ix(i + 1, j)] = 1.0
            for a, (ia, ca) in enumerate(z):
                if ia >= 0:
                    eq[row, ia] -= step[j, a]
                else:
                    eq_rhs[row] += step[j, a] * ca
    v_n = ix(n, 2)
    rows.append(v_n), cols.append(v_n), vals.append(2.0 * cp.h)
    qvec[v_n] += -2.0 * cp.h * cp.v_ref
    P = sp.coo_matrix((vals, (rows, cols)), shape=(nz, nz)).tocsc()
    safe = sp.csr_matrix((np.full(n, cp.xi), (np.arange(n), [ix(i, 0) for i in range(1, n + 1)])), shape=(n, nz))
    safe_hi = cp.xi * p_f[1:] - cp.delta
    box = sp.csr_matrix((np.ones(n), (np.arange(n), np.arange(n))), shape=(n, nz))
    return P, qvec, eq, eq_rhs, safe, safe_hi, box


def _stopping_rows(scenario, cp, n, p_f, v_f, decel):
    """The braking floor's rows (:func:`true_optimum`), ticks ``0 .. n - 1``, on
    :func:`_true_plant_problem`'s variables ``z = [u_0 .. u_{n-1}, x_1 .. x_n]``, ``x = [p, w, v]``."""
    dt, d = cp.dt, scenario.cmd_delay
    tau, k, tau2 = scenario.tau_hat, scenario.k_hat, scenario.tau2
    rest = np.array([1.0, tau, tau2])  # R = p + tau*w + tau2*v
    x0, u_before = _true_plant_start(scenario)
    rows, cols, vals = [], [], []
    hi = cp.xi * (p_f[:n] + v_f[:n] ** 2 / (2.0 * decel)) - cp.delta
    for i in range(n):
        if i == 0:
            hi[i] -= cp.xi * float(rest @ x0)
        else:
            for j in range(3):
                rows.append(i), cols.append(_true_plant_state(n, i, j)), vals.append(cp.xi * rest[j])
        # every command sent by t_i that is still to act: j from the first still in force
        for j in range(i - int(math.ceil(d / dt)) - 1, i + 1):
            still = min(max((j + 1 - i) * dt + d, 0.0), dt)
            if still <= 0.0:
                continue
            if j < 0:
                hi[i] -= cp.xi * k * still * u_before
            else:
                rows.append(i), cols.append(j), vals.append(cp.xi * k * still)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, 4 * n)), hi
