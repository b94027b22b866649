"""Multiscale retinex: Rahman, Jobson & Woodell 1996.

Z. Rahman, D. J. Jobson, G. A. Woodell, "Multi-scale retinex for color image
enhancement", Proc. ICIP 1996 (and Jobson, Rahman & Woodell, IEEE TIP 6(7), 1997):

    R(x, y) = sum_n w_n [ log I(x, y) - log (F_n * I)(x, y) ]
    F_n     = K exp(-r^2 / c_n^2)   (a Gaussian of standard deviation c_n / sqrt 2)

with three surrounds c_n = 15, 80, 250 px and equal weights 1/3. Each surround removes
the illumination at its scale; their sum keeps local contrast at all three. Here the
retinex runs on luminance (``mode="luminance"``, colour carried by the ratio C/L, so an
HDR image keeps its hues) or on each channel (``mode="channels"``, the original MSR).
The output R is stretched to the display by its 1st and 99th percentiles (Jobson's
"canonical gain/offset" clips a fixed share of both tails the same way).

Surround sizes are given at a reference long side of 1024 px and scale with the image,
so a preview and the full frame look alike; pass ``reference_size=None`` for absolute
pixels. Large blurs use the area-pyramid Gaussian of :func:`common.gaussian_blur`.
Values above the 99.9th luminance percentile are clamped to it first: they show as white
anyway, and unclamped a single hot pixel (or the sun) would dominate every surround and
ring the frame with halos.
"""

from __future__ import annotations

import numpy as np

from pipeline.tonemap.common import (
    TonemapParameterError,
    check_positive,
    check_range,
    encode,
    gaussian_blur,
    luminance,
    recolor,
    reference_white,
    relative,
    robust_percentile,
    sanitize,
    srgb_decode,
)

DEFAULT_SURROUNDS = (15.0, 80.0, 250.0)
MIN_SPAN = 0.01
#: Values above this multiple of the 99.9th luminance percentile are clamped to it.
SURROUND_CEILING = 1.0


def single_scale(log_plane: np.ndarray, plane: np.ndarray, surround: float) -> np.ndarray:
    """``log I - log(F * I)`` for one surround constant ``c`` (pixels)."""
    blurred = gaussian_blur(plane, surround / np.sqrt(2.0))
    return log_plane - np.log(np.maximum(blurred, np.float32(1e-12)), dtype=np.float32)


def multiscale(
    plane: np.ndarray, surrounds: tuple[float, ...], weights: tuple[float, ...] | None = None
) -> np.ndarray:
    """The multiscale retinex ``R = sum_n w_n R_n`` of one non-negative plane."""
    if weights is None:
        weights = tuple(1.0 / len(surrounds) for _ in surrounds)
    p = np.maximum(plane, np.float32(1e-12))
    log_p = np.log(p, dtype=np.float32)
    out = np.zeros(plane.shape, dtype=np.float32)
    for c, w in zip(surrounds, weights, strict=True):
        out += np.float32(w) * single_scale(log_p, p, c)
    return out


def stretch(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """Map the ``low`` and ``high`` percentiles of ``values`` to 0 and 1, clipping.

    A spread below :data:`MIN_SPAN` (0.01 in natural-log units, 1 % contrast) is widened
    about its centre, so a flat image stays flat instead of having rounding noise
    stretched to full contrast.
    """
    lo, hi = (float(v) for v in robust_percentile(values, (low, high)))
    if hi - lo < MIN_SPAN:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - MIN_SPAN / 2, mid + MIN_SPAN / 2
    return np.clip((values - np.float32(lo)) / np.float32(hi - lo), 0.0, 1.0).astype(np.float32)


def tonemap_retinex(
    image: np.ndarray,
    *,
    surrounds: tuple[float, ...] = DEFAULT_SURROUNDS,
    reference_size: float | None = 1024.0,
    mode: str = "luminance",
    low: float = 1.0,
    high: float = 99.0,
    saturation: float = 1.0,
) -> np.ndarray:
    """Multiscale retinex, stretched to the display.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    surrounds : tuple of float
        Surround constants ``c_n`` in pixels at ``reference_size``.
    reference_size : float, optional
        Long side at which ``surrounds`` hold; None for absolute pixels.
    mode : {"luminance", "channels"}
        Retinex on luminance (colour by ratio) or on each channel.
    low, high : float
        Percentiles of R mapped to black and white.
    saturation : float
        Exponent on the colour ratio in luminance mode.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1] (sRGB-encoded)
    """
    if not surrounds:
        raise TonemapParameterError("surrounds must list at least one surround size")
    for c in surrounds:
        check_positive("surround", c)
    check_range("low", low, 0.0, 100.0)
    check_range("high", high, 0.0, 100.0)
    if not low < high:
        raise TonemapParameterError(f"low ({low}) must be below high ({high})")
    check_range("saturation", saturation, 0.0, 4.0)
    rgb = sanitize(image)
    h, w = rgb.shape[:2]
    scale = max(h, w) / check_positive("reference_size", reference_size) if reference_size else 1.0
    sizes = tuple(float(c) * scale for c in surrounds)
    lum = luminance(rgb)
    white = reference_white(lum, 99.9)
    # surrounds average linear light: clamp far-above-white values (a hot pixel, the
    # sun) so one sample cannot set the surround of the whole frame
    rel = np.minimum(relative(rgb, white), np.float32(SURROUND_CEILING))
    if mode == "luminance":
        shown = stretch(multiscale(luminance(rel), sizes), low, high)
        # shown is a display (encoded) lightness; carry colour in linear light
        return encode(recolor(rel, luminance(rel), srgb_decode(shown), saturation), None)
    if mode == "channels":
        r = np.stack([multiscale(rel[..., i], sizes) for i in range(3)], axis=2)
        return stretch(r, low, high)
    raise TonemapParameterError(f"mode must be 'luminance' or 'channels', got {mode!r}")
