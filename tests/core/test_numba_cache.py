"""The numba cache is emptied when a compiled source changed (numba itself checks only each
function's own file, and the cruise tick inlines kernels of other files)."""

import os
import subprocess
import sys
from pathlib import Path

from safefilter._numba import cache as _numba_cache


def _package(tmp_path: Path) -> Path:
    root = tmp_path / "safefilter"
    (root / "core" / "__pycache__").mkdir(parents=True)
    (root / "core" / "kernels.py").write_text("from numba import njit\n")
    (root / "core" / "cruise_kernel.py").write_text("from numba import njit\n")
    (root / "params.py").write_text("x = 1\n")  # not compiled: not part of the digest
    return root


def _cached(root: Path):
    files = [root / "core" / "__pycache__" / "cruise_kernel.tick-1.py311.nbi",
             root / "core" / "__pycache__" / "cruise_kernel.tick-1.py311.1.nbc"]
    for f in files:
        f.write_bytes(b"compiled")
    return files


def test_a_changed_compiled_source_empties_the_cache_and_an_unchanged_one_keeps_it(tmp_path):
    root = _package(tmp_path)
    files = _cached(root)
    assert _numba_cache.drop_stale_cache(root, None)  # no stamp yet: provenance unknown, dropped
    assert not any(f.exists() for f in files)
    files = _cached(root)
    assert not _numba_cache.drop_stale_cache(root, None)  # nothing changed: kept
    assert all(f.exists() for f in files)
    (root / "params.py").write_text("x = 2\n")  # a file numba does not compile
    assert not _numba_cache.drop_stale_cache(root, None) and all(f.exists() for f in files)
    (root / "core" / "kernels.py").write_text("from numba import njit\n# edited\n")  # inlined elsewhere
    assert _numba_cache.drop_stale_cache(root, None)
    assert not any(f.exists() for f in files)


def test_a_separate_cache_folder_is_checked_the_same_way(tmp_path):
    root = _package(tmp_path)
    cache = tmp_path / "cache"
    mine = cache / "x" / "safefilter" / "core" / "cruise_kernel.tick-1.py311.nbi"
    other = cache / "x" / "otherpkg" / "mod.f-1.py311.nbi"
    for f in (mine, other):
        f.parent.mkdir(parents=True)
        f.write_bytes(b"compiled")
    _numba_cache.drop_stale_cache(root, str(cache))
    assert not mine.exists() and other.exists()  # only this package's entries go
    mine.write_bytes(b"compiled")
    assert not _numba_cache.drop_stale_cache(root, str(cache)) and mine.exists()



def test_kernels_cached_by_numba_in_a_cache_folder_are_dropped_when_a_source_they_import_changed(tmp_path):
    """numba names a source folder's cache ``<folder>_<sha1 of its path>`` under NUMBA_CACHE_DIR,
    which does not name the package: a real kernel compiled there, then its constant's module
    edited, must not be loaded from the cache again (it once was, with a work array's old size)."""
    root = tmp_path / "safefilter"
    (root / "cruise").mkdir(parents=True)
    (root / "cruise" / "sizes.py").write_text("SIZE = 3\n")
    (root / "cruise" / "tick.py").write_text(
        "from numba import njit\nfrom safefilter.cruise.sizes import SIZE\n\n"
        "@njit(cache=True)\ndef size():\n    return SIZE\n")
    cache = tmp_path / "cache"
    run = [sys.executable, "-c", "from safefilter.cruise.tick import size; print(size())"]
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(tmp_path))
    _numba_cache.drop_stale_cache(root, str(cache))  # the stamp of these sources
    assert subprocess.run(run, env=env, cwd=tmp_path, capture_output=True, text=True, check=True).stdout.strip() == "3"
    assert list(cache.rglob("*.nbi"))
    assert not _numba_cache.drop_stale_cache(root, str(cache)) and list(cache.rglob("*.nbi"))  # unchanged: kept
    (root / "cruise" / "sizes.py").write_text("from numba import njit\nSIZE = 4\n")
    assert _numba_cache.drop_stale_cache(root, str(cache))
    assert not list(cache.rglob("*.nb[ic]"))
    assert subprocess.run(run, env=env, cwd=tmp_path, capture_output=True, text=True, check=True).stdout.strip() == "4"


def test_a_module_compiled_through_the_package_decorators_counts(tmp_path):
    """A module whose kernels use safefilter._numba and never name numba itself is compiled
    too: editing it must empty the cache (the estimator's edits were once missed this way)."""
    root = _package(tmp_path)
    (root / "estimation").mkdir()
    module = root / "estimation" / "set_membership.py"
    module.write_text("from safefilter._numba import kernel\n")
    _numba_cache.drop_stale_cache(root, None)
    files = _cached(root)
    module.write_text("from safefilter._numba import kernel\n# edited\n")
    assert _numba_cache.drop_stale_cache(root, None)
    assert not any(f.exists() for f in files)


def test_the_package_modules_with_kernels_are_in_the_digest():
    import safefilter
    from safefilter.core import kernels
    from safefilter.cruise import tick
    from safefilter.cruise.estimation import set_membership
    from safefilter.cruise.prediction import horizon, work

    root = Path(safefilter.__file__).parent
    compiled = [p.resolve() for p in _numba_cache.compiled_sources(root)]
    # work.py names no numba: its offsets are constants frozen into the horizon kernels
    for module in (set_membership, horizon, work, kernels, tick):
        assert Path(module.__file__).resolve() in compiled, module.__name__
    assert (root / "names.py").resolve() in compiled  # the status codes the kernels return
    # what no kernel imports is not in it: editing the filter's Python face, the CLI, the ROS side or
    # the tools keeps the compiled cache
    for name in ("cli.py", "cruise/filter.py", "cruise/true_plant.py", "tools/study.py", "ros/node.py"):
        assert (root / name).resolve() not in compiled, name


def test_a_module_a_kernel_imports_is_in_the_digest_and_one_it_does_not_is_not(tmp_path):
    # compiled code freezes the constants it reads from the modules it imports
    root = _package(tmp_path)
    (root / "offsets.py").write_text("A = 1\n")
    (root / "sizes.py").write_text("B = 1\n")
    (root / "core" / "kernels.py").write_text("from numba import njit\nfrom safefilter.offsets import A\n")
    (root / "offsets.py").touch()
    (root / "core" / "__init__.py").write_text("")
    compiled = _numba_cache.compiled_sources(root)
    assert root / "offsets.py" in compiled and root / "sizes.py" not in compiled
    _numba_cache.drop_stale_cache(root, None)
    files = _cached(root)
    (root / "sizes.py").write_text("B = 2\n")
    assert not _numba_cache.drop_stale_cache(root, None) and all(f.exists() for f in files)
    (root / "offsets.py").write_text("A = 2\n")
    assert _numba_cache.drop_stale_cache(root, None) and not any(f.exists() for f in files)


_TWIN = "from numba import njit\n\n\n@njit(cache=True)\ndef twin(x):\n    return x + 1\n"
_SAVER = r"""
import sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import safefilter._numba  # noqa: F401 (the package's kernels import it first: it installs the lock)
from numba.core import caching
if sys.argv[2] == "slow":
    original = caching.IndexDataCacheFile._save_index
    def slow(self, overloads):
        Path(sys.argv[1], "reading").touch()  # the index is read; it is written back in 2 s
        time.sleep(2.0)
        return original(self, overloads)
    caching.IndexDataCacheFile._save_index = slow
import twin_module
twin_module.twin(1 if sys.argv[2] == "slow" else 1.5)
"""
_LOADER = r"""
import sys
sys.path.insert(0, sys.argv[1])
import safefilter._numba  # noqa: F401
import twin_module
twin_module.twin(1), twin_module.twin(1.5)
print(twin_module.twin.stats.cache_hits.total(), twin_module.twin.stats.cache_misses.total())
"""


def test_two_processes_saving_overloads_of_one_function_keep_both(tmp_path):
    """numba reads a function's index, adds an overload and writes the index back: a process that
    saves while another is between the two steps must wait for it (safefilter._numba.cache
    lock_index_writes), or one of the two overloads is lost from the index."""
    import os
    import subprocess
    import sys
    import time

    (tmp_path / "twin_module.py").write_text(_TWIN)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    run = [sys.executable, "-c"]
    slow = subprocess.Popen([*run, _SAVER, str(tmp_path), "slow"], env=env)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "reading").exists():
            assert slow.poll() is None and time.monotonic() < deadline, "the slow saver never reached its save"
            time.sleep(0.05)
        fast = subprocess.run([*run, _SAVER, str(tmp_path), "fast"], env=env, timeout=120)
        assert fast.returncode == 0
        assert slow.wait(timeout=120) == 0
    finally:
        slow.kill()
        slow.wait()
    done = subprocess.run([*run, _LOADER, str(tmp_path)], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    hits, misses = (int(x) for x in done.stdout.split())
    assert (hits, misses) == (2, 0)  # both overloads are in the cache
