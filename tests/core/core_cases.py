"""Problem generators and independent checks shared by the projection tests."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import quadprog

SIZES_N = (1, 2, 3, 6, 16)
SIZES_M = (0, 1, 4, 8, 64)


def random_problem(rng: np.random.Generator, n: int, m: int):
    """A random projection problem; about a quarter of them are infeasible,
    a share have infinite bounds on one or both sides."""
    u_nom = rng.normal(size=n) * rng.choice([0.5, 2.0, 5.0])
    G = rng.normal(size=(m, n))
    # offsets around the origin: positive ones keep 0 feasible, negative ones may not
    h = rng.normal(size=m) + rng.choice([0.2, 1.0, 2.0])
    width = rng.uniform(0.3, 3.0, size=n)
    lb, ub = -width, width.copy()
    kind = rng.integers(4)
    if kind == 1:
        lb[rng.random(n) < 0.5] = -np.inf
    elif kind == 2:
        ub[rng.random(n) < 0.5] = np.inf
    elif kind == 3:
        lb[:] = -np.inf
        ub[:] = np.inf
    return u_nom, lb, ub, G, h


def quadprog_projection(u_nom, lb, ub, G, h):
    """The exact projection by quadprog (Goldfarb-Idnani in Fortran), an
    independent implementation; raises ValueError when infeasible."""
    n = u_nom.shape[0]
    rows = [-G]
    rhs = [-h]
    for j in range(n):
        if np.isfinite(ub[j]):
            e = np.zeros((1, n))
            e[0, j] = -1.0
            rows.append(e)
            rhs.append([-ub[j]])
        if np.isfinite(lb[j]):
            e = np.zeros((1, n))
            e[0, j] = 1.0
            rows.append(e)
            rhs.append([lb[j]])
    C = np.vstack(rows)
    b = np.concatenate([np.atleast_1d(np.asarray(r, dtype=float)) for r in rhs])
    if C.shape[0] == 0:
        return u_nom.copy()
    return quadprog.solve_qp(np.eye(n), u_nom, C.T, b)[0]


def row_scale(G, h, u):
    """The scale of the core's exactness contract (``safefilter.core`` docstring): ``max(1, |h_i|, ||G_i|| ||u||)``."""
    return np.maximum(np.maximum(1.0, np.abs(h)), np.linalg.norm(G, axis=1) * np.linalg.norm(u))


def check_kkt(u_nom, lb, ub, G, h, u, dual, tol_kkt=1e-10, tol_feas=1e-12):
    """Assert the KKT conditions of the projection at ``(u, dual)``.

    ``dual[:m]`` are the row multipliers, ``dual[m:]`` the bound multipliers
    (positive at an active upper bound, negative at an active lower bound).
    """
    n, m = u.shape[0], G.shape[0]
    lam, mu = dual[:m], dual[m:]
    scale_u = max(1.0, np.linalg.norm(u_nom), np.linalg.norm(u))
    # primal feasibility
    if m:
        finite = np.isfinite(h)
        excess = (G[finite] @ u - h[finite]) / row_scale(G[finite], h[finite], u)
        assert np.all(excess <= tol_feas), f"row violated by {excess.max():.3e} relative"
    assert np.all(u >= lb) and np.all(u <= ub), "bound violated"
    # dual feasibility
    assert np.all(lam >= -tol_kkt), f"negative row multiplier {lam.min():.3e}"
    # stationarity
    residual = u - u_nom + G.T @ lam + mu
    assert np.linalg.norm(residual) <= tol_kkt * scale_u * max(1.0, np.abs(dual).max(initial=0.0)), (
        f"stationarity residual {np.linalg.norm(residual):.3e}"
    )
    # complementarity
    if m:
        finite = np.isfinite(h)
        gap = np.abs(lam[finite] * (G[finite] @ u - h[finite]))
        assert np.all(gap <= tol_kkt * row_scale(G[finite], h[finite], u) * max(1.0, lam.max())), (
            f"complementarity gap {gap.max():.3e}"
        )
        assert np.all(lam[~finite] == 0.0)
    for j in range(n):
        if mu[j] > 0:
            assert abs(u[j] - ub[j]) <= tol_kkt * max(1.0, abs(ub[j])) * max(1.0, mu[j]), "upper multiplier off its bound"
        if mu[j] < 0:
            assert abs(u[j] - lb[j]) <= tol_kkt * max(1.0, abs(lb[j])) * max(1.0, -mu[j]), "lower multiplier off its bound"


def exact_certificate(u_nom, lb, ub, G, h, u, dual):
    """Certify in exact rational arithmetic (the floats as given: no rounding, so the same on
    every CPU) that ``u`` is the projection, from the KKT conditions at ``(u, dual)``.

    Asserts exactly: the bounds hold; row multipliers are ``>= 0`` and zero on rows that are
    off (``h = +inf``); a positive bound multiplier sits at a finite upper bound, a negative one
    at a finite lower bound. Then ``u`` is exactly the projection of ``u_nom - r``, with
    ``r = u - u_nom + G^T lam + mu`` (stationarity), onto the set with each row with a
    multiplier moved to pass through ``u`` and each other row loosened by ``u``'s violation
    (and each bound with a multiplier moved to ``u``): the KKT conditions hold there exactly.
    As the projection does not expand distances, ``u`` is within ``||r||`` of the projection of
    ``u_nom`` onto that set. Returns ``(shift, residual)``: the largest move of a row relative
    to :func:`row_scale` (of a bound, relative to ``max(1, |bound|)``), and ``||r||``.
    """
    n, m = u.shape[0], G.shape[0]
    F = Fraction
    x = [F(float(v)) for v in u]
    lam = [F(float(v)) for v in dual[:m]]
    mu = [F(float(v)) for v in dual[m:]]
    r = [x[j] - F(float(u_nom[j])) + mu[j] for j in range(n)]
    shift = 0.0
    for j in range(n):
        assert not (np.isfinite(lb[j]) and x[j] < F(float(lb[j]))), f"u[{j}] below its lower bound"
        assert not (np.isfinite(ub[j]) and x[j] > F(float(ub[j]))), f"u[{j}] above its upper bound"
        if mu[j] != 0:
            bound = ub[j] if mu[j] > 0 else lb[j]
            assert np.isfinite(bound), f"bound multiplier {j} of sign {float(mu[j]):+.1e} without that bound"
            shift = max(shift, float(abs(F(float(bound)) - x[j]) / F(max(1.0, abs(float(bound))))))
    scale = row_scale(G, h, u) if m else np.zeros(0)
    for i in range(m):
        assert lam[i] >= 0, f"negative row multiplier lam[{i}] = {float(lam[i]):.3e}"
        if not np.isfinite(h[i]):
            assert lam[i] == 0, f"multiplier on row {i}, which is off"
            continue
        g = [F(float(v)) for v in G[i]]
        value = sum((g[j] * x[j] for j in range(n)), F(0)) - F(float(h[i]))  # G_i u - h_i, exactly
        moved = abs(value) if lam[i] > 0 else max(value, F(0))
        shift = max(shift, float(moved / F(float(scale[i]))))
        for j in range(n):
            r[j] += g[j] * lam[i]
    return shift, float(sum((v * v for v in r), F(0))) ** 0.5


def violation_objective(G, h, u):
    """``sum_i (G_i u - h_i)_+^2``: what RELAXED minimises first."""
    finite = np.isfinite(h)
    return float(np.sum(np.maximum(G[finite] @ u - h[finite], 0.0) ** 2))


def least_violation_reference(u_nom, lb, ub, G, h, rng, starts=6):
    """An independent least-violation value: L-BFGS-B on the convex C^1
    function ``||(G u - h)_+||^2`` over the box, from several starts."""
    from scipy.optimize import minimize

    finite = np.isfinite(h)
    Gf, hf = G[finite], h[finite]

    def fun(u):
        r = np.maximum(Gf @ u - hf, 0.0)
        return float(r @ r), 2.0 * Gf.T @ r

    lo = np.where(np.isfinite(lb), lb, -1e6)
    hi = np.where(np.isfinite(ub), ub, 1e6)
    best = np.inf
    for k in range(starts):
        x0 = np.clip(u_nom if k == 0 else rng.uniform(np.maximum(lo, -5), np.minimum(hi, 5)), lo, hi)
        res = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                       options=dict(ftol=1e-15, gtol=1e-12, maxiter=5000))
        best = min(best, res.fun)
    return best


def daqp_projection(u_nom, lb, ub, G, h):
    """The projection by daqp (a dual active-set solver in C), a second
    independent reference; returns ``(x, exitflag)`` (1 = optimal, -1 = infeasible).

    Used for hypothesis' extreme draws, on some of which quadprog loops forever; its
    default tolerances (absolute 1e-6 on rows, coefficients below 1e-11 read as 0) are tightened."""
    import daqp

    n, m = u_nom.shape[0], G.shape[0]
    big = 1e30
    upper = np.concatenate([np.where(np.isfinite(ub), ub, big), np.where(np.isfinite(h), h, big)])
    lower = np.concatenate([np.where(np.isfinite(lb), lb, -big), np.full(m, -big)])
    A = np.ascontiguousarray(G if m else np.zeros((0, n)))
    x, _fval, exitflag, _info = daqp.solve(np.eye(n), -u_nom, A, upper, lower, np.zeros(n + m, dtype=np.int32),
                                          primal_tol=1e-12, zero_tol=1e-20, presolve=0)
    return np.asarray(x), exitflag


DEGENERATE_FAMILIES = ("around_point", "single_point", "opposite_tight", "duplicates", "thin_slab")


def degenerate_problem(rng: np.random.Generator, n: int, family: str, scale: float):
    """A feasible problem built around a known point ``x0`` (issue 8): ``h = G @ x0 + slack``
    computed in floating point, so rows meant to be tight at ``x0`` hold there only to
    rounding, and the feasible set may be thinner than rounding. Returns
    ``(problem, x0, pinned)``; ``pinned`` says the feasible set is the single point ``x0``.

    - ``around_point``: random rows, the slack zero on about half of them;
    - ``single_point``: rows tight at ``x0`` whose normals positively span the space
      (each normal and its negative, plus random ones): the set is ``{x0}``;
    - ``opposite_tight``: several rows tight at ``x0``, normals of both signs, plus loose rows;
    - ``duplicates``: rows and near-duplicates (relative difference 1e-9 .. 1e-15,
      or exact) of both signs, all tight at ``x0``;
    - ``thin_slab``: pairs ``a.u <= c`` and ``-a.u <= -c + w`` with ``w`` zero or below rounding.

    Every row is then scaled by a random power of ten in 1e-8 .. 1e8, and ``x0``, the
    box and ``u_nom`` by ``scale``.
    """
    x0 = rng.normal(size=n) * scale
    pinned = False
    if family == "around_point":
        G = rng.normal(size=(int(rng.integers(2, 9)), n))
        slack = np.where(rng.random(G.shape[0]) < 0.5, 0.0, rng.uniform(0.0, 1.0, G.shape[0]) * scale)
    elif family == "single_point":
        normals = rng.normal(size=(n, n))
        extra = rng.normal(size=(int(rng.integers(0, 3)), n))
        G = np.vstack([normals, -normals * rng.uniform(0.5, 2.0, size=(n, 1)), extra])
        slack = np.zeros(G.shape[0])
        pinned = True
    elif family == "opposite_tight":
        tight = rng.normal(size=(int(rng.integers(2, 5)), n))
        tight[1::2] *= -1.0
        loose = rng.normal(size=(2, n))
        G = np.vstack([tight, loose])
        slack = np.concatenate([np.zeros(tight.shape[0]), rng.uniform(0.1, 1.0, 2) * scale])
    elif family == "duplicates":
        base = rng.normal(size=(int(rng.integers(1, 3)), n))
        rows = []
        for row in base:
            rows.append(row)
            for relative in (1e-9, 1e-12, 1e-15, 0.0):
                sign = rng.choice([1.0, -1.0])
                rows.append(sign * row * (1.0 + relative * rng.choice([1.0, -1.0])))
        G = np.array(rows)
        slack = np.zeros(G.shape[0])
    elif family == "thin_slab":
        a = rng.normal(size=(int(rng.integers(1, n + 1)), n))
        G = np.vstack([a, -a])
        slack = np.zeros(G.shape[0])
    else:
        raise ValueError(f"unknown family {family!r}")
    h = G @ x0 + slack * np.linalg.norm(G, axis=1)
    if family == "thin_slab":
        # the lower side moved inwards by less than an ulp of its terms: no float in between
        half = G.shape[0] // 2
        h[half:] = -h[:half] - np.abs(h[:half]) * rng.choice([0.0, 1e-17, 2e-17])
    if n == 1 and family != "around_point":
        # one input: the set is {x0} iff rows tight at x0 have normals of both signs
        tight = G[slack == 0.0, 0]
        pinned = bool(np.any(tight > 0) and np.any(tight < 0))
    row_factor = 10.0 ** rng.integers(-8, 9, size=G.shape[0])
    G, h = G * row_factor[:, None], h * row_factor
    width = rng.uniform(0.5, 2.0, size=n) * scale
    lb, ub = x0 - width, x0 + width
    kind = rng.integers(3)
    if kind == 1:
        lb[rng.random(n) < 0.5] = -np.inf
    elif kind == 2:
        ub[:] = np.inf
    u_nom = x0 + rng.normal(size=n) * scale * rng.choice([0.5, 3.0])
    return (u_nom, lb, ub, G, h), x0, pinned
