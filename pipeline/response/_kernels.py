"""Compiled histogram of a bracket's frames (:func:`pipeline.response.samples.histogram_frames`).

One pass over each frame's samples, rows split among the cores, each with its own
counts; the counts are the integers ``np.bincount`` gives channel by channel.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from pipeline._jit import compiled


@compiled
def channel_histograms(frame, mask, out):  # pragma: no cover - compiled
    """``out[c, z]`` = number of pixels of channel c with code z (where ``mask``).

    ``frame`` (H, W, C) integer codes below ``out.shape[1]``; ``mask`` (H, W) uint8,
    or (0, 0) for every pixel. ``out`` (C, K) int64 is overwritten.
    """
    H, W, C = frame.shape
    K = out.shape[1]
    blocks = min(H, 32)
    part = np.zeros((blocks, C, K), np.int64)
    masked = mask.shape[0] == H
    for b in nb.prange(blocks):
        for y in range(b * H // blocks, (b + 1) * H // blocks):
            row = frame[y]
            for x in range(W):
                if masked and mask[y, x] == 0:
                    continue
                for c in range(C):
                    part[b, c, row[x, c]] += 1
    for c in range(C):
        for k in range(K):
            s = 0
            for b in range(blocks):
                s += part[b, c, k]
            out[c, k] = s
