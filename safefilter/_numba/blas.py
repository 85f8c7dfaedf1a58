"""numba's check for a BLAS at start-up, without importing ``scipy.linalg``.

The first time a process compiles or loads a kernel, numba imports its numpy implementations, and
one of them (``numba.np.arraymath``) checks on import that a BLAS is there by importing
``scipy.linalg.cython_blas``. Importing ``scipy.linalg`` takes ~0.3 s, a third of a warm start to
the first tick, for kernels that use no BLAS. :func:`check_by_file` imports that module while
numba's ``ensure_blas`` is a check that looks for the extension's file instead, and then puts
numba's own back: a kernel that does use a BLAS (``np.dot``) imports it when it compiles, with
numba's own checks. On a numba whose ``ensure_blas`` differs it stands down (slower, not wrong).
docs/architecture.md, "Compiled code and its cache".
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def _blas_file() -> bool:
    """Whether scipy's ``linalg/cython_blas`` extension is installed (nothing is imported)."""
    spec = importlib.util.find_spec("scipy")  # a top-level package: found, not imported
    places = (spec.submodule_search_locations or []) if spec is not None else []
    return any(any((Path(place) / "linalg").glob("cython_blas.*")) for place in places)


def _ensure_blas_by_file():
    if not _blas_file():
        raise ImportError("scipy 0.16+ is required for linear algebra")  # numba's own message


def check_by_file() -> bool:
    """Import ``numba.np.arraymath`` with the file check (once). Returns whether it was used."""
    if "numba.np.arraymath" in sys.modules:
        return False
    from numba.np import linalg

    original = getattr(linalg, "ensure_blas", None)
    if original is None or "scipy.linalg.cython_blas" not in getattr(original.__code__, "co_names", ()):
        return False
    linalg.ensure_blas = _ensure_blas_by_file
    try:
        from numba.np import arraymath
    finally:
        linalg.ensure_blas = original
    return getattr(arraymath, "ensure_blas", None) is _ensure_blas_by_file
