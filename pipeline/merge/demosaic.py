"""Demosaic a linear Bayer mosaic once, after the merge.

H. S. Malvar, L.-W. He and R. Cutler, "High-quality linear interpolation for
demosaicing of Bayer-patterned color images", ICASSP 2004, Fig. 2: bilinear
interpolation corrected by the Laplacian of the channel present at the pixel
(gains alpha = 1/2, beta = 5/8, gamma = 3/4), as four fixed 5x5 filters. The filters
below document the method; the fused kernel
(:func:`pipeline.merge._kernels.demosaic_padded`) evaluates only the two a site lacks.
"""

from __future__ import annotations

import numpy as np

# Fig. 2 of the paper, in units of 1/8.
_G_AT_RB = np.array(
    [[0, 0, -1, 0, 0], [0, 0, 2, 0, 0], [-1, 2, 4, 2, -1], [0, 0, 2, 0, 0], [0, 0, -1, 0, 0]],
    np.float32,
) / 8  # fmt: skip
_RB_AT_G_ROW = np.array(
    [[0, 0, 0.5, 0, 0], [0, -1, 0, -1, 0], [-1, 4, 5, 4, -1], [0, -1, 0, -1, 0], [0, 0, 0.5, 0, 0]],
    np.float32,
) / 8  # fmt: skip
_RB_AT_G_COL = _RB_AT_G_ROW.T.copy()
_RB_AT_BR = np.array(
    [[0, 0, -1.5, 0, 0], [0, 2, 0, 2, 0], [-1.5, 0, 6, 0, -1.5], [0, 2, 0, 2, 0],
     [0, 0, -1.5, 0, 0]],
    np.float32,
) / 8  # fmt: skip


def demosaic(mosaic: np.ndarray, cfa: np.ndarray) -> np.ndarray:
    """Malvar-He-Cutler demosaic of a float mosaic.

    Parameters
    ----------
    mosaic : ndarray
        Float32 linear mosaic, shape (H, W), H and W even.
    cfa : ndarray, int, shape (2, 2)
        Colour (0 R, 1 G, 2 B) of each site; one R, two G, one B.

    Returns
    -------
    ndarray, float32, shape (H, W, 3)
    """
    from pipeline.merge import _kernels

    m = np.asarray(mosaic, dtype=np.float32)
    H, W = m.shape
    padded = np.pad(m, 2, mode="reflect")  # numpy "reflect" is OpenCV's REFLECT_101
    colour = np.asarray(cfa).reshape(4).astype(np.int64)
    out = np.empty((H, W, 3), np.float32)
    _kernels.demosaic_padded(padded, colour, out, np.float32(-np.inf))
    return out


__all__ = ["demosaic"]
