"""Compiled inner loops of Ward 2003 alignment (:mod:`pipeline.align.ward2003`).

Both give the bits of the numpy expressions they replace: :func:`xor_count` is the
integer count of ``(tb_r ^ tb) & eb_r & eb`` over the overlap of a shift, and
:func:`halve` evaluates ``0.25 * (a + b + c + d)`` in float32 in numpy's order
(``((a + b) + c) + d``), without the four strided temporaries.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline._jit import compiled


@compiled
def xor_count(tb_r, eb_r, tb, eb, dy, dx):  # noqa: PLR0917  # pragma: no cover - compiled
    """Pixels where ``ref`` and ``img`` moved by (dy, dx) differ, neither excluded.

    The bitmaps are uint8 views of the bool bitmaps; rows are sliced to the overlap
    first, so the inner loop runs on plain indices from 0 (it vectorises).
    """
    h, w = tb.shape
    y0, y1 = min(max(dy, 0), h), max(h + min(dy, 0), 0)
    x0, x1 = min(max(dx, 0), w), max(w + min(dx, 0), 0)
    if y1 <= y0 or x1 <= x0:
        return 0
    rows = np.zeros(y1 - y0, np.int64)
    m = x1 - x0
    for i in nb.prange(y1 - y0):
        y = y0 + i
        a, b = tb_r[y, x0:x1], eb_r[y, x0:x1]
        c, d = tb[y - dy, x0 - dx : x1 - dx], eb[y - dy, x0 - dx : x1 - dx]
        n = 0
        for k in range(m):
            n += (a[k] ^ c[k]) & b[k] & d[k]
        rows[i] = n
    return rows.sum()


@compiled
def halve(img, out):  # pragma: no cover - compiled
    """``out[y, x] = 0.25 * (img[2y, 2x] + img[2y+1, 2x] + img[2y, 2x+1] + img[2y+1, 2x+1])``."""
    h, w = out.shape
    q = np.float32(0.25)
    for y in nb.prange(h):
        for x in range(w):
            s = img[2 * y, 2 * x] + img[2 * y + 1, 2 * x]
            s += img[2 * y, 2 * x + 1]
            s += img[2 * y + 1, 2 * x + 1]
            out[y, x] = q * s


@compiled
def xor_counts(tb_r, eb_r, tb, eb, shifts):  # pragma: no cover - compiled
    """:func:`xor_count` of every ``shifts[k] = (dy, dx)``, in one call (int64 per shift).

    One call per pyramid level instead of one per candidate: on small levels the
    thread start of a parallel call costs more than the count itself. Parallel over
    the shifts; each count is the serial loop of :func:`xor_count`.
    """
    h, w = tb.shape
    n = shifts.shape[0]
    out = np.zeros(n, np.int64)
    for k in nb.prange(n):
        dy, dx = shifts[k, 0], shifts[k, 1]
        y0, y1 = min(max(dy, 0), h), max(h + min(dy, 0), 0)
        x0, x1 = min(max(dx, 0), w), max(w + min(dx, 0), 0)
        total = 0
        m = x1 - x0
        for y in range(y0, y1):
            a, b = tb_r[y, x0:x1], eb_r[y, x0:x1]
            c, d = tb[y - dy, x0 - dx : x1 - dx], eb[y - dy, x0 - dx : x1 - dx]
            for i in range(m):
                total += (a[i] ^ c[i]) & b[i] & d[i]
        out[k] = total
    return out
