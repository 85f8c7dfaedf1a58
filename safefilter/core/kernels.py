"""Compiled kernels of the projection core: the entry points, the stages of a solve and the status rule.

``project_into`` / ``project_warm_into`` solve ``min 1/2 ||u - u_nom||^2 s.t. lb <= u <= ub,
G @ u <= h`` by a dual active-set method (Goldfarb & Idnani, 1983, identity Hessian, Givens updates),
the answer recomputed from its active set; when rows and box have no common point, first the rows
loosened by half the contract, then the least-violating point (lexicographic: least violations,
then nearest ``u_nom``). One input takes :mod:`safefilter.core.interval`, two
:mod:`safefilter.core.planar`, ``n > 1`` first the lean pass of :mod:`safefilter.core.fast_path`;
:mod:`safefilter.core.dual_active_set` is the careful solver. Nothing allocates per call (the
caller passes work arrays, :func:`workspace`); nothing raises.

The method, the stages and where each piece lives: docs/core.md ("Implementation notes").
(Past 500 lines: the entry points and the stages of one solve, read together.)
"""

import numpy as np
from numba import types
from numba.extending import overload

# Every kernel: compiled and cached, the GIL released, no zero-division check, no reference
# counting (why: safefilter/_numba/__init__.py)
from safefilter._numba import kernel as _kernel
from safefilter._numba import kernel_inline as _kernel_inline
from safefilter.core._tolerances import _HALF_CONTRACT, _TINY_ROW, CONTRACT, M_MAX, N_MAX
from safefilter.core.dual_active_set import (
    _GI_INFEASIBLE,
    _GI_OK,
    _build_rows,
    _gi_solve,
    _project_shifted,
    _write_duals,
)
from safefilter.core.fallback import _bounds_invalid, _size_fallback, fallback_point
from safefilter.core.fast_path import fast_project, warm_project
from safefilter.core.interval import _interval_duals, _interval_lean, project_interval
from safefilter.core.planar import planar_solve, planar_solve_inlined
from safefilter.names import INVALID_INPUT, OPTIMAL, RELAXED

# The relaxed (lifted) problem has n + m variables and m + 2n rows.
_DIM_MAX = N_MAX + M_MAX
_ROWS_MAX = M_MAX + 2 * N_MAX

# Weight of the distance to u_nom in stage 1 of the relaxed problem: small
# enough not to trade violation for distance beyond ~1e-10, large enough to
# keep the lifted Hessian well conditioned (its condition number is 1/eps).
_RELAX_EPS = 1e-10
# Proximal passes of stage 1 (see project_into), at most, each with the
# weight of the distance multiplied by _PROXIMAL_SHRINK: down to 1e-20, below
# which the lifted problem is too ill-conditioned to gain (measured: at 1e-22
# a 2 x 64 instance came out 5e-11 worse). With these, rows whose coefficients
# differ by up to 1e4 either way end exact (tests/core/test_core.py); 1e6 apart, 4%
# of random instances leave a satisfiable row violated by ~1e-5 relative.
_PROXIMAL_PASSES = 6
_PROXIMAL_SHRINK = 1e-2
# Stage 1 leaves a row violated by at most this (relative to max(1, |h_i|)):
# stage 2 first asks it to hold.
_NEARLY_HOLDS = 1e-6

# Work array layout (float64): A, J, R are row-major blocks of a flat array.
_OFF_A = 0
_OFF_J = _OFF_A + _ROWS_MAX * _DIM_MAX
_OFF_R = _OFF_J + _DIM_MAX * _DIM_MAX
_OFF_B = _OFF_R + _DIM_MAX * _DIM_MAX
_OFF_NORM = _OFF_B + _ROWS_MAX
_OFF_LAM = _OFF_NORM + _ROWS_MAX
_OFF_Y0 = _OFF_LAM + _ROWS_MAX
_OFF_Y = _OFF_Y0 + _DIM_MAX
_OFF_D = _OFF_Y + _DIM_MAX
_OFF_Z = _OFF_D + _DIM_MAX
_OFF_RV = _OFF_Z + _DIM_MAX
_OFF_H2 = _OFF_RV + _DIM_MAX
_OFF_U1 = _OFF_H2 + M_MAX
FWORK_SIZE = _OFF_U1 + 2 * N_MAX  # stage 1's point and a trial point

# Integer work: active set (indices into the rows), row -> is active flag,
# row -> index of the G row it came from (or -1 for bounds).
_IOFF_ACT = 0
_IOFF_FLAG = _IOFF_ACT + _DIM_MAX
_IOFF_ROWMAP = _IOFF_FLAG + _ROWS_MAX
# the active set of the last lean solve (fast_path.py): count (-1: none), rows
_IOFF_WARM = _IOFF_ROWMAP + _ROWS_MAX
IWORK_SIZE = _IOFF_WARM + N_MAX + 1


def workspace():
    """Fresh work arrays ``(fwork, iwork)`` for :func:`project_into`.

    One pair per thread: the kernels release the GIL and write into them.
    """
    return np.zeros(FWORK_SIZE), np.zeros(IWORK_SIZE, dtype=np.int64)


@_kernel
def _views(fwork, iwork):
    A = fwork[_OFF_A:_OFF_J].reshape((_ROWS_MAX, _DIM_MAX))
    J = fwork[_OFF_J:_OFF_R].reshape((_DIM_MAX, _DIM_MAX))
    R = fwork[_OFF_R:_OFF_B].reshape((_DIM_MAX, _DIM_MAX))
    return (
        A,
        J,
        R,
        fwork[_OFF_B:_OFF_NORM],
        fwork[_OFF_NORM:_OFF_LAM],
        fwork[_OFF_LAM:_OFF_Y0],
        fwork[_OFF_Y0:_OFF_Y],
        fwork[_OFF_Y:_OFF_D],
        fwork[_OFF_D:_OFF_Z],
        fwork[_OFF_Z:_OFF_RV],
        fwork[_OFF_RV:_OFF_H2],
        fwork[_OFF_H2:_OFF_U1],
        fwork[_OFF_U1:FWORK_SIZE],
        iwork[_IOFF_ACT:_IOFF_FLAG],
        iwork[_IOFF_FLAG:_IOFF_ROWMAP],
        iwork[_IOFF_ROWMAP:IWORK_SIZE],
    )


@_kernel
def _clip_into(y, lb, ub, u):
    """``u = clip(y[:n], lb, ub)``: an active bound holds to rounding after the
    active-set solve; clipping makes it hold exactly (bounds are cheap to be
    exact about, and actuators saturate on them)."""
    for j in range(u.shape[0]):
        x = y[j]
        if x < lb[j]:
            x = lb[j]
        if x > ub[j]:
            x = ub[j]
        u[j] = x


@_kernel
def _write_slack(G, h, u, slack):
    m = G.shape[0]
    for i in range(m):
        if h[i] == np.inf:
            slack[i] = 0.0
            continue
        s = -h[i]
        for j in range(G.shape[1]):
            s += G[i, j] * u[j]
        slack[i] = s if s > 0.0 else 0.0


@_kernel
def _norm2(x, count):
    """The 2-norm of ``x[:count]`` without overflow or underflow."""
    largest = 0.0
    for j in range(count):
        largest = max(largest, abs(x[j]))
    if largest == 0.0:
        return 0.0
    total = 0.0
    if 1e-150 < largest < 1e150:
        for j in range(count):
            total += x[j] * x[j]
        return np.sqrt(total)
    for j in range(count):
        total += (x[j] / largest) ** 2
    return largest * np.sqrt(total)


@_kernel
def _violation_objective(G, h, u):
    """``sum_i (G_i u - h_i)_+^2`` over the rows with finite ``h``."""
    total = 0.0
    for i in range(G.shape[0]):
        if h[i] == np.inf:
            continue
        residual = -h[i]
        for j in range(u.shape[0]):
            residual += G[i, j] * u[j]
        if residual > 0.0:
            total += residual * residual
    return total


@_kernel
def _contract_excess(G, h, u):
    """``max_i (G_i u - h_i) / max(1, |h_i|, ||G_i|| ||u||)`` over the rows
    with finite ``h`` (0 without rows): the answer is within the contract
    iff this is ``<= CONTRACT``. Zero rows count (``0 <= h_i``)."""
    n = u.shape[0]
    u_norm = _norm2(u, n)
    worst = 0.0
    for i in range(G.shape[0]):
        if h[i] == np.inf:
            continue
        residual = -h[i]
        for j in range(n):
            residual += G[i, j] * u[j]
        if residual <= 0.0:
            continue
        scale = max(1.0, abs(h[i]), _norm2(G[i], n) * u_norm)
        worst = max(worst, residual / scale)
    return worst


@_kernel_inline
def _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """The O(1) size checks of :func:`_project` (see its docstring)."""
    n = u_nom.shape[0]
    m = G.shape[0]
    return not (n < 1 or n > N_MAX or m > M_MAX or lb.shape[0] != n or ub.shape[0] != n or G.shape[1] != n
                or h.shape[0] != m or u.shape[0] != n or slack.shape[0] != m or dual.shape[0] != m + n
                or fwork.shape[0] < FWORK_SIZE or iwork.shape[0] < IWORK_SIZE)


@_kernel_inline
def _planar(u_nom, lb, ub, G, h, u, slack, dual, iwork):
    """The two-input solve (:mod:`safefilter.core.planar`: one compiled function shared by
    the entries other than :func:`project_into`, called with the inputs as scalars; inlined
    in all of them, it measured +20 s of first compilation): its status, ``u`` written if
    ``>= 0``; ``-1``: the general code decides."""
    status, v0, v1 = planar_solve(u_nom[0], u_nom[1], lb[0], lb[1], ub[0], ub[1], G, h, slack, dual,
                                  iwork[_IOFF_WARM:IWORK_SIZE])
    if status >= 0:
        u[0] = v0
        u[1] = v1
    return status


@_kernel_inline
def _cleared_or_invalid(u_nom, lb, ub, G, h, u, slack, dual):
    """``dual`` and ``slack`` zeroed; True (with ``u`` the fallback point) when the values are not a
    problem: NaN/inf in ``u_nom`` or ``G``, NaN or ``-inf`` in ``h``, bounds that admit no point."""
    n = u_nom.shape[0]
    m = G.shape[0]
    for i in range(m + n):
        dual[i] = 0.0
    for i in range(m):
        slack[i] = 0.0
    invalid = _bounds_invalid(lb, ub)
    for j in range(n):
        if not np.isfinite(u_nom[j]):
            invalid = True
    for i in range(m):
        if np.isnan(h[i]) or h[i] == -np.inf:
            invalid = True
        for j in range(n):
            if not np.isfinite(G[i, j]):
                invalid = True
    if invalid:
        fallback_point(lb, ub, u)
    return invalid


@_kernel_inline
def _zero_row_violated(G, h, h_shift):
    """Whether a row has a zero normal and ``h < 0`` (no input satisfies it); ``h_shift`` zeroed."""
    violated = False
    for i in range(G.shape[0]):
        zero = True
        for j in range(G.shape[1]):
            if abs(G[i, j]) > _TINY_ROW:
                zero = False
        if zero and h[i] < 0.0:
            violated = True
        h_shift[i] = 0.0
    return violated


@_kernel
def project_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """Solve the projection (cold); see :func:`_project`.

    One input (:func:`_interval_lean`) and two (``planar_solve``, inlined here: the entry
    compiled callers use; 116-118 ns against 120-121 ns for the call at 2x4, +4 s of first
    compilation) are tried here before the call into :func:`_project`: that call passes the
    ten arrays again (~70 words), measured as a third of a one-input solve. (Doing the same
    for the lean ``n > 1`` solve saves ~20 ns but, inlined in every entry point, tripled
    the first compilation: not done.)"""
    n = u_nom.shape[0]
    if n <= 2 and _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        if n == 1:
            status = _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, G.shape[0])
        else:
            status, v0, v1 = planar_solve_inlined(u_nom[0], u_nom[1], lb[0], lb[1], ub[0], ub[1], G, h, slack,
                                                  dual, iwork[_IOFF_WARM:IWORK_SIZE])
            if status >= 0:
                u[0] = v0
                u[1] = v1
        if status >= 0:
            return status
    return _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, False)


@_kernel
def project_feasible_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """The projection for callers with a fallback of their own: :func:`_project`'s lean pass
    and first dual active-set solve, without its one- and two-input paths and its stages for
    an empty set.

    ``OPTIMAL``: the projection, within the contract, with its multipliers (for ``n > 2``
    :func:`project_into`'s answer bit for bit; for one or two inputs the same point to
    rounding, which :func:`project_into` reaches by other arithmetic). ``RELAXED``: no point
    was found (the set is empty, or thinner than rounding); then ``u`` is ``u_nom`` clipped to
    the box, **not** the least-violating point, ``slack = (G u - h)_+`` and ``dual`` zero.
    ``INVALID_INPUT`` as in :func:`_project`. For a caller that falls back on its own whenever
    it is not ``OPTIMAL`` (:func:`project_feasible_planar_into`): it compiles about half of what
    :func:`project_into` does."""
    n = u_nom.shape[0]
    m = G.shape[0]
    if not _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        _size_fallback(lb, ub, u, slack, dual)
        return INVALID_INPUT
    if _cleared_or_invalid(u_nom, lb, ub, G, h, u, slack, dual):
        return INVALID_INPUT
    # the lean pass first, as in _project (the same answer where it accepts, about twice as fast
    # at 16 inputs)
    if n > 1 and fast_project(u_nom, lb, ub, G, h, u, dual, fwork[_OFF_A:_OFF_J], iwork[_IOFF_ACT:_IOFF_FLAG],
                              iwork[_IOFF_FLAG:_IOFF_ROWMAP], iwork[_IOFF_WARM:IWORK_SIZE]):
        return OPTIMAL
    A, J, R, b, norm, lam, y0, y, d, z, rv, h2, u1, act, flag, rowmap = _views(fwork, iwork)
    # a row no input can satisfy (zero normal, h < 0): the set is empty
    empty = _zero_row_violated(G, h, h2)
    if not empty:
        code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag,
                                   rowmap, 8 * (n + m) + 32)
        if code == _GI_OK:
            _clip_into(y, lb, ub, u)
            _write_duals(q, act, lam, rowmap, norm, n, m, dual)
            return OPTIMAL
    for i in range(m + n):  # the lean pass may have written some before it declined
        dual[i] = 0.0
    _clip_into(u_nom, lb, ub, u)
    _write_slack(G, h, u, slack)
    return RELAXED


@_kernel
def project_feasible_planar_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """:func:`project_feasible_into` with :func:`project_into`'s two-input solve tried first: for a
    two-input caller that wants the least-violating point only sometimes (the obstacle filter's
    tick), the same ``OPTIMAL`` answers as :func:`project_into` bit for bit, and ``RELAXED``
    without the cost of the least violation (milliseconds at 64 rows); then it calls
    :func:`project_into` itself if it needs that point."""
    if u_nom.shape[0] == 2 and _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        status = _planar(u_nom, lb, ub, G, h, u, slack, dual, iwork)
        if status >= 0:
            return status
    return project_feasible_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork)


@_kernel
def project_warm_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
    """:func:`project_into` that first tries the active set of the previous
    call with the same ``iwork`` (``fast_path.warm_project``): the same
    answer, bit for bit, whenever the active set is unique."""
    n = u_nom.shape[0]
    if n <= 2 and _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        if n == 1:
            status = _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, G.shape[0])
        else:
            status = _planar(u_nom, lb, ub, G, h, u, slack, dual, iwork)
        if status >= 0:
            return status
    return _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, True)


@_kernel
def _project(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork, warm_start):
    """Solve the projection; write ``u`` (n,), ``slack`` (m,), ``dual`` (m + n,).

    Returns the status, by one rule on every path:

    - ``OPTIMAL``: the answer violates no row or bound beyond the contract
      (``CONTRACT`` = 1e-12 relative to ``max(1, |h_i|, ||G_i|| ||u||)``;
      bounds hold exactly); ``slack`` is zero and ``dual`` holds the
      multipliers. A feasible set thinner than rounding (a single point,
      rows tight at one point from both sides) is feasible.
    - ``RELAXED``: the least violation exceeds the contract. ``u`` is the
      least-violating admissible point (module docstring), exact: rows that
      can hold, hold within the contract. ``slack = (G u - h)_+``, ``dual`` zero.
    - ``INVALID_INPUT``: NaN/inf in ``u_nom``, ``G``, ``h`` (``h_i = +inf`` is
      allowed and disables row i), NaN bounds, ``lb = +inf``, ``ub = -inf``
      or ``lb > ub``: ``u`` is :func:`fallback_point`. Also arrays of
      inconsistent sizes (``lb``, ``ub``, ``u`` not of length n, ``G`` not
      ``(m, n)``, ``h``/``slack`` not of length m, ``dual`` not ``m + n``,
      ``n`` outside ``1..N_MAX``, ``m > M_MAX``, ``fwork``/``iwork`` shorter
      than ``FWORK_SIZE``/``IWORK_SIZE``): checked first, in O(1), and
      answered by :func:`_size_fallback` without touching memory outside
      the arrays, whatever the caller passes.
    """
    n = u_nom.shape[0]
    m = G.shape[0]
    if not _sizes_consistent(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork):
        _size_fallback(lb, ub, u, slack, dual)
        return INVALID_INPUT
    if n == 1:
        status1 = _interval_lean(G, h, u_nom, lb, ub, u, slack, dual, m)
        if status1 >= 0:
            return status1
        for i in range(m + n):
            dual[i] = 0.0
        # interval fast path on a contiguous copy of the column of G (the
        # strided view measured slower); project_interval checks the values
        # itself and handles rows that no input can satisfy
        g = fwork[_OFF_D:_OFF_D + m]
        for i in range(m):
            g[i] = G[i, 0]
        u0, status1 = project_interval(u_nom[0], lb[0], ub[0], g, h, slack)
        u[0] = u0
        if status1 == RELAXED and _contract_excess(G, h, u) <= CONTRACT:
            status1 = OPTIMAL
            for i in range(m):
                slack[i] = 0.0
        if status1 == OPTIMAL:
            _interval_duals(u_nom[0], u0, lb[0], ub[0], g, h, m, dual)
        return status1

    if _cleared_or_invalid(u_nom, lb, ub, G, h, u, slack, dual):
        return INVALID_INPUT

    # The lean solve (fast_path.py) answers the well-conditioned cases; what
    # it does not accept is solved below, as if it had not been tried.
    lean = fwork[_OFF_A:_OFF_J]
    active = iwork[_IOFF_ACT:_IOFF_FLAG]
    flags = iwork[_IOFF_FLAG:_IOFF_ROWMAP]
    warm = iwork[_IOFF_WARM:IWORK_SIZE]
    if _lean(warm_start, u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm):
        return OPTIMAL

    A, J, R, b, norm, lam, y0, y, d, z, rv, h2, u1, act, flag, rowmap = _views(fwork, iwork)
    u_try = u1[N_MAX:N_MAX + n]
    u1 = u1[:n]

    # rows that no input can satisfy (zero normal, h < 0) stay violated whatever
    # we do; the rest of the problem is solved as if they were not there.
    zero_row_violated = _zero_row_violated(G, h, h2)

    max_iter = 8 * (n + m) + 32
    code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag, rowmap,
                               max_iter)
    if code == _GI_OK:
        _clip_into(y, lb, ub, u)
        if not zero_row_violated:
            # rows hold to a few ulps of their terms (_verified): no slack to report
            _write_duals(q, act, lam, rowmap, norm, n, m, dual)
            return OPTIMAL
        _write_slack(G, h, u, slack)
        return _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m)

    # Infeasible, or a set too thin for the first solve to tell (a single
    # point, rows tight at one point from both sides, where rounding leaves
    # no common float). Stage 0: the projection onto the rows loosened by
    # half the contract, relative to the size of their terms. If that exists
    # it is within the contract of the original rows: OPTIMAL.
    # (Scale-free: the contract's floor of 1 would let rows with small terms
    # move by far more than rounding. _classify judges the answer.)
    u_size = 0.0
    for j in range(n):
        u_size = max(u_size, abs(u_nom[j]))
    for i in range(m):
        g_size = 0.0
        for j in range(n):
            g_size = max(g_size, abs(G[i, j]))
        h2[i] = _HALF_CONTRACT * max(abs(h[i]), g_size * u_size)
    code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag, rowmap,
                               max_iter)
    if code == _GI_OK:
        _clip_into(y, lb, ub, u)
        _write_slack(G, h, u, slack)
        status = _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m)
        if status == OPTIMAL:
            return OPTIMAL

    # Stage 1: the lifted least-violation problem.
    # Weigh the distance by eps * (largest coefficient)^2: in the units of the
    # violations, so the trade-off does not depend on how G, h or u are scaled.
    for i in range(m):
        h2[i] = 0.0
    largest = 0.0
    for i in range(m):
        for j in range(n):
            largest = max(largest, abs(G[i, j]))
    # The weight trades violation for distance by ~eps relative; proximal
    # passes (the distance now measured from the last answer, with a weight
    # smaller each time) take that trade-off away, also for rows whose
    # coefficients are small next to the largest (their curvature is small).
    weight = _RELAX_EPS
    for j in range(n):
        u1[j] = u_nom[j]
    best = np.inf
    for _pass in range(_PROXIMAL_PASSES):
        scale = np.sqrt(weight) * largest
        nrows, dim = _build_rows(G, h, h2, lb, ub, n, A, b, norm, rowmap, scale)
        for j in range(dim):
            y0[j] = scale * u1[j] if j < n else 0.0
        max_iter_lift = 8 * (dim + nrows) + 32
        code, q = _gi_solve(A, b, norm, nrows, dim, y0, y, J, R, lam, d, z, rv, act, flag, max_iter_lift)
        if code != _GI_OK and _pass > 0:
            break
        moved = False
        for j in range(n):
            x = y[j] / scale
            # the lifted solve holds the box to rounding; make it exact
            if x < lb[j]:
                x = lb[j]
            if x > ub[j]:
                x = ub[j]
            if x != u1[j]:
                moved = True
            u_try[j] = x
        # a proximal step never increases the violation in exact arithmetic;
        # one that does by more than rounding (the objective is flat to ~1e-16
        # relative at its minimum, so compare with room) is a lifted problem
        # too ill-conditioned at this weight: keep the last point
        violation = _violation_objective(G, h, u_try)
        if violation > best * (1.0 + 1e-9):
            break
        best = violation
        for j in range(n):
            u1[j] = u_try[j]
        if not moved:
            break
        weight *= _PROXIMAL_SHRINK
    _write_slack(G, h, u1, slack)
    # Stage 2: the closest point to u_nom among those with no more violation.
    # A row the weight left violated by a hair (a row of small coefficients
    # next to large ones gets little weight) is first asked to hold (within
    # half the contract): if that is feasible the violation vector only
    # shrank, so it is the least violation, exact (issue 12, defect 3);
    # if not, the rows keep stage 1's violation.
    nearly = False
    for i in range(m):
        if slack[i] > 0.0 and slack[i] <= _NEARLY_HOLDS * max(1.0, abs(h[i])):
            nearly = True
    code = _GI_INFEASIBLE
    # exactly first; at a degenerate vertex rounding may need half the contract
    for margin in (0.0, _HALF_CONTRACT):
        if not nearly or code == _GI_OK:
            break
        for i in range(m):
            floor = max(1.0, abs(h[i]))
            h2[i] = margin * floor if slack[i] <= _NEARLY_HOLDS * floor else slack[i]
        code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag,
                                   rowmap, max_iter)
    if code != _GI_OK:
        _write_slack(G, h, u1, slack)
        for i in range(m):
            h2[i] = slack[i]
        code, q = _project_shifted(u_nom, lb, ub, G, h, h2, A, J, R, b, norm, lam, y0, y, d, z, rv, act, flag,
                                   rowmap, max_iter)
    if code == _GI_OK:
        _clip_into(y, lb, ub, u)
    else:
        for j in range(n):
            u[j] = u1[j]
        q = -1
    _write_slack(G, h, u, slack)
    return _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m)


def _lean(warm_start, u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm):
    """The lean solve of :func:`_project`: ``warm_project`` (the previous active set first)
    or ``fast_project`` (cold)."""
    if warm_start:
        return warm_project(u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm)
    return fast_project(u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm)


@overload(_lean, inline="always", prefer_literal=True)
def _lean_compiled(warm_start, u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm):
    # A constant warm_start (the entry points pass True or False) picks one lean solve at
    # compile time, so the cold entries do not compile warm_project (7-9 s CPU of the first
    # compilation of project_into, numba's compile events; numba does not prune a branch on
    # a literal argument, hence the overload). A run-time warm_start compiles both, as before.
    if isinstance(warm_start, types.BooleanLiteral):
        chosen = warm_project if warm_start.literal_value else fast_project

        def constant(warm_start, u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm):
            return chosen(u_nom, lb, ub, G, h, u, dual, lean, active, flags, warm)

        return constant
    return _lean


@_kernel
def _classify(G, h, u, slack, dual, q, act, lam, rowmap, norm, n, m):
    """The one status rule at a computed answer ``u`` with ``slack`` written:
    ``OPTIMAL`` (slack cleared, multipliers of the last projection written
    when it succeeded, ``q >= 0``) if no row is violated beyond the contract,
    else ``RELAXED``."""
    if _contract_excess(G, h, u) > CONTRACT or q < 0:
        return RELAXED
    for i in range(m):
        slack[i] = 0.0
    _write_duals(q, act, lam, rowmap, norm, n, m, dual)
    return OPTIMAL
