"""Compile the cruise families the tests use before the test workers start, each once.

The README's test command runs two pytest workers. On an empty numba cache each worker compiled
every family its tests needed, and both needed many of the same ones, so a family was often
compiled twice at once. tests/conftest.py runs this script before the workers start, on as many
processes as workers: each family entry point below is compiled once, each process taking the
next family in :func:`order` when it gets free, and the workers load them from the cache. A family
missing from the list is compiled by the first test that needs it, as before (slower, not wrong).

``python tests/compile_ahead.py N``: compile them on ``N`` processes.
"""

from __future__ import annotations

import sys

#: ``{family name: entry points}`` the tests compile (the names of ``Family.name``; recorded from a
#: run of the suite). Entry points: ``tick``, ``command tick`` (``filter_command``), ``rows`` (the
#: OSQP backend's stages), ``tick loop`` (``run_ticks``).
FAMILIES = {
    "adaptive": ("tick", "command tick", "tick loop"),
    "adaptive/exact": ("tick", "command tick", "rows"),
    "adaptive/exact/braking": ("tick",),
    "adaptive/exact/braking/predictive": ("tick", "command tick", "rows"),
    "adaptive/exact/predictive": ("tick", "command tick"),
    "adaptive/exact/predictive/real": ("tick", "command tick"),
    "adaptive/exact/receding": ("tick",),
    "adaptive/exact/receding/real": ("tick", "command tick"),
    "adaptive/predictive": ("tick",),
    "hocbf": ("tick", "command tick", "rows", "tick loop"),
    "hocbf/exact": ("tick",),
    "hocbf/exact/braking": ("tick",),
    "hocbf/exact/braking/predictive": ("tick", "command tick", "rows"),
    "hocbf/exact/braking/receding": ("tick",),
    "hocbf/exact/predictive": ("tick", "command tick"),
    "hocbf/exact/receding": ("tick", "command tick"),
    "hocbf/predictive": ("tick",),
    "hocbf/receding": ("tick", "command tick"),
    "paper": ("tick", "tick loop"),
    "paper/predictive": ("tick",),
    "paper/receding": ("tick",),
    "robust": ("tick", "command tick", "rows", "tick loop"),
    "robust/exact": ("tick", "command tick"),
    "robust/exact/braking": ("tick",),
    "robust/exact/braking/predictive": ("tick", "command tick", "rows"),
    "robust/exact/predictive": ("tick", "command tick"),
    "robust/exact/receding": ("tick", "command tick"),
    "robust/exact/receding/real": ("tick", "command tick", "rows"),
    "robust/predictive": ("tick",),
    "robust/receding": ("tick",),
}


def codes(name: str) -> tuple:
    """The family codes ``(mode, sampling, invariant, nominal, real_rows)`` of a family name."""
    from safefilter.cruise.memory import INVARIANTS, MODES, NOMINALS, SAMPLINGS

    mode, *parts = name.split("/")
    nominal = next((part for part in parts if part in NOMINALS), "open_loop")
    return (MODES[mode], SAMPLINGS["exact" if "exact" in parts else "continuous"],
            INVARIANTS["braking" if "braking" in parts else "lag"], NOMINALS[nominal], "real" in parts)


def order() -> list[str]:
    """The families in the order the workers take them, each as soon as one is free.

    First the predictive family with the most entry points: it compiles the horizon QP that every
    predictive family links, and once it is in the cache the others load it. Then the other
    families, the costliest first, while that one compiles; the other predictive ones last."""
    predictive = [name for name in FAMILIES if "predictive" in name]
    leader = max(predictive, key=lambda name: len(FAMILIES[name]))
    by_cost = lambda names: sorted(names, key=lambda name: -len(FAMILIES[name]))  # noqa: E731 (stable: ties keep FAMILIES' order)
    rest = [name for name in FAMILIES if name not in predictive]
    return [leader, *by_cost(rest), *by_cost(name for name in predictive if name != leader)]


def compile_family(name: str) -> None:
    """Compile (or load from the cache) the entry points of family ``name`` listed in ``FAMILIES``."""
    import numpy as np

    from safefilter.cruise import family

    f = family.get(*codes(name))
    assert f.name == name, (f.name, name)
    for entry in FAMILIES[name]:
        if entry == "tick":
            f.ready()
        elif entry == "command tick":
            f.ready_command()
        elif entry == "rows":
            f.ready_prepare()
        elif entry == "tick loop":
            # no ticks: only the types matter for the compilation (six inputs and out_u: float64[::1])
            empty = np.zeros(0)
            f.run_ticks(np.zeros(1), np.zeros((3, 1)), *([empty] * 7), np.zeros(0, dtype=np.int64))
        else:
            raise ValueError(f"unknown entry point {entry!r} of {name}")


def _compile(name: str) -> str:
    try:
        compile_family(name)
    except Exception as error:  # noqa: BLE001 - reported, and the first test that needs it compiles it
        return f"{name}: {type(error).__name__}: {error}"
    return ""


def main(argv: list[str]) -> int:
    """``python tests/compile_ahead.py N``: :func:`order`'s families on ``N`` worker processes."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(int(argv[0])) as pool:
        failed = [error for error in pool.imap_unordered(_compile, order(), chunksize=1) if error]
    if failed:
        print(f"{len(failed)} failed: {failed}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
