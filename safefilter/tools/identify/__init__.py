"""Identify the ego plant ``(tau, k)`` from a recorded run: ``safefilter identify``.

Sampled at the command ticks the plant is ``v_{k+1} = a*v_k + b*u_k`` (``a = exp(-dt/tau)``,
``b = k*(1 - a)``), so a run is one linear equation in ``(a, b)`` per tick. Two answers from the same
triples: least squares with 95% intervals (exact for ``tau``, Fieller's for the ratio ``k``), and,
for a noise bound, the set-membership box that holds the true plant whenever the bound holds.
Modules: :mod:`~safefilter.tools.identify.data` (reading, resampling to the command ticks),
:mod:`~safefilter.tools.identify.fit` (the fits), :mod:`~safefilter.tools.identify.report` (printout,
parameters file, figure, CLI).

Usage, input, output and the estimators in full: docs/identify.md.
"""

from safefilter.tools.identify.data import (
    DEFAULT_PRIOR,
    MIN_SAMPLES,
    IdentificationError,
    Run,
    load_bag,
    load_npz,
    load_run,
    resample,
)
from safefilter.tools.identify.fit import Identification, identify, membership_box
from safefilter.tools.identify.report import main, plot_identification, report, write_params_yaml

__all__ = [
    "DEFAULT_PRIOR",
    "MIN_SAMPLES",
    "Identification",
    "IdentificationError",
    "Run",
    "identify",
    "load_bag",
    "load_npz",
    "load_run",
    "main",
    "membership_box",
    "plot_identification",
    "report",
    "resample",
    "write_params_yaml",
]
