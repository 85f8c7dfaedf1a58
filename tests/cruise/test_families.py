"""One compiled tick per configuration family: compiled on first use, only what the family runs,
announced on stderr before a real compilation and silent on a cache hit (safefilter.cruise.family)."""

import os
import subprocess
import sys

import pytest

from safefilter.cruise import family
from safefilter.cruise import memory as mem_codes

SCRIPT = r"""
import sys
from safefilter import PAPER, CruiseFilter
import safefilter.cruise.tick  # importing the tick compiles nothing
from safefilter.cruise.estimation import set_membership
from safefilter.cruise.prediction import entry
f = CruiseFilter(PAPER.params, mode="paper")
r = f.step(1.0, 0.0, 0.5, 4.0, 0.1, 0.0)
assert r.status == 0, r
# a paper tick never compiles the horizon QP or the estimator
print("horizon", int(entry.linked()), "estimator", len(set_membership.update.signatures))
"""


def _run(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done


def test_a_first_compilation_is_announced_once_and_a_cached_one_is_silent(tmp_path):
    first = _run(tmp_path)
    lines = [line for line in first.stderr.splitlines() if line.startswith("safefilter: compiling")]
    assert len(lines) == 1, first.stderr
    assert "the paper tick once" in lines[0] and str(tmp_path) in lines[0]
    assert first.stdout.split() == ["horizon", "0", "estimator", "0"]
    again = _run(tmp_path)
    assert "safefilter: compiling" not in again.stderr, again.stderr
    assert again.stdout == first.stdout


@pytest.mark.parametrize("mode", sorted(mem_codes.MODES))
def test_the_family_key_ignores_only_what_the_mode_does_not_read(mode):
    code = mem_codes.MODES[mode]
    keys = {family.key(code, sampling, invariant, mem_codes.NOMINAL_OPEN_LOOP)
            for sampling in mem_codes.SAMPLINGS.values() for invariant in mem_codes.INVARIANTS.values()}
    # paper reads neither the sampling nor the invariant; the others read the invariant with exact rows only
    assert len(keys) == (1 if mode == "paper" else 3)
    nominals = {family.key(code, mem_codes.SAMPLING_EXACT, mem_codes.INVARIANT_BRAKING, n)
                for n in mem_codes.NOMINALS.values()}
    assert len(nominals) == len(mem_codes.NOMINALS)


def test_a_long_compilation_is_never_silent(monkeypatch, capsys):
    import time

    monkeypatch.setattr(family._Heartbeat, "PERIOD", 0.05)
    with family._Heartbeat():
        time.sleep(0.3)
    beats = [line for line in capsys.readouterr().err.splitlines() if line.startswith("safefilter: still compiling")]
    assert len(beats) >= 3
    time.sleep(0.2)  # and it stops with the compilation
    assert "still compiling" not in capsys.readouterr().err
