"""Declared parameters: a dataclass field declared once, with its unit, check and description.

Every configuration object of the package (the cruise problem's
:class:`~safefilter.cruise.params.CruiseParams`, the node's configuration,
the study's) declares its fields with :func:`parameter`; :func:`validate_fields`
applies the checks (a bad value raises ``ValueError`` naming the field), and
the node's parameter descriptors and the docs' parameter tables read the same
metadata (:func:`parameter_specs`, :func:`markdown_table`).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, field, fields

__all__ = ["CHECKS", "parameter", "require_finite", "validate_fields", "parameter_specs", "markdown_table"]

#: The checks a declared parameter can ask for (``parameter(check=...)``).
CHECKS = ("finite", "positive", "nonnegative", "optional_positive", "choice", "string", "topic", "bool", "count",
          "count0")


def parameter(default, *, unit: str = "", description: str, check: str, choices: tuple = (),
              startup_only: bool = False):
    """A dataclass field declared once with everything the project derives from it.

    ``unit``: SI unit ("" for none); ``description``: one line for users;
    ``check``: one of :data:`CHECKS` (``optional_positive``: ``None`` or
    > 0; ``count``: an integer >= 1; ``count0``: an integer >= 0; ``choice``: one of ``choices``; ``topic``: a non-empty string);
    ``startup_only``: the node cannot change it at run time (a read-only ROS
    parameter). :func:`validate_fields` applies the checks; the node's
    parameter descriptors, the README's parameter table and the YAML tests
    read the same metadata (:func:`parameter_specs`).
    """
    if check not in CHECKS:
        raise ValueError(f"check must be one of {CHECKS}, got {check!r}")
    if check == "choice" and default not in choices:
        raise ValueError(f"default {default!r} is not one of {choices}")
    metadata = {"unit": unit, "description": description, "check": check, "choices": tuple(choices),
                "startup_only": startup_only}
    return field(default=default, metadata=metadata)


def require_finite(name: str, value) -> float:
    """``value`` as a finite float, else ``ValueError`` naming ``name``.

    Booleans are refused: ``True`` is a number to Python, never a gain or a
    time to a user (a ROS parameter typo such as ``dt:=true``)."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _checked(name: str, check: str, choices: tuple, value):
    """``value`` after ``check`` (converted to float where numeric), else ``ValueError`` naming ``name``."""
    if check == "choice":
        if value not in choices:
            raise ValueError(f"{name} must be one of {choices}, got {value!r}")
        return value
    if check in ("string", "topic"):
        if not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {value!r}")
        if check == "topic" and not value:
            raise ValueError(f"{name} must be a non-empty topic name")
        return value
    if check == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if check in ("count", "count0"):
        integral = isinstance(value, int) or isinstance(value, float) and value.is_integer()
        if isinstance(value, bool) or not integral:
            raise ValueError(f"{name} must be an integer, got {value!r}")
        least = 1 if check == "count" else 0
        if value < least:
            raise ValueError(f"{name} must be >= {least}, got {value!r}")
        return int(value)
    if check == "optional_positive" and value is None:
        return None
    value = require_finite(name, value)
    if check in ("positive", "optional_positive") and value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if check == "nonnegative" and value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


def validate_fields(obj) -> None:
    """Check (and normalise, e.g. ints to floats) every :func:`parameter` field of the frozen dataclass ``obj``."""
    for f in fields(obj):
        if "check" in f.metadata:
            value = _checked(f.name, f.metadata["check"], f.metadata["choices"], getattr(obj, f.name))
            object.__setattr__(obj, f.name, value)


def parameter_specs(cls) -> dict:
    """``{name: {"default", "unit", "description", "check", "choices", "startup_only"}}`` of
    the :func:`parameter` fields of dataclass ``cls``, in declaration order."""
    out = {}
    for f in fields(cls):
        if "check" in f.metadata:
            default = f.default if f.default is not MISSING else f.default_factory()
            out[f.name] = {"default": default, **f.metadata}
    return out


def markdown_table(specs: dict) -> str:
    """A markdown table (name, default, unit, allowed values, description) of ``specs``
    (:func:`parameter_specs`); start-up-only parameters are marked."""
    lines = ["| parameter | default | unit | allowed | description |", "|---|---|---|---|---|"]
    allowed = {"positive": "> 0", "nonnegative": ">= 0", "finite": "finite", "optional_positive": "> 0, or -1",
               "string": "string", "topic": "topic name", "bool": "true / false",
               "count": "integer >= 1", "count0": "integer >= 0"}
    for name, spec in specs.items():
        default = spec["default"]
        default = f'"{default}"' if isinstance(default, str) else str(default).lower() if isinstance(default, bool) else default
        what = " / ".join(c or '""' for c in spec["choices"]) if spec["choices"] else allowed[spec["check"]]
        note = " (start-up only)" if spec["startup_only"] else ""
        lines.append(f"| `{name}` | `{default}` | {spec['unit']} | {what} | {spec['description']}{note} |")
    return "\n".join(lines) + "\n"
