"""Presets: one word per recommended setup, the same in Python, the node's YAML and the CLI.

A preset names a mode and the :class:`~safefilter.cruise.params.CruiseParams` fields it
sets; explicit values override it::

    from safefilter import CruiseFilter, preset
    f = CruiseFilter(*preset("learned", v_noise_bound=0.002, p_noise_bound=0.002))

What each assumes, when to use it and what it measured: docs/presets.md.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

from safefilter.cruise.params import CruiseParams
from safefilter.names import MODES

__all__ = ["PRESETS", "Preset", "UnsafeModeWarning", "check_mode", "mode_defaults", "preset", "preset_values",
           "warn_unsafe_mode"]

#: The predictive plan with the settings measured best on the random family (docs/presets.md).
_PLAN = dict(nominal="predictive", graded_blocks=1, block=16, horizon_rows="rate", horizon_margin=0.0)
#: The smallest box holding the paper's model (0.3, 1.2) and its plant (0.1, 1.4).
_PAPER_BOX = dict(tau_lo=0.1, tau_hi=0.3, k_lo=1.2, k_hi=1.4)
#: The prior box of the random family and of the LIMO (config/limo_adaptive.yaml).
_PRIOR_BOX = dict(tau_lo=0.05, tau_hi=0.5, k_lo=0.8, k_hi=2.0)

#: The real robot's falsification recovery (docs/design.md 6.4): 0.1 m/s per hold covers a command
#: delay up to 0.1 s on the prior box (docs/realism.md; 0.05 left 1 of 100 such runs stopped).
_RECOVERY = dict(falsify_recovery="relearn", v_disturbance_max=0.1)

#: ``{name: (mode, {CruiseParams field: value})}``; every other field keeps its default (the paper's numbers).
PRESETS = {
    "paper": ("paper", {}),
    "robust": ("robust", dict(sampling="exact", alpha1=30.0, **_PAPER_BOX, **_PLAN)),
    # horizon_caution: the first hold's cost over the learned gain interval while it is wide;
    # _RECOVERY: a falsified model learns again (a larger disturbance bound) instead of stopping
    # for good (docs/design.md 6.4)
    "learned": ("adaptive", dict(sampling="exact", alpha1=30.0, **_PRIOR_BOX, **_PLAN, horizon_caution=1.0,
                                 **_RECOVERY)),
    "learned_cruise": ("adaptive", dict(sampling="exact", alpha1=30.0, **_PRIOR_BOX, **_PLAN, horizon_caution=1.0,
                                        **_RECOVERY, invariant="braking")),
    # learned, plus the real robot's row (docs/design.md section 10) on the learned box: a LIMO's delay,
    # second pole, odometry age and a front braking to a stop; u_min = 0 (a U without a stop is never
    # safe there). The set's slabs take every command possibly in force under those bounds and the
    # second pole's filtered command (Theorem 3', design.md 6.1), so the plant stays in the learned box
    # with no disturbance bound; a recovery may still go up to 1 m/s per hold, a LIMO's whole speed
    # range, so a falsification (the bounds broken) never stops the robot for good.
    "real": ("adaptive", dict(sampling="exact", alpha1=30.0, **_PRIOR_BOX, **_PLAN, horizon_caution=1.0,
                              falsify_recovery="relearn", v_disturbance_bound=0.0, v_disturbance_max=1.0,
                              u_min=0.0, front_decel_max=1.5,
                              input_delay_lo=0.0, input_delay_hi=0.1, tau2_max=0.05, odom_latency_max=0.06)),
}


class Preset(NamedTuple):
    """A preset's parameters and mode, in :class:`~safefilter.cruise.filter.CruiseFilter`'s order."""

    params: CruiseParams
    mode: str


class UnsafeModeWarning(UserWarning):
    """A mode configured without the settings its guarantee needs (``adaptive`` without exact rows)."""


def mode_defaults(mode: str) -> dict:
    """The fields a mode changes from their declared defaults: ``adaptive``'s guarantee needs
    ``sampling="exact"`` (docs/design.md section 6), so that is its default."""
    return {"sampling": "exact"} if mode == "adaptive" else {}


def _unsafe(params: CruiseParams, mode: str) -> str:
    if mode == "adaptive" and params.sampling != "exact":
        return (f"mode 'adaptive' with sampling={params.sampling!r} has no guarantee (c > 0 was measured on the "
                "random family): its rows hold for the learned plants only with sampling='exact' (docs/presets.md)")
    return ""


def check_mode(params: CruiseParams, mode: str) -> None:
    """``ValueError`` naming ``sampling`` when ``mode`` lacks a setting its guarantee needs
    (the configuration boundaries: presets, the node, the CLI)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    reason = _unsafe(params, mode)
    if reason:
        raise ValueError(reason)


def warn_unsafe_mode(params: CruiseParams, mode: str, stacklevel: int = 3) -> None:
    """An :class:`UnsafeModeWarning` for what :func:`check_mode` refuses (a filter built directly in
    Python, where comparing the samplings is a research question)."""
    reason = _unsafe(params, mode)
    if reason:
        warnings.warn(reason, UnsafeModeWarning, stacklevel=stacklevel)


def _known(name: str) -> tuple[str, dict]:
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {tuple(PRESETS)}, got {name!r}")
    return PRESETS[name]


def preset_values(name: str) -> dict:
    """The preset's ``mode`` and the fields it sets, flat (as the node's parameters)."""
    mode, settings = _known(name)
    return {"mode": mode, **settings}


def preset(name: str, **overrides) -> Preset:
    """``Preset(params, mode)`` of preset ``name``, with ``overrides`` (``mode`` or any
    :class:`CruiseParams` field) taking precedence; validated, and refused (``ValueError``)
    where the mode's guarantee is lost (:func:`check_mode`)."""
    values = {**preset_values(name), **overrides}
    mode = values.pop("mode")
    unknown = set(values) - set(CruiseParams.field_names())
    if unknown:
        raise ValueError(f"unknown parameter(s): {sorted(unknown)}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    params = CruiseParams(**{**mode_defaults(mode), **values})
    check_mode(params, mode)
    return Preset(params, mode)
