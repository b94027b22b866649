"""Bilateral tone mapping: Durand & Dorsey 2002.

F. Durand and J. Dorsey, "Fast bilateral filtering for the display of high-dynamic-range
images", ACM TOG 21(3) (SIGGRAPH 2002), section 6. Each step is its own function so it
can be checked alone:

1. :func:`intensity`       ``I = (R + G + B) / 3``
2. :func:`chrominance`     ``(r, g, b) = (R, G, B) / I``
3. :func:`log_intensity`   ``X = log2 I``
4. :func:`base_layer`      ``B = bilateral(X; sigma_s, sigma_r)``  (edge-preserving)
5. :func:`detail_layer`    ``D = X - B``
6. :func:`compress_base`   ``B' = (B - B_hi) * log2(contrast) / (B_hi - B_lo)``
7. :func:`recombine`       ``O = (r, g, b) 2^(B' + D)``
8. gamma                   ``O^(1/gamma)``

Only the base layer loses contrast, so texture (the detail layer) survives. ``B_hi`` and
``B_lo`` are the 99.5th and 0.5th percentiles of the base, not its extrema (robust to hot
pixels); the brightest base maps to display 1. The paper uses ``sigma_s`` = 2 % of the
image size and ``sigma_r`` = 0.4 in log10 units, which is ``0.4 log2(10) = 1.33`` here, and
a base contrast of 5.

The bilateral filter (step 4) is the bilateral grid of Paris & Durand 2006 ("A fast
approximation of the bilateral filter using a signal processing approach", ECCV):
splat ``(X, 1)`` into a 3-D grid sampled every ``sigma_s`` pixels and ``sigma_r`` log
units, blur it with a unit Gaussian, slice trilinearly and divide. Cost is linear in the
pixel count and independent of ``sigma_s``. ``bilateral="opencv"`` runs OpenCV's direct
float32 filter instead (exact but O(sigma_s^2) per pixel: small images only).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.tonemap.common import (
    TINY,
    TonemapParameterError,
    check_positive,
    check_range,
    encode,
    robust_percentile,
    safe_log2,
    sanitize,
)

SIGMA_RANGE_LOG2 = 0.4 * math.log2(10.0)
_GRID_CHUNK = 1 << 20
_GRID_MAX_CELLS = 1 << 26


def intensity(rgb: np.ndarray) -> np.ndarray:
    """Step 1: intensity as the channel mean, ``(R + G + B) / 3`` (``H x W``)."""
    return np.mean(rgb, axis=2, dtype=np.float32)


def chrominance(rgb: np.ndarray, inten: np.ndarray) -> np.ndarray:
    """Step 2: chrominance as the ratio ``C / I``; black pixels get neutral ``(1, 1, 1)``."""
    chroma = rgb / np.maximum(inten, np.float32(TINY))[..., None]
    chroma[inten <= TINY] = 1.0
    return chroma.astype(np.float32, copy=False)


def log_intensity(inten: np.ndarray, *, floor: float | None = None) -> np.ndarray:
    """Step 3: ``X = log2 I``.

    Values below ``floor`` are raised to it, so black stays finite. The default floor is
    two stops below the darkest real signal (the 0.1th percentile of the non-zero
    intensities), and never more than 40 stops below the 99.9th percentile: black
    pixels (masked or dead) then sit just under the darkest shade instead of dragging
    the base layer's range, and so the whole compression, towards minus infinity.
    """
    if floor is None:
        hi = max(float(robust_percentile(inten, 99.9)), TINY)
        positive = inten[inten > 0]
        dark = float(robust_percentile(positive, 0.1)) if positive.size else hi
        floor = max(dark * 0.25, hi * 2.0**-40)
    return safe_log2(inten, floor)


def bilateral_grid(
    values: np.ndarray, sigma_space: float, sigma_range: float, *, oversample: int = 2
) -> np.ndarray:
    """Bilateral filter of a 2-D float image by the bilateral grid (Paris & Durand 2006).

    Parameters
    ----------
    values : ndarray, (H, W), finite
        The signal to filter (here log2 intensity).
    sigma_space : float
        Spatial standard deviation in pixels.
    sigma_range : float
        Range standard deviation in the units of ``values``.
    oversample : int
        Grid cells per sigma on each axis. Paris & Durand sample at one cell per sigma;
        two (the default) cut the nearest-cell splatting error several-fold for 8x the
        cells, which stay few (the per-pixel cost does not change).

    Notes
    -----
    The range axis is anchored at multiples of the cell size, not at the minimum value,
    so an outlier (a black or hot pixel) cannot shift every other pixel's cells.
    """
    from scipy.ndimage import gaussian_filter

    x = np.asarray(values, dtype=np.float32)
    h, w = x.shape
    ss = float(sigma_space) / oversample
    sr = float(sigma_range) / oversample
    z_origin = math.floor(float(x.min()) / sr)
    z_top = math.floor(float(x.max()) / sr)
    pad = 2 * oversample
    gh = int((h - 1) / ss) + 1 + 2 * pad
    gw = int((w - 1) / ss) + 1 + 2 * pad
    gd = z_top - z_origin + 1 + 2 * pad
    if gh * gw * gd > _GRID_MAX_CELLS:
        raise TonemapParameterError(
            f"bilateral grid of {gh} x {gw} x {gd} cells is too large: raise sigma_space "
            f"(now {sigma_space:g} px) or sigma_range (now {sigma_range:g})"
        )
    yy = (np.arange(h, dtype=np.float32) / np.float32(ss) + pad)[:, None]
    xx = (np.arange(w, dtype=np.float32) / np.float32(ss) + pad)[None, :]
    zz = x / np.float32(sr) - np.float32(z_origin - pad)
    # splat: nearest grid cell, sums of values and of weights
    iy = np.rint(yy).astype(np.int64)
    ix = np.rint(xx).astype(np.int64)
    iz = np.rint(zz).astype(np.int64)
    flat = ((iy * gw + ix) * gd + iz).reshape(-1)
    size = gh * gw * gd
    data = np.bincount(flat, weights=x.reshape(-1).astype(np.float64), minlength=size)
    weight = np.bincount(flat, minlength=size).astype(np.float64)
    data = gaussian_filter(data.reshape(gh, gw, gd), float(oversample), mode="constant")
    weight = gaussian_filter(weight.reshape(gh, gw, gd), float(oversample), mode="constant")
    # value and weight side by side as one complex number: one gather fetches both
    grid = (data + 1j * weight).astype(np.complex64).reshape(-1)
    # slice: trilinear interpolation at each pixel's (y, x, z), in chunks of rows
    out = np.empty((h, w), dtype=np.float32)
    rows = max(1, _GRID_CHUNK // max(w, 1))
    y0 = np.floor(yy).astype(np.int32)
    x0 = np.floor(xx).astype(np.int32)
    fy = yy - y0
    fx = xx - x0
    for r in range(0, h, rows):
        sl = slice(r, min(h, r + rows))
        z = zz[sl]
        z0 = np.floor(z).astype(np.int32)
        fz = z - z0
        acc = np.zeros(z.shape, dtype=np.complex64)
        for dy in (0, 1):
            wy = fy[sl] if dy else 1 - fy[sl]
            for dx in (0, 1):
                wxy = wy * (fx if dx else 1 - fx)
                idx = ((y0[sl] + dy) * gw + (x0 + dx)) * gd + z0
                lower = grid[idx]
                upper = grid[idx + 1]
                acc += wxy * (lower + fz * (upper - lower))
        # every pixel splatted weight next to its own cell, so the weight is > 0
        out[sl] = acc.real / np.maximum(acc.imag, np.float32(1e-12))
    return out


def base_layer(
    log_i: np.ndarray,
    *,
    sigma_space: float,
    sigma_range: float = SIGMA_RANGE_LOG2,
    bilateral: str = "grid",
) -> np.ndarray:
    """Step 4: the large-scale base, the bilateral filter of ``log2 I``."""
    check_positive("sigma_space", sigma_space)
    check_positive("sigma_range", sigma_range)
    if bilateral == "grid":
        return bilateral_grid(log_i, sigma_space, sigma_range)
    if bilateral == "opencv":
        import cv2

        src = np.ascontiguousarray(log_i, dtype=np.float32)
        radius = max(1, math.ceil(2 * sigma_space))
        return cv2.bilateralFilter(
            src, 2 * radius + 1, sigma_range, sigma_space, borderType=cv2.BORDER_REFLECT
        )
    raise TonemapParameterError(f"bilateral must be 'grid' or 'opencv', got {bilateral!r}")


def detail_layer(log_i: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Step 5: ``D = log2 I - B``."""
    return (log_i - base).astype(np.float32)


def compress_base(
    base: np.ndarray, *, target_contrast: float, percentiles: tuple[float, float] = (0.5, 99.5)
) -> np.ndarray:
    """Step 6: offset and scale the base so it spans ``log2(target_contrast)``, top at 0.

    ``B' = (B - B_hi) * log2(target_contrast) / (B_hi - B_lo)`` with ``B_lo, B_hi`` the
    given percentiles of ``B``. A base flatter than the target is only offset.
    """
    check_positive("target_contrast", target_contrast)
    lo, hi = (float(v) for v in robust_percentile(base, percentiles))
    span = hi - lo
    target = math.log2(max(float(target_contrast), 1.0 + 1e-6))
    scale = min(target / span, 1.0) if span > 0 else 1.0
    return ((base - np.float32(hi)) * np.float32(scale)).astype(np.float32)


def recombine(base: np.ndarray, detail: np.ndarray, chroma: np.ndarray) -> np.ndarray:
    """Step 7: ``O = chroma * 2^(B' + D)`` (display-linear RGB, unclipped)."""
    log_out = np.minimum(base + detail, np.float32(60.0))
    return (chroma * np.exp2(log_out, dtype=np.float32)[..., None]).astype(np.float32)


def tonemap_durand(
    image: np.ndarray,
    *,
    sigma_space: float | None = None,
    sigma_range: float = SIGMA_RANGE_LOG2,
    target_contrast: float = 5.0,
    gamma: float = 2.2,
    bilateral: str = "grid",
) -> np.ndarray:
    """Durand & Dorsey 2002: steps 1-8 above.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    sigma_space : float, optional
        Spatial sigma in pixels; default 2 % of the longer image side.
    sigma_range : float
        Range sigma in log2 units (default 0.4 decades).
    target_contrast : float
        Contrast (ratio) of the compressed base layer.
    gamma : float
        Display gamma of step 8.
    bilateral : {"grid", "opencv"}
        Bilateral filter implementation.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    check_positive("gamma", gamma)
    if target_contrast <= 1:
        check_range("target_contrast", target_contrast, 1.0 + 1e-6, 1e12)
    rgb = sanitize(image)
    h, w = rgb.shape[:2]
    if sigma_space is None:
        sigma_space = max(1.0, 0.02 * max(h, w))
    inten = intensity(rgb)
    chroma = chrominance(rgb, inten)
    log_i = log_intensity(inten)
    base = base_layer(log_i, sigma_space=sigma_space, sigma_range=sigma_range, bilateral=bilateral)
    detail = detail_layer(log_i, base)
    compressed = compress_base(base, target_contrast=target_contrast)
    return encode(recombine(compressed, detail, chroma), gamma)
