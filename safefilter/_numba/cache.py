"""Where numba keeps the compiled kernels (``cache=True``).

numba caches next to the source (``__pycache__``) and, when that folder is
not writable, in the user's cache folder. On a robot the package is often
installed read-only (a system or apt prefix) and the service user may have
no writable home; numba then refuses to compile a cached function at import
("no locator available"). So before the kernels are imported we check the
package folder, and if it is not writable and the user has not chosen
``NUMBA_CACHE_DIR`` we point numba at the first writable place of:
``$XDG_CACHE_HOME/safefilter/numba``, ``~/.cache/safefilter/numba``, the
system temporary folder (per user).

numba's cache checks only the file a function is defined in, but the cruise
tick inlines kernels of other files (the projection, the PMP law, the
estimator, the horizon QP): an edited ``kernels.py`` would leave the cached
tick stale. :func:`drop_stale_cache` therefore keeps a digest of every
numba-compiled source file of the package next to the cache and empties the
package's cache when it changed (a developer's edit; a pip upgrade rewrites
every file and numba notices by itself).

numba also reads a function's cache index, adds an overload and writes it back
without a lock, and a family's entry points are overloads of one function: two
processes compiling at once (the test workers, a node and limo-sim) could lose
each other's entries or give two overloads one data file, and then load the
wrong one's code. :func:`lock_index_writes` serialises them.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import re
import tempfile
from pathlib import Path

#: The ``safefilter`` package folder.
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
_STAMP = "safefilter-numba-sources.sha256"
_checked = False


def _writable(folder: Path) -> bool:
    """Can we create files in ``folder`` (creating it if needed)?

    Tried for real rather than with ``os.access``: root passes ``os.access``
    on read-only mounts, and the folder may not exist yet.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False


def candidate_dirs() -> list[Path]:
    places = []
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        places.append(Path(xdg) / "safefilter" / "numba")
    home = os.environ.get("HOME") or os.path.expanduser("~")
    if home and home != "~":
        places.append(Path(home) / ".cache" / "safefilter" / "numba")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    places.append(Path(tempfile.gettempdir()) / f"safefilter-numba-{uid}")
    return places


def ensure_writable_cache(package_dir: Path) -> str | None:
    """Make sure numba can write its cache; returns the folder chosen, or
    ``None`` when numba's own default (next to the source) works or the user
    set ``NUMBA_CACHE_DIR``."""
    import numba

    chosen = None
    if not (os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR) and not _writable(package_dir / "__pycache__"):
        for place in candidate_dirs():
            if _writable(place):
                numba.config.CACHE_DIR = chosen = str(place)
                break
    global _checked
    if not _checked:
        _checked = True
        drop_stale_cache(PACKAGE_ROOT, numba.config.CACHE_DIR or None)
    return chosen


#: A source counts as compiled if it imports numba or the package's kernel decorators
#: (safefilter._numba), or if a compiled source imports it (transitively): compiled code also
#: freezes the constants it reads from the modules it imports (e.g. the offsets of
#: safefilter/cruise/prediction/work.py, the status codes of names.py), which name neither.
_COMPILED_MARKERS = (b"from numba", b"import numba", b"from safefilter._numba import", b"from safefilter import _numba")
_IMPORT = re.compile(rb"^[ \t]*(?:from[ \t]+(safefilter[\w.]*)[ \t]+import[ \t]+\(?([\w, \t]+)|import[ \t]+(safefilter[\w.]*))",
                     re.MULTILINE)


def _has_marker(source: bytes) -> bool:
    return any(marker in source for marker in _COMPILED_MARKERS)


def _imported_modules(source: bytes, modules) -> set[str]:
    """The ``safefilter...`` modules of ``modules`` a source imports: ``from m import x`` names the
    module ``m.x`` where it is one (``m``'s own code is then not read), else ``m``."""
    found = set()
    for match in _IMPORT.finditer(source):
        module, names, plain = (group.decode() if group else None for group in match.groups())
        if plain:
            found.add(plain)
            continue
        for name in (part.split()[0] for part in names.split(",") if part.strip()):
            found.add(f"{module}.{name}" if f"{module}.{name}" in modules else module)
    return found


def compiled_sources(package_root: Path) -> list[Path]:
    """The numba-compiled source files under ``package_root`` and the ones they import, sorted."""
    sources, modules = {}, {}
    for path in package_root.rglob("*.py"):
        parts = (package_root.name, *path.relative_to(package_root).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
        sources[path] = path.read_bytes()
    todo = [path for path, source in sources.items() if _has_marker(source)]
    found = set(todo)
    while todo:
        for module in _imported_modules(sources[todo.pop()], modules):
            path = modules.get(module)
            if path is not None and path not in found:
                found.add(path)
                todo.append(path)
    return sorted(found)


def sources_digest(package_root: Path) -> str:
    """SHA-256 over the path and content of every numba-compiled source file under ``package_root``."""
    digest = hashlib.sha256()
    for path in compiled_sources(package_root):
        digest.update(str(path.relative_to(package_root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _files_in_cache_dir(package_root: Path, cache_dir: Path) -> list[Path]:
    """The package's cached kernels in a user's cache folder. numba keeps a source folder's
    kernels in ``<folder name>_<sha1 of its absolute path>`` there (``_CacheLocator.
    get_suitable_cache_subpath``); a path that names the package is taken too."""
    from numba.core.caching import _CacheLocator

    folders = {path.parent for path in package_root.rglob("*.py")}
    subpaths = {_CacheLocator.get_suitable_cache_subpath(str(folder / "x.py")) for folder in folders}
    return [path for path in cache_dir.rglob("*.nb[ic]")
            if path.parent.name in subpaths or package_root.name in str(path.parent.relative_to(cache_dir))]


def drop_stale_cache(package_root: Path, cache_dir: str | None) -> bool:
    """Empty the package's numba cache when a compiled source changed since it was written.

    The cache is ``__pycache__/*.nbi|*.nbc`` under ``package_root`` or, with
    ``cache_dir``, the package's files under it (:func:`_files_in_cache_dir`). Returns
    whether anything was dropped; never raises (a read-only install is left as it is)."""
    try:
        digest = sources_digest(package_root)
        stamp = Path(cache_dir) / _STAMP if cache_dir else package_root / "__pycache__" / _STAMP
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return False  # every import comes here: the cache is not walked unless it is stale
        if cache_dir:
            files = _files_in_cache_dir(package_root, Path(cache_dir))
        else:
            files = list(package_root.rglob("__pycache__/*.nb[ic]"))
        for path in files:
            path.unlink(missing_ok=True)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        # written whole or not at all: another process (a test worker, a node) may read it now
        partial = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
        partial.write_text(digest + "\n")
        os.replace(partial, stamp)
        return bool(files)
    except OSError:
        return False


@contextlib.contextmanager
def _flock(path: str, exclusive: bool):
    import fcntl

    try:
        handle = open(path, "a")
    except OSError:  # a cache folder we may read but not write: numba's own checks apply
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def lock_index_writes() -> bool:
    """Hold an advisory lock (``fcntl.flock`` on ``<index>.lock`` next to numba's index file)
    around each save into numba's cache (exclusive: read the index, add the overload, write the
    index and the data) and each load (shared). Returns False where it cannot (no ``fcntl``, a
    numba without the methods), leaving numba as it is."""
    if importlib.util.find_spec("fcntl") is None:  # POSIX only
        return False
    try:
        from numba.core.caching import IndexDataCacheFile
    except ImportError:
        return False
    if getattr(IndexDataCacheFile, "_safefilter_locked", False):
        return True
    save, load = getattr(IndexDataCacheFile, "save", None), getattr(IndexDataCacheFile, "load", None)
    if save is None or load is None:
        return False

    def locked_save(self, key, data):
        with _flock(self._index_path + ".lock", exclusive=True):
            return save(self, key, data)

    def locked_load(self, key):
        with _flock(self._index_path + ".lock", exclusive=False):
            return load(self, key)

    IndexDataCacheFile.save, IndexDataCacheFile.load = locked_save, locked_load
    IndexDataCacheFile._safefilter_locked = True
    return True


def holds(cache, signature, codegen) -> bool:
    """Whether numba's function cache ``cache`` (a dispatcher's or a ``cfunc``'s ``_cache``)
    holds an overload for ``signature`` (any overload: None), compiled by ``codegen``. False
    where it cannot tell (no cache, an unreadable index, a numba without these internals)."""
    try:
        index = cache._cache_file._load_index()
        if signature is None:
            return bool(index)
        return cache._index_key(signature, codegen) in index
    except (AttributeError, OSError, EOFError, ValueError):
        return False
