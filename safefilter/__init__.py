"""safefilter: an exact, real-time QP safety filter for robots.

Data path, one tick: measurement -> state (and, in ``adaptive`` mode, the
set of plants consistent with the measurements, ``safefilter.cruise.estimation``)
-> nominal law (PMP, closed form) -> constraint rows (on ``c = delta -
xi*(p_f - p)``) -> projection (``safefilter.core``, exact active-set, numba)
-> command. The math and the guarantees: docs/design.md.

Public names::

    from safefilter import CruiseParams, CruiseFilter, simulate, PAPER, preset
    f = CruiseFilter(*preset("learned"))   # a recommended setup: docs/presets.md
"""

from importlib import import_module

from safefilter.cruise.params import PAPER, CruiseParams, FrontCar, Scenario
from safefilter.cruise.presets import PRESETS, Preset, preset

__version__ = "0.1.0"

# Heavier modules (numba kernels, OSQP) load on first use, so that
# `import safefilter` stays cheap for the CLI and the ROS node's start-up.
_LAZY = {
    "CruiseFilter": "safefilter.cruise.filter",
    "StepResult": "safefilter.cruise.filter",
    "simulate": "safefilter.tools.simulation",
    "Trajectory": "safefilter.tools.simulation",
}

__all__ = ["PAPER", "PRESETS", "CruiseParams", "FrontCar", "Preset", "Scenario", "preset", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'safefilter' has no attribute {name!r}")
