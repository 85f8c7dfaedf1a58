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
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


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

    if os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR:
        return None
    if _writable(package_dir / "__pycache__"):
        return None
    for place in candidate_dirs():
        if _writable(place):
            numba.config.CACHE_DIR = str(place)
            return str(place)
    return None
