"""numba compilation shared by the pipeline's kernels: parallel, cached on disk when it can.

Compiled code is cached (``cache=True``) next to the kernel's module or, when that is
not writable, in numba's user cache directory; with neither usable a kernel compiles
in each process (:data:`CACHED` becomes False). No warning is raised in any case.
"""

from __future__ import annotations

import numba as nb

JIT = {"parallel": True, "nogil": True, "error_model": "numpy"}

#: False once a kernel found no usable cache location (it then compiles per process).
CACHED = True


def compiled(fn):
    """``numba.njit(parallel, cache=True)``, or uncached where no cache dir is usable.

    Numba looks for a writable ``__pycache__`` beside the module, then a user-wide cache
    directory; when neither works it raises at decoration time. A read-only install
    must still import and run (without a warning), so that case compiles uncached.
    """
    global CACHED
    try:
        return nb.njit(cache=True, **JIT)(fn)
    except RuntimeError:
        CACHED = False
        return nb.njit(cache=False, **JIT)(fn)
