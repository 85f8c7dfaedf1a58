"""The compile options of every compiled kernel of the package, in one place.

Every kernel is compiled once and cached, with the GIL released; divisions
run without Python's zero check (``error_model="numpy"``: a zero divisor
gives inf/NaN, which the code guards against where it can occur, and the
control loop can never raise ``ZeroDivisionError``); and without reference
counting (numba's ``_nrt=False``): the kernels only read and write arrays
their caller owns, never allocate, keep or return one, so the counting is
pure cost -- an atomic incref/decref pair per array argument and per view.
Measured here: ~200 ns of a 1-input solve, and ~100 ns of the ~125 ns cruise
tick in a compiled loop (its ``work[0]``, ``mem[...]`` views), 26 ns
without. A kernel that allocates or returns a new view does not compile
under ``_nrt=False``, so this cannot silently leak. The option is private
to numba (hence the ``numba < 0.70`` pin in pyproject.toml).
"""

from safefilter._numba import blas, cache, flags, inlining

# before any kernel below is decorated: numba must find a writable cache (a read-only install)
cache.ensure_writable_cache(cache.PACKAGE_ROOT)
# and two processes compiling overloads of one function at once must not overwrite each other's index
cache.lock_index_writes()
# numba's IR inlining, without the two copies of each freshly built callee it throws away
inlining.skip_fresh_copies()
# and its cache of overload implementations, keyed by the compile flags, without rebuilding their dicts
flags.faster_flag_keys()
# and its start-up check for a BLAS without importing scipy.linalg (~0.3 s of a warm start)
blas.check_by_file()

from numba import njit  # noqa: E402

#: Options of every kernel (pass a signature first for an eagerly compiled one).
OPTIONS = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}

#: The same for a C function (numba ``cfunc``; the caching is switched on by its caller).
CFUNC_OPTIONS = {"nopython": True, "error_model": "numpy", "_nrt": False}

kernel = njit(**OPTIONS)
#: Inlined into its callers at numba IR level (small helpers of a hot loop).
kernel_inline = njit(inline="always", **OPTIONS)
