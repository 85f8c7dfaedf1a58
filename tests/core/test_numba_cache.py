"""The numba cache is emptied when a compiled source changed (numba itself checks only each
function's own file, and the cruise tick inlines kernels of other files)."""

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
