"""Camera RGB to linear Rec. 709 from a raw file's colour matrix, and back to primaries.

A DNG's ColorMatrix1 (LibRaw's ``rgb_xyz_matrix``) maps CIE XYZ (D65) to the camera's
native RGB. As in dcraw (D. Coffin, ``convert_to_rgb`` / ``cam_xyz_coeff``) and the
DNG specification (1.6, ch. 6, "Mapping Camera Color Space to CIE XYZ Space"):

    cam_from_rgb = ColorMatrix . XYZ_from_rec709,   each row scaled to sum to 1,
    rec709_from_cam = inverse(cam_from_rgb),

so a white-balanced neutral (1, 1, 1) in camera RGB stays (1, 1, 1). The row scaling
is the white balance the matrix assumes; the raw merge applies the as-shot multipliers
first, so the two agree.

For output left in camera RGB, :func:`camera_chromaticities` gives the primaries the
white-balanced camera space has in CIE xy (the columns of ``inverse(cam_from_rgb)``
expressed in XYZ), so an EXR's ``chromaticities`` attribute tells a reader the truth.
"""

from __future__ import annotations

import numpy as np

from pipeline.io.images import XYZ_FROM_REC709
from rig.errors import DataError

#: D65 white point, CIE 1931 xy
D65_XY = (0.3127, 0.3290)


class ColourMatrixError(DataError):
    """A raw file's colour matrix cannot map its camera space (singular, not finite)."""


def _camera_from_rec709(color_matrix: np.ndarray) -> np.ndarray:
    cm = np.asarray(color_matrix, np.float64)
    if cm.shape != (3, 3) or not np.all(np.isfinite(cm)):
        raise ColourMatrixError(f"the colour matrix must be a finite 3x3, got {cm.shape}")
    m = cm @ XYZ_FROM_REC709
    rows = m.sum(axis=1, keepdims=True)
    if np.any(np.abs(rows) < 1e-12):
        raise ColourMatrixError("the colour matrix maps white to zero in some channel")
    m = m / rows
    if abs(np.linalg.det(m)) < 1e-9:
        raise ColourMatrixError("the colour matrix is singular")
    return m


def rec709_from_camera(color_matrix: np.ndarray) -> np.ndarray:
    """3x3 matrix taking white-balanced camera RGB to linear Rec. 709 (D65).

    Parameters
    ----------
    color_matrix : ndarray, shape (3, 3)
        XYZ (D65) -> camera RGB, as in DNG ColorMatrix1 or LibRaw ``rgb_xyz_matrix``.

    Returns
    -------
    ndarray, float64, shape (3, 3)
        ``rec709 = M @ camera``; rows sum to 1 (neutral stays neutral).
    """
    return np.linalg.inv(_camera_from_rec709(color_matrix))


def camera_chromaticities(color_matrix: np.ndarray) -> tuple[float, ...]:
    """CIE xy of the white-balanced camera space's primaries and white (D65).

    Returns
    -------
    tuple of 8 floats
        ``(xr, yr, xg, yg, xb, yb, xw, yw)``, the OpenEXR ``chromaticities`` layout.
    """
    xyz_from_cam = XYZ_FROM_REC709 @ rec709_from_camera(color_matrix)
    out: list[float] = []
    for k in range(3):
        X, Y, Z = xyz_from_cam[:, k]
        s = X + Y + Z
        if abs(s) < 1e-12:
            raise ColourMatrixError("a camera primary has no chromaticity (X + Y + Z = 0)")
        out += [float(X / s), float(Y / s)]
    return (*out, *D65_XY)


def apply_matrix(rgb: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``rgb @ matrix.T`` in place-friendly float32 (H, W, 3)."""
    img = np.asarray(rgb, np.float32)
    m = np.asarray(matrix, np.float32)
    out = img.reshape(-1, 3) @ m.T
    return out.reshape(img.shape)


__all__ = [
    "D65_XY",
    "XYZ_FROM_REC709",
    "ColourMatrixError",
    "apply_matrix",
    "camera_chromaticities",
    "rec709_from_camera",
]
