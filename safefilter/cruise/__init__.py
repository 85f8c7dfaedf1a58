"""The cruise problem: an ego robot follows a front robot and keeps ``c = delta - xi*(p_f - p) <= 0``.

In data-flow order: :mod:`~safefilter.cruise.params` and :mod:`~safefilter.cruise.presets` (what
the controller knows), :mod:`~safefilter.cruise.plant` (the first-order plant and the front car;
:mod:`~safefilter.cruise.true_plant`, the real robot a simulation sees),
:mod:`~safefilter.cruise.estimation` (the set of plants consistent with the data),
:mod:`~safefilter.cruise.pmp` and :mod:`~safefilter.cruise.prediction` (the nominal laws), then the
tick in stages: :mod:`~safefilter.cruise.memory` (its state), :mod:`~safefilter.cruise.learning`,
:mod:`~safefilter.cruise.rows` (with :mod:`~safefilter.cruise.braking`),
:mod:`~safefilter.cruise.nominal`, :mod:`~safefilter.cruise.tick`, compiled per configuration by
:mod:`~safefilter.cruise.family`; and :mod:`~safefilter.cruise.filter` (:class:`CruiseFilter`, the
tick's Python face). It uses the projection of :mod:`safefilter.core`; docs/cruise.md and
docs/architecture.md.
"""

from importlib import import_module

from safefilter.cruise.params import PAPER, CruiseParams, FrontCar, Scenario
from safefilter.cruise.presets import PRESETS, Preset, preset

# the filter loads the compiled tick: on first use, so that the parameters import cheaply
_LAZY = {"CruiseFilter": "safefilter.cruise.filter", "StepResult": "safefilter.cruise.filter"}

__all__ = ["PAPER", "PRESETS", "CruiseParams", "FrontCar", "Preset", "Scenario", "preset", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'safefilter.cruise' has no attribute {name!r}")
