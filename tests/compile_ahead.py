"""Compile the cruise families the tests use before the test workers start, each once.

The README's test command runs two pytest workers. On an empty numba cache each worker compiled
every family its tests needed, and both needed many of the same ones, so a family was often
compiled twice at once. tests/conftest.py runs this script in one process per worker before the
workers start: each family entry point below is compiled once, the shares in parallel, and the
workers load them from the cache. A family missing from the list is compiled by the first test
that needs it, as before (slower, not wrong).

``python tests/compile_ahead.py K N``: compile share ``K`` of ``N``.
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


def shares(n: int) -> list[list[str]]:
    """The families split into ``n`` shares of about equal compilation time, the predictive ones in
    the first share (their horizon QP is compiled once there)."""
    # the notice's estimates: an entry point, and the horizon QP every predictive family links
    # (compiled once per process, so the predictive families go together)
    from safefilter.cruise.family import SECONDS_ENTRY, SECONDS_HORIZON

    out = [[] for _ in range(n)]
    load = [0.0] * n
    predictive = [name for name in FAMILIES if "predictive" in name]
    out[0] = list(predictive)
    load[0] = SECONDS_HORIZON + SECONDS_ENTRY * sum(len(FAMILIES[name]) for name in predictive)
    for name in sorted((name for name in FAMILIES if name not in predictive), key=lambda x: -len(FAMILIES[x])):
        k = min(range(n), key=load.__getitem__)
        out[k].append(name)
        load[k] += SECONDS_ENTRY * len(FAMILIES[name])
    return out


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


def main(argv: list[str]) -> int:
    k, n = int(argv[0]), int(argv[1])
    for name in shares(n)[k]:
        compile_family(name)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
