"""numba, set up once for the package's compiled per-tick numerics.

``jit(*signatures)`` is ``numba.njit(cache=True)`` with two differences:

- The compiled code is cached under the user's cache folder,
  ``compiled_cache_dir()`` (``numba`` in ``models.user_cache``'s folder:
  ``$SINGULARITY_OSC_CACHE_DIR``, else ``$XDG_CACHE_HOME/singularity_osc``,
  else ``~/.cache/singularity_osc``), not next to the sources: an install
  into a read-only site-packages still caches, and every process (the test
  suite's, the campaign's workers) loads what the first one compiled instead
  of compiling again. A ``NUMBA_CACHE_DIR`` set by the user wins. Only the
  package's own functions use this folder (it is set while they are
  declared, not for numba as a whole). If no folder is writable, the
  functions are compiled in each process, uncached.
- The signatures given are compiled (or loaded from the cache) when the
  function is declared, i.e. when its module is imported, so that the first
  control tick does not pay for a compilation; other argument types still
  compile on first use.

The uncompiled function stays available as ``.py_func`` (the tests compare
the two). ``NUMBA_DISABLE_JIT=1`` runs the plain Python everywhere.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numba
from numba import types
from numba.core import config as _numba_config

from singularity_osc.models.user_cache import user_cache_dir

# Argument types of the signatures: float64 vectors and matrices, C-ordered.
VECTOR = types.float64[::1]
MATRIX = types.float64[:, ::1]

__all__ = ["MATRIX", "VECTOR", "cache_folder", "compiled_cache_dir", "jit", "types"]


def compiled_cache_dir() -> Path:
    """Where the package's compiled functions are cached (module docstring)."""
    return user_cache_dir() / "numba"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def _cache_folder() -> str | None:
    """The folder to cache in, or None (nothing writable: no cache)."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return user if _writable(Path(user)) else None
    path = compiled_cache_dir()
    return str(path) if _writable(path) else None


_CACHE_FOLDER = _cache_folder()


@contextlib.contextmanager
def _package_cache() -> Iterator[None]:
    # numba picks a function's cache folder when the function is declared,
    # from its global config: set it for our declarations only.
    saved = _numba_config.CACHE_DIR
    _numba_config.CACHE_DIR = _CACHE_FOLDER or ""
    try:
        yield
    finally:
        _numba_config.CACHE_DIR = saved


def cache_folder() -> str | None:
    """The folder the compiled functions are cached in (None: uncached)."""
    return _CACHE_FOLDER


def jit(*signatures, **options):
    """``numba.njit(cache=True, **options)``, with ``signatures`` compiled at
    once (module docstring)."""

    def decorate(fn):
        with _package_cache():
            dispatcher = numba.njit(cache=_CACHE_FOLDER is not None, **options)(fn)
            if hasattr(dispatcher, "compile"):  # not under NUMBA_DISABLE_JIT
                for signature in signatures:
                    dispatcher.compile(signature)
        return dispatcher

    return decorate


def uncompiled(fn):
    """The Python function behind a ``jit`` function (itself if not compiled)."""
    return getattr(fn, "py_func", fn)
