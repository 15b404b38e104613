"""Where numba keeps sargeo's compiled kernels: one user-wide cache per sargeo source, shared by
every installation of it.

numba's default cache sits next to the module (``__pycache__``), so each new environment
(a fresh venv, a CI run, a reinstall) compiles every kernel again (about 12 s for an ortho).
Here the cache lives in ``$SARGEO_CACHE_DIR`` (default ``~/.cache/sargeo``), in a folder
named by numba's version, Python's and a digest of all of sargeo's source files: numba keys
each cached function by its own file's content, but not by the other modules whose kernels
it compiles in, so any change to any sargeo file starts a new folder. ``NUMBA_CACHE_DIR``, if
set, still wins; ``SARGEO_CACHE_DIR=off`` keeps numba's default. Imported by every module
that defines kernels, before it defines them.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _source_digest() -> str:
    h = hashlib.sha256()
    for p in sorted(PACKAGE_DIR.rglob("*.py")):
        h.update(str(p.relative_to(PACKAGE_DIR)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_root():
    """The cache folder of this sargeo source, or None when switched off."""
    base = os.environ.get("SARGEO_CACHE_DIR")
    if base is not None and base.strip().lower() in ("", "off", "0", "none"):
        return None
    if not base:
        base = os.path.join(os.environ.get("XDG_CACHE_HOME") or
                            os.path.join(os.path.expanduser("~"), ".cache"), "sargeo")
    import numba
    tag = f"numba{numba.__version__}-py{sys.version_info[0]}{sys.version_info[1]}"
    return Path(base) / f"{tag}-{_source_digest()}"


def _install():
    try:
        from numba.core import caching
        base_classes = (caching._SourceFileBackedLocatorMixin, caching._CacheLocator)
        classes = caching.CacheImpl._locator_classes
    except (ImportError, AttributeError):    # another numba: its default cache
        return
    if any(getattr(c, "_sargeo", False) for c in classes):
        return
    root = cache_root()
    if root is None:
        return

    class SargeoCacheLocator(*base_classes):
        _sargeo = True

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            rel = Path(py_file).resolve().relative_to(PACKAGE_DIR)
            self._cache_path = str(root / "_".join(rel.with_suffix("").parts))

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().relative_to(PACKAGE_DIR)
            except (ValueError, OSError):
                return None
            return super().from_function(py_func, py_file)

    # after NUMBA_CACHE_DIR (the user's explicit choice), before the in-tree cache
    classes.insert(1, SargeoCacheLocator)


_install()
