"""Ghost detection by noise-aware consistency with a reference exposure.

Each frame's radiance estimate X_j = f^-1(z_j) / t_j is compared, per pixel, with
the reference frame's X_r (the middle exposure, or where it is clipped the valid frame
nearest to it in exposure time). Frame j is rejected at a pixel when

    |X_j - X_r| > k sqrt(var_j + var_r) + rel X_r        (any channel),

with the variances from the response slope and noise model (as in the noise-optimal
weights) and ``rel`` absorbing response error. This is the variance-based test of
Granados, Kim, Tompkin, Kautz and Theobalt, "Automatic noise modeling for ghost-free
HDR reconstruction", SIGGRAPH Asia 2013 (Sec. 4), reduced to a single reference.
The per-strip test runs inside the merge (:mod:`pipeline.merge.engine`), which has
every frame at hand; this module decides whether motion was found, cleans the mask
and feathers it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class DeghostParams:
    """Consistency test parameters (see the module docstring)."""

    reference: int
    k_sigma: float = 4.0
    rel_tol: float = 0.1
    min_fraction: float = 2e-4  # motion found when this fraction of pixels is ghosted
    min_area: int = 16  # connected ghost regions smaller than this (pixels) are noise
    feather_px: float = 4.0
    scales: tuple[float, ...] | None = None  # per-frame noise scale (see noise_scales)


def noise_scales(
    values: list[np.ndarray], variances: list[np.ndarray], valid: list[np.ndarray], reference: int
) -> tuple[float, ...]:
    """Per-frame factor on the modelled sigma, from the data (Granados et al. 2013).

    For a mostly static scene the normalised disagreement r = |X_j - X_r| / sigma
    with the reference is half-normal, median 0.6745; a larger median means the noise
    model (or the response) is off for that frame. The factor is that median over
    0.6745, at least 1. Inputs are subsampled per-frame arrays (N, C).
    """
    out = []
    xr, vr, ok_r = values[reference], variances[reference], valid[reference]
    for j in range(len(values)):
        if j == reference:
            out.append(1.0)
            continue
        ok = valid[j] & ok_r
        if ok.sum() < 100:
            out.append(1.0)
            continue
        r = np.abs(values[j] - xr)[ok] / np.sqrt(variances[j][ok] + vr[ok])
        out.append(max(1.0, float(np.median(r)) / 0.6745))
    return tuple(out)


def find_ghosts(ghost_count: np.ndarray, params: DeghostParams) -> np.ndarray | None:
    """Cleaned binary ghost mask, or None when no motion is found.

    A pixel is a ghost when at least one frame was rejected there; a 3x3 opening
    and then removal of components smaller than ``min_area`` drop isolated noise
    rejections, and a dilation by ``feather_px`` covers the motion's soft edges.
    """
    import cv2

    raw = (ghost_count > 0).astype(np.uint8)
    if raw.sum() < params.min_fraction * raw.size:
        return None
    k = np.ones((3, 3), np.uint8)
    m = cv2.morphologyEx(raw, cv2.MORPH_OPEN, k)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= params.min_area
    m = keep[labels].astype(np.uint8)
    if m.sum() < params.min_fraction * m.size:
        return None
    r = max(1, round(params.feather_px))
    m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return m.astype(bool)


def feather(mask: np.ndarray, radius_px: float) -> np.ndarray:
    """Soft blend weight in [0, 1] from a binary mask.

    The mask is blurred by a Gaussian of sigma ``radius_px / 2`` and doubled, so the
    interior stays at 1 and the weight falls to 0 over about ``radius_px`` outside.
    """
    import cv2

    m = mask.astype(np.float32)
    sigma = max(radius_px / 2.0, 0.5)
    soft = cv2.GaussianBlur(m, (0, 0), sigma)
    return np.clip(np.maximum(soft * 2.0, m), 0.0, 1.0).astype(np.float32)


__all__ = ["DeghostParams", "feather", "find_ghosts", "noise_scales"]
