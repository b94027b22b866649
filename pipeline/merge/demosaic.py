"""Demosaic a linear Bayer mosaic once, after the merge.

H. S. Malvar, L.-W. He and R. Cutler, "High-quality linear interpolation for
demosaicing of Bayer-patterned color images", ICASSP 2004, Fig. 2: bilinear
interpolation corrected by the Laplacian of the channel present at the pixel
(gains alpha = 1/2, beta = 5/8, gamma = 3/4), as four fixed 5x5 filters.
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
    import cv2

    m = np.ascontiguousarray(mosaic, dtype=np.float32)
    H, W = m.shape
    conv = {
        name: cv2.filter2D(m, -1, k, borderType=cv2.BORDER_REFLECT_101)
        for name, k in (("g", _G_AT_RB), ("row", _RB_AT_G_ROW), ("col", _RB_AT_G_COL),
                        ("diag", _RB_AT_BR))
    }  # fmt: skip
    out = np.empty((H, W, 3), np.float32)
    cfa = np.asarray(cfa)
    for sy in (0, 1):
        for sx in (0, 1):
            here = int(cfa[sy, sx])
            ys, xs = slice(sy, None, 2), slice(sx, None, 2)
            out[ys, xs, here] = m[ys, xs]
            if here == 1:
                # Green site: which colour shares this row?
                row_colour = int(cfa[sy, 1 - sx])
                col_colour = 2 - row_colour
                out[ys, xs, row_colour] = conv["row"][ys, xs]
                out[ys, xs, col_colour] = conv["col"][ys, xs]
            else:
                out[ys, xs, 1] = conv["g"][ys, xs]
                out[ys, xs, 2 - here] = conv["diag"][ys, xs]
    return out


__all__ = ["demosaic"]
