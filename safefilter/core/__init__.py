"""The projection core: an exact, allocation-free QP projection, numba-compiled.

``project(u_nom, lb, ub, G, h) -> (u, status, slack)`` solves, for ``n <= 16`` inputs and
``m <= 64`` rows, ``min 1/2 ||u - u_nom||^2  s.t.  lb <= u <= ub,  G @ u <= h``, with one status
rule on every path: ``OPTIMAL`` (within the contract, 1e-12 relative), ``RELAXED`` (the
least-violating admissible point, ``slack = (G u - h)_+``) or ``INVALID_INPUT`` (non-finite or
inconsistent data; the point of the box nearest zero). Wrong shapes raise ``ValueError`` naming the
argument; values never raise. :class:`Projector` is the same with preallocated arrays, for a loop;
the kernels are in :mod:`safefilter.core.kernels`, callable from other compiled code.

The contract, the methods and the fast paths: docs/core.md. This package imports only itself,
``safefilter.names`` and ``safefilter._numba`` (docs/architecture.md).
"""

from __future__ import annotations

import threading

import numpy as np

from safefilter.core.interval import project_interval
from safefilter.core.kernels import (
    INVALID_INPUT,
    M_MAX,
    N_MAX,
    OPTIMAL,
    RELAXED,
    project_into,
    workspace,
)
from safefilter.core.packed import (
    PACKED_DUAL,
    PACKED_G,
    PACKED_H,
    PACKED_LB,
    PACKED_SLACK,
    PACKED_U,
    PACKED_U_NOM,
    PACKED_UB,
    packed_workspace,
    project_bound,
    project_bound_warm,
    project_packed,
    project_packed_warm,
)

from safefilter.names import STATUS_NAMES

__all__ = [
    "OPTIMAL",
    "RELAXED",
    "INVALID_INPUT",
    "STATUS_NAMES",
    "N_MAX",
    "M_MAX",
    "project",
    "project_interval",
    "Projector",
    "check_problem",
    "check_sizes",
]


def _as_vector(name: str, value, n: int | None = None) -> np.ndarray:
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim == 0 and n is not None:
        array = np.full(n, float(array))
    if array.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {array.shape}")
    if n is not None and array.shape[0] != n:
        raise ValueError(f"{name} must have length {n}, got {array.shape[0]}")
    return array


def check_problem(u_nom, lb, ub, G, h):
    """``(u_nom, lb, ub, G, h)`` as contiguous float64 arrays of consistent sizes, else ``ValueError``
    naming the argument: the boundary check of every backend (values are the kernels' business)."""
    u_nom = _as_vector("u_nom", u_nom)
    n = u_nom.shape[0]
    if not 1 <= n <= N_MAX:
        raise ValueError(f"u_nom must have 1 to {N_MAX} entries, got {n}")
    lb = _as_vector("lb", lb, n)
    ub = _as_vector("ub", ub, n)
    G = np.ascontiguousarray(G, dtype=np.float64)
    if G.size == 0:
        G = G.reshape(0, n) if G.ndim != 2 or G.shape[1] != n else G
    if G.ndim != 2 or G.shape[1] != n:
        raise ValueError(f"G must have shape (m, {n}), got {G.shape}")
    m = G.shape[0]
    if m > M_MAX:
        raise ValueError(f"G must have at most {M_MAX} rows, got {m}")
    h = _as_vector("h", h)
    if h.shape[0] != m:
        raise ValueError(f"h must have length {m} (the rows of G), got {h.shape[0]}")
    return u_nom, lb, ub, G, h


def check_sizes(n, m) -> tuple[int, int]:
    """``(n, m)`` as ints, or ``ValueError`` naming the one out of range."""
    n, m = int(n), int(m)
    if not 1 <= n <= N_MAX:
        raise ValueError(f"n must be in 1..{N_MAX}, got {n}")
    if not 0 <= m <= M_MAX:
        raise ValueError(f"m must be in 0..{M_MAX}, got {m}")
    return n, m


_thread_work = threading.local()


def _work():
    work = getattr(_thread_work, "arrays", None)
    if work is None:
        work = _thread_work.arrays = workspace()
    return work


def project(u_nom, lb, ub, G, h):
    """Project ``u_nom`` onto ``{lb <= u <= ub, G u <= h}``.

    Returns ``(u, status, slack)``: new arrays ``u`` (n,) and ``slack`` (m,),
    and the status code (see the module docstring).
    """
    u_nom, lb, ub, G, h = check_problem(u_nom, lb, ub, G, h)
    n, m = u_nom.shape[0], G.shape[0]
    u = np.empty(n)
    slack = np.empty(m)
    dual = np.empty(m + n)
    fwork, iwork = _work()
    status = project_into(u_nom, lb, ub, G, h, u, slack, dual, fwork, iwork)
    return u, int(status), slack


class Projector:
    """A projection of fixed size ``(n, m)`` with its own preallocated arrays.

    ``solve(u_nom, lb, ub, G, h)`` returns ``(u, status, slack)`` where ``u``
    and ``slack`` are views of arrays owned by the projector, overwritten by
    the next call (copy them to keep them); ``dual`` holds the multipliers
    of the last ``OPTIMAL`` solve: ``u - u_nom + G.T @ dual[:m] + dual[m:] = 0``
    with ``dual[:m] >= 0`` and ``dual[m + j]`` positive at an active upper
    bound, negative at an active lower bound.

    Inputs must already be C-contiguous float64 arrays (this is the hot
    path; ``check=True`` converts and checks them, raising ``ValueError``).
    Without the check, a problem of another size than the projector's, or
    inconsistent array lengths, is answered ``INVALID_INPUT`` by the compiled
    entry (an O(1) check: nothing outside the arrays is read or written; ``u``
    is then, per component, the point of ``[lb_j, ub_j]`` nearest zero where
    both are given, else 0).

    ``warm_start=True``: each solve first tries the active set of the
    previous one (a control loop's active set rarely changes), accepted only
    if it is the KKT point; the answer is the cold solve's, bit for bit,
    whenever the active set is unique (``safefilter.core.fast_path``).

    ``bind(u_nom, lb, ub, G, h)`` copies a problem into the projector once;
    then ``solve()`` without arguments solves it. The bound arrays are the
    attributes ``u_nom``, ``lb``, ``ub``, ``G``, ``h``: write new values into
    them in place (``projector.u_nom[:] = ...``) between solves. One array
    crosses into compiled code per call instead of six.
    """

    def __init__(self, n: int, m: int, warm_start: bool = False):
        self.n, self.m = n, m = check_sizes(n, m)
        self.warm_start = bool(warm_start)
        self._kernel = project_packed_warm if self.warm_start else project_packed
        self._bound_kernel = project_bound_warm if self.warm_start else project_bound
        self._work = packed_workspace(n, m, bound=True)
        # views of the packed work array, which the kernel writes
        self.u = self._work[PACKED_U:PACKED_U + n]
        self.slack = self._work[PACKED_SLACK:PACKED_SLACK + m]
        self.dual = self._work[PACKED_DUAL:PACKED_DUAL + m + n]
        self._bound = False

    def bind(self, u_nom, lb, ub, G, h) -> "Projector":
        """Copy the problem into the projector (checked: ``ValueError`` naming
        the argument); ``solve()`` then takes no arguments. Returns ``self``."""
        u_nom, lb, ub, G, h = check_problem(u_nom, lb, ub, G, h)
        if u_nom.shape[0] != self.n or G.shape[0] != self.m:
            raise ValueError(
                f"problem has n={u_nom.shape[0]}, m={G.shape[0]}; this Projector is n={self.n}, m={self.m}"
            )
        n, m = self.n, self.m
        self.u_nom = self._work[PACKED_U_NOM:PACKED_U_NOM + n]
        self.lb = self._work[PACKED_LB:PACKED_LB + n]
        self.ub = self._work[PACKED_UB:PACKED_UB + n]
        self.h = self._work[PACKED_H:PACKED_H + m]
        self.G = self._work[PACKED_G:PACKED_G + m * n].reshape(m, n)
        self.u_nom[:], self.lb[:], self.ub[:], self.G[:], self.h[:] = u_nom, lb, ub, G, h
        self._bound = True
        return self

    def solve(self, u_nom=None, lb=None, ub=None, G=None, h=None, check: bool = False):
        if u_nom is None:
            if not self._bound or not (lb is None and ub is None and G is None and h is None):
                raise ValueError("solve() without u_nom solves the bound problem: call bind() first, pass no arrays")
            status = self._bound_kernel(self._work)
            return self.u, status, self.slack
        if check:
            u_nom, lb, ub, G, h = check_problem(u_nom, lb, ub, G, h)
            if u_nom.shape[0] != self.n or G.shape[0] != self.m:
                raise ValueError(
                    f"problem has n={u_nom.shape[0]}, m={G.shape[0]}; this Projector is n={self.n}, m={self.m}"
                )
        status = self._kernel(u_nom, lb, ub, G, h, self._work)
        return self.u, status, self.slack
