"""Least squares with 95% intervals, and the set-membership box (see :mod:`safefilter.tools.identify`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safefilter.tools.identify.data import DEFAULT_PRIOR, MIN_SAMPLES, IdentificationError, Run


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found. Times in s, speeds in m/s; intervals are ``(lo, hi)``.

    ``a, b``: least squares of ``v_{k+1} = a v_k + b u_k``; ``cov``: their covariance;
    ``tau, k``: the plant from them; ``a_ci .. k_ci``: 95% intervals; ``box``:
    ``(tau_lo, tau_hi, k_lo, k_hi)`` of the set-membership polygon for ``noise_bound``
    (``None`` when no bound was given); ``polygon``: its vertices in ``(a, b)``; ``skipped``:
    samples the polygon could not use for lack of vertex capacity (the box is then larger).
    """

    dt: float
    n: int
    a: float
    b: float
    cov: np.ndarray
    residual_std: float
    tau: float
    k: float
    a_ci: tuple
    b_ci: tuple
    tau_ci: tuple
    k_ci: tuple
    noise_bound: float | None
    box: tuple | None
    polygon: np.ndarray | None
    prior: tuple
    max_abs_residual: float
    skipped: int = 0

    def predict(self, v, u):
        """One-step prediction ``a v + b u`` of the least-squares model."""
        return self.a * np.asarray(v, dtype=float) + self.b * np.asarray(u, dtype=float)


def _tau_of_a(a: float, dt: float) -> float:
    if a <= 0.0:
        return 0.0
    if a >= 1.0:
        return math.inf
    return -dt / math.log(a)


def _fieller(b: float, one_minus_a: float, var_b: float, var_a: float, cov_ab: float, t2: float):
    """95% interval of ``k = b/(1 - a)``: ``{k : (b - k(1-a))^2 <= t2 Var(b - k(1-a))}`` (Fieller).

    ``Var(b - k(1-a)) = var_b + k^2 var_a + 2 k cov_ab`` (``Cov(b, 1-a) = -cov_ab``).
    Returns ``(-inf, inf)`` when ``1 - a`` is not significantly nonzero (unbounded set).
    """
    qa = one_minus_a**2 - t2 * var_a
    qb = -2.0 * (b * one_minus_a + t2 * cov_ab)
    qc = b**2 - t2 * var_b
    if qa <= 0.0:
        return (-math.inf, math.inf)
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:  # cannot happen with qa > 0 (the estimate itself is inside); rounding only
        k = b / one_minus_a
        return (k, k)
    root = math.sqrt(disc)
    return ((-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa))


def _least_squares(x, u, y):
    X = np.column_stack([x, u])
    n = X.shape[0]
    scale = np.linalg.norm(X, axis=0)
    if np.any(scale == 0.0):
        which = "speeds" if scale[0] == 0.0 else "commands"
        raise IdentificationError(f"no excitation: the {which} are all zero")
    sv = np.linalg.svd(X / scale, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise IdentificationError(
            "no excitation: the speeds are proportional to the commands on every tick "
            "(a steady state); record a run with changing commands")
    theta, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ theta
    dof = n - 2
    XtX_inv = np.linalg.inv(X.T @ X)
    # Measurement noise e on the speeds makes the equation error e_{k+1} - a e_k: correlated
    # with its neighbour (lag 1, negatively), which the textbook s^2 (X^T X)^-1 ignores (it
    # overstates the spread ~1.7x at a = 0.37). The covariance counts that lag
    # (heteroscedasticity and autocorrelation consistent, truncated at lag 1, the exact
    # correlation length of this error), scaled by n/(n - 2) like s^2.
    Xr = X * r[:, None]
    meat = Xr.T @ Xr
    if n > 2:
        lag = Xr[1:].T @ Xr[:-1]
        meat_hac = meat + lag + lag.T
        if np.all(np.linalg.eigvalsh(meat_hac) > 0.0):
            meat = meat_hac
    cov = (n / dof) * XtX_inv @ meat @ XtX_inv
    return theta, cov, r, dof


def identify(run: Run, noise_bound: float | None = None, prior=DEFAULT_PRIOR) -> Identification:
    """Least squares and (with ``noise_bound``) the set-membership box of ``run``'s triples."""
    from scipy import stats

    x, u, y, _ = run.triples()
    n = int(x.size)
    if n < MIN_SAMPLES:
        raise IdentificationError(
            f"too few samples: {n} valid (v_k, u_k, v_k+1) triple(s) in {run.source}, need at least {MIN_SAMPLES}"
            + (f" ({'; '.join(run.notes)})" if run.notes else ""))
    if noise_bound is not None and not (math.isfinite(noise_bound) and noise_bound >= 0.0):
        raise IdentificationError(f"noise bound must be a finite number >= 0, got {noise_bound!r}")
    dt = run.dt
    theta, cov, r, dof = _least_squares(x, u, y)
    a, b = float(theta[0]), float(theta[1])
    t = float(stats.t.ppf(0.975, dof))
    se_a, se_b = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    a_ci = (a - t * se_a, a + t * se_a)
    b_ci = (b - t * se_b, b + t * se_b)
    if not (0.0 < a < 1.0):
        raise IdentificationError(
            f"no excitation or not a first-order lag: least squares gives a = {a:.4g}, outside (0, 1) "
            f"(a = exp(-dt/tau)); record a run with changing commands")
    if a_ci[0] <= 0.0 or a_ci[1] >= 1.0:
        raise IdentificationError(
            f"too little excitation: the 95% interval of a = exp(-dt/tau) is [{a_ci[0]:.4g}, {a_ci[1]:.4g}], "
            f"not inside (0, 1), so tau is not determined; record a run with changing commands")
    tau = _tau_of_a(a, dt)
    k = b / (1.0 - a)
    k_ci = _fieller(b, 1.0 - a, cov[1, 1], cov[0, 0], cov[0, 1], t * t)
    if not all(math.isfinite(c) for c in k_ci):
        raise IdentificationError("too little excitation: the 95% interval of k is unbounded")
    box = polygon = None
    skipped = 0
    if noise_bound is not None:
        try:
            box, polygon, skipped = membership_box(x, u, y, noise_bound, dt, prior)
        except IdentificationError as exc:
            # the least-squares point lies in the set for any W at or above its largest scaled residual
            w_ls = float(np.max(np.abs(r))) / (1.0 + a)
            raise IdentificationError(f"{exc}; with W >= {w_ls:.3g} m/s the least-squares fit explains every tick") from None
    ident = Identification(
        dt=dt, n=n, a=a, b=b, cov=cov, residual_std=math.sqrt(float(r @ r) / dof), tau=tau, k=k,
        a_ci=a_ci, b_ci=b_ci, tau_ci=(_tau_of_a(a_ci[0], dt), _tau_of_a(a_ci[1], dt)), k_ci=k_ci,
        noise_bound=noise_bound, box=box, polygon=polygon, prior=tuple(prior),
        max_abs_residual=float(np.max(np.abs(r))), skipped=skipped,
    )
    return ident


#: Vertex capacity of the polygon: offline runs have hundreds of samples; a cut that would need
#: more vertices is skipped (the set stays a superset) and reported.
POLYGON_CAPACITY = 256


def membership_box(x, u, y, noise_bound: float, dt: float, prior=DEFAULT_PRIOR):
    """``(tau_lo, tau_hi, k_lo, k_hi)`` of the set-membership polygon, its vertices in ``(a, b)``
    and the number of samples skipped for lack of vertex capacity.

    The polygon is :class:`safefilter.cruise.estimation.SetMembership` (the prior quadrilateral cut by
    every sample's slab, rounded outwards). Raises :class:`IdentificationError` when it is
    empty: the data falsify the model for this noise bound.
    """
    from safefilter.cruise.estimation import SetMembership

    tau_lo, tau_hi, k_lo, k_hi = (float(p) for p in prior)
    try:
        sm = SetMembership(dt, tau_lo, tau_hi, k_lo, k_hi, v_noise_bound=noise_bound, capacity=POLYGON_CAPACITY)
    except ValueError as exc:
        raise IdentificationError(f"prior box: {exc}") from None
    sm.update_many(x, u, y)
    if sm.falsified:
        raise IdentificationError(_falsified_message(noise_bound))
    return sm.box, sm.vertices, sm.skipped


def _falsified_message(noise_bound: float) -> str:
    return (f"the data falsify the model for noise bound {noise_bound:g} m/s: no (tau, k) in the prior box "
            f"predicts every tick within the bound (a larger --noise-bound, a wider --prior, or not a "
            f"first-order lag)")


