"""numba's start-up check for a BLAS without importing scipy.linalg (safefilter._numba.blas).

A warm start must not import scipy.linalg for kernels that use no BLAS, numba must still know it
has one, and a kernel that does use it must get numba's own check and scipy's BLAS.
"""

import subprocess
import sys

import numpy as np
import pytest

from safefilter._numba import blas

_WARM_START = r"""
import sys
from safefilter import CruiseFilter, preset
f = CruiseFilter(*preset("robust"))
r = f.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
from numba.np import arraymath, linalg
print("scipy.linalg" in sys.modules, arraymath._HAVE_BLAS, linalg.ensure_blas is blas_by_file, r.status)
"""


def test_a_first_tick_imports_no_scipy_linalg_and_numba_still_has_its_blas():
    code = "from safefilter._numba.blas import _ensure_blas_by_file as blas_by_file\n" + _WARM_START
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    # numba's own ensure_blas is back for the kernels that use a BLAS
    assert done.stdout.split() == ["False", "True", "False", "0"]


def test_a_kernel_that_uses_blas_still_gets_it():
    from numba import njit

    @njit(cache=False)
    def dot(a, b):
        return np.dot(a, b)

    a, b = np.arange(6.0).reshape(2, 3), np.arange(12.0).reshape(3, 4)
    assert np.array_equal(dot(a, b), a @ b)
    assert "scipy.linalg.cython_blas" in sys.modules


def test_no_scipy_means_no_blas(monkeypatch):
    monkeypatch.setattr(blas.importlib.util, "find_spec", lambda name: None)
    assert not blas._blas_file()
    with pytest.raises(ImportError, match="scipy"):
        blas._ensure_blas_by_file()
    monkeypatch.undo()
    assert blas._blas_file()  # scipy is a dependency of osqp and qpsolvers
