"""numba compilation shared by the pipeline's kernels: parallel, compiled once per install.

Compiled machine code is cached in the user's cache directory
(``platformdirs.user_cache_dir("hdrig")/numba``, or ``$HDRIG_CACHE_DIR/numba``; numba's
own ``NUMBA_CACHE_DIR`` wins when set), so a kernel compiles once per install and source
version, whether the package lives in a writable checkout or a read-only site-packages.
Where that directory is not writable the cache falls back to numba's usual places
(``__pycache__`` beside the module, then numba's user-wide directory); with none usable
a kernel compiles in each process (:data:`CACHED` becomes False).

The first compile in a process prints one line to stderr (compiling takes about a
minute on two cores and would otherwise look like a hang); loading from the cache
prints nothing. The notice uses numba's event API (``numba.core.event``, the
``numba:compile`` event fires only on a cache miss).
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

import numba as nb
from numba.core import caching, event

JIT = {"parallel": True, "nogil": True, "error_model": "numpy"}

#: False once a kernel found no usable cache location (it then compiles per process).
CACHED = True

#: printed once per process, when the first hdrig kernel misses the cache
NOTICE = "hdrig: compiling numerical kernels for this machine (once per install, about a minute)..."


def cache_dir() -> Path:
    """Where hdrig keeps compiled kernels: ``$HDRIG_CACHE_DIR/numba`` or the user cache dir."""
    root = os.environ.get("HDRIG_CACHE_DIR")
    if not root:
        import platformdirs

        root = platformdirs.user_cache_dir("hdrig", appauthor=False)
    return Path(root) / "numba"


class _UserCacheLocator(caching.UserWideCacheLocator):
    """numba's user-wide locator, pointed at :func:`cache_dir` instead of numba's own."""

    def __init__(self, py_func, py_file) -> None:
        super().__init__(py_func, py_file)
        self._cache_path = str(cache_dir() / self.get_suitable_cache_subpath(py_file))


class _CacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [  # noqa: RUF012 - numba's class attribute
        caching.UserProvidedCacheLocator,  # NUMBA_CACHE_DIR, when the user set it
        _UserCacheLocator,
        caching.InTreeCacheLocator,
        caching.UserWideCacheLocator,
    ]


class _FunctionCache(caching.FunctionCache):
    _impl_class = _CacheImpl


class _CompileNotice(event.Listener):
    """Print :data:`NOTICE` once, when an hdrig kernel starts compiling."""

    def __init__(self) -> None:
        self.shown = False
        self._lock = threading.Lock()

    def on_start(self, ev: event.Event) -> None:
        disp = (ev.data or {}).get("dispatcher")
        module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
        if not module.startswith("pipeline."):
            return
        with self._lock:
            if self.shown:
                return
            self.shown = True
        if os.environ.get("HDRIG_QUIET_COMPILE") != "1":
            print(NOTICE, file=sys.stderr, flush=True)

    def on_end(self, ev: event.Event) -> None:
        pass


_NOTICE = _CompileNotice()
event.register("numba:compile", _NOTICE)


def compiled(fn):
    """``numba.njit(parallel, nogil)`` with its cache in :func:`cache_dir`.

    A read-only install must still import and run (without a warning): where no cache
    location is writable the kernel compiles uncached, in each process.
    """
    global CACHED
    disp = nb.njit(cache=False, **JIT)(fn)
    try:
        disp._cache = _FunctionCache(fn)  # what Dispatcher.enable_caching() does
    except RuntimeError:  # no locator could write anywhere
        CACHED = False
    return disp
