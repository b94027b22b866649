"""A blur pyramid that a GPU builds in a few passes, and the bloom and retinex on it.

The pyramid (after Burt & Adelson, "The Laplacian pyramid as a compact image code",
IEEE Trans. Commun. 31(4), 1983: each level a blurred, half-size copy of the one before)
is defined by operations every GPU performs the same way, so a real-time viewer's
shaders and this code compute the same numbers:

    size_k = (max(1, h_{k-1} // 2), max(1, w_{k-1} // 2))
    P_k    = B(D_k(P_{k-1})),     P_0 = the image,   k = 1..K

``D_k`` resamples bilinearly at the centres of the smaller grid (OpenGL ``LINEAR``
filtering with clamp-to-edge: source coordinate ``x = (i + 0.5) w_src / w_dst - 0.5``,
the two texels around it, edges replicated), which for an even size is the 2 x 2 box
average. ``B`` is the separable binomial kernel ``[1, 4, 6, 4, 1] / 16`` (a Gaussian of
about one texel) with replicated edges. The levels are combined from the coarsest up,

    U_K = w_K f(P_K),    U_k = U(U_{k+1}) + w_k f(P_k),    result = U(U_1) at full size

with ``U`` the same bilinear resampling to the finer grid and ``f`` the identity (a sum
of blurs: bloom) or ``log`` (a sum of log surrounds: retinex). A level of size ``2^-k``
has an effective Gaussian radius of roughly ``1.2 x 2^k`` pixels of the full image.

Bloom (veiling glare; Spencer, Shirley, Zimmerman & Greenberg, "Physically-based glare
effects for digital images", SIGGRAPH 1995) spreads the energy above a threshold
(:func:`pipeline.tonemap.bloom.add_bloom` explains the bright pass) with equal weights
over the levels: each level doubles the radius, so the point-spread function falls
steeply near the source and slowly far from it, as the paper's does.

Multiscale retinex (Rahman, Jobson & Woodell, "Multi-scale retinex for color image
enhancement", ICIP 1996) takes its surrounds ``F_n * I`` from three pyramid levels:

    R = log Y - sum_n w_n log (F_n * Y),   sum_n w_n = 1

on luminance ``Y`` of the image clamped at ``white`` (what shows as white anyway; a sun
would otherwise set the surround of the whole frame). ``R`` reaches the display through
a fixed gain and offset, Jobson, Rahman & Woodell's "canonical gain/offset" (IEEE TIP
6(7), 1997, sec. IV), ``D = clip(gain R + offset, 0, 1)`` as an encoded lightness, with
colour carried by the ratio ``C / Y``. Unlike :mod:`pipeline.tonemap.rahman1996` (whose
Gaussians are exact and whose stretch uses percentiles of R), nothing here needs a
statistic of the whole frame, so a shader computes it in a fixed number of passes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pipeline.tonemap.bloom import MAX_GAIN
from pipeline.tonemap.common import (
    TINY,
    TonemapParameterError,
    check_positive,
    check_range,
    encode,
    luminance,
    recolor,
    reference_white,
    relative,
    robust_percentile,
    sanitize,
    srgb_decode,
)

#: the blur of every level: binomial weights (a Gaussian of standard deviation 1 texel)
BINOMIAL5 = np.array([1.0, 4.0, 6.0, 4.0, 1.0], np.float32) / np.float32(16.0)

#: retinex works on luminance at least this (relative to white): log stays finite
LOG_FLOOR = 1e-6

#: fewest and most levels :func:`default_levels` picks
MIN_LEVELS, MAX_LEVELS = 4, 10


def default_levels(shape: Sequence[int]) -> int:
    """Levels for an ``H x W`` image: down to about 8 to 16 pixels on the long side.

    ``clip(floor(log2(max(H, W))) - 3, 4, 10)``: 7 levels at 1280 x 720, 5 at 320 x 180.
    """
    long_side = max(int(shape[0]), int(shape[1]), 1)
    return int(np.clip(math.floor(math.log2(long_side)) - 3, MIN_LEVELS, MAX_LEVELS))


def level_sizes(shape: Sequence[int], levels: int) -> list[tuple[int, int]]:
    """``(h, w)`` of levels 0..K: each the floor half of the one before (at least 1)."""
    h, w = int(shape[0]), int(shape[1])
    sizes = [(h, w)]
    for _ in range(levels):
        h, w = max(1, h // 2), max(1, w // 2)
        sizes.append((h, w))
    return sizes


def bloom_weights(levels: int) -> np.ndarray:
    """Equal weights over the levels (they sum to 1)."""
    return np.full(levels, 1.0 / levels)


def retinex_weights(levels: int, surrounds: Sequence[float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """Rahman's three surrounds at levels ``K - 4, K - 2, K`` (1-based; at least 1).

    ``surrounds`` weighs the fine, middle and coarse surround (equal in the paper); the
    result sums to 1. At 1280 x 720 (K = 7) these are levels 3, 5, 7, Gaussian radii of
    roughly 10, 40 and 150 pixels, near the paper's 15, 80 and 250 at 1024 pixels.
    """
    s = np.asarray(surrounds, np.float64).reshape(-1)
    if s.size != 3 or not (np.all(np.isfinite(s)) and np.all(s >= 0) and s.sum() > 0):
        raise TonemapParameterError(
            f"give three surround weights >= 0, not all 0 (fine, middle, coarse); got {surrounds}"
        )
    w = np.zeros(levels)
    for k, v in zip((max(1, levels - 4), max(1, levels - 2), levels), s, strict=True):
        w[k - 1] += v
    return w / w.sum()


def resize_bilinear(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear resampling to ``size = (h, w)`` at pixel centres, edges clamped.

    Exactly OpenGL ``LINEAR`` filtering with ``CLAMP_TO_EDGE`` at the centres of the new
    grid: along each axis ``x = (i + 0.5) n_src / n_dst - 0.5``, texels ``floor(x)`` and
    ``floor(x) + 1`` (clamped into the image), weights ``1 - frac(x)`` and ``frac(x)``.
    """
    out = np.asarray(image, np.float32)
    for axis, n_dst in ((0, size[0]), (1, size[1])):
        n_src = out.shape[axis]
        if n_src == n_dst:
            continue
        x = (np.arange(n_dst, dtype=np.float64) + 0.5) * (n_src / n_dst) - 0.5
        x0 = np.floor(x)
        frac = (x - x0).astype(np.float32)
        i0 = np.clip(x0.astype(np.int64), 0, n_src - 1)
        i1 = np.clip(x0.astype(np.int64) + 1, 0, n_src - 1)
        shape = [1] * out.ndim
        shape[axis] = n_dst
        f = frac.reshape(shape)
        a = np.take(out, i0, axis=axis)
        b = np.take(out, i1, axis=axis)
        out = a + (b - a) * f
    return out.astype(np.float32, copy=False)


def binomial_blur(image: np.ndarray) -> np.ndarray:
    """Separable ``[1, 4, 6, 4, 1] / 16`` blur with replicated edges (float32)."""
    out = np.asarray(image, np.float32)
    for axis in (0, 1):
        n = out.shape[axis]
        pad = [(0, 0)] * out.ndim
        pad[axis] = (2, 2)
        padded = np.pad(out, pad, mode="edge")
        acc = np.zeros_like(out)
        for j, w in enumerate(BINOMIAL5):
            acc += w * np.take(padded, np.arange(j, j + n), axis=axis)
        out = acc
    return out


def blur_pyramid(image: np.ndarray, levels: int) -> list[np.ndarray]:
    """Levels ``P_1 .. P_K`` of ``image`` (``H x W`` or ``H x W x C``; see the module notes)."""
    check_range("levels", levels, 1, 16)
    cur = np.asarray(image, np.float32)
    out = []
    for size in level_sizes(cur.shape, int(levels))[1:]:
        cur = binomial_blur(resize_bilinear(cur, size))
        out.append(cur)
    return out


def collapse(
    pyramid: Sequence[np.ndarray],
    weights: Sequence[float],
    size: tuple[int, int],
    *,
    log: bool = False,
) -> np.ndarray:
    """``sum_k w_k f(P_k)`` brought to ``size = (h, w)`` from the coarsest level up.

    ``f`` is the identity, or ``log(max(P, LOG_FLOOR))`` with ``log=True``.
    """
    if len(weights) != len(pyramid) or not pyramid:
        raise TonemapParameterError(
            f"give one weight per pyramid level: {len(pyramid)} levels, {len(weights)} weights"
        )

    def term(k: int) -> np.ndarray:
        p = pyramid[k]
        v = np.log(np.maximum(p, np.float32(LOG_FLOOR))) if log else p
        return np.float32(weights[k]) * v

    acc = term(len(pyramid) - 1)
    for k in range(len(pyramid) - 2, -1, -1):
        acc = resize_bilinear(acc, pyramid[k].shape[:2]) + term(k)
    return resize_bilinear(acc, size)


def _weights(weights: Sequence[float] | None, levels: int, default) -> np.ndarray:
    if weights is None:
        return default(levels)
    if isinstance(weights, str):  # "0.2,0.3,..." from a command line
        weights = [v for v in weights.replace(" ", "").split(",") if v]
    try:
        w = np.asarray(weights, np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TonemapParameterError(f"weights must be numbers, got {weights!r}") from None
    if w.size != levels:
        raise TonemapParameterError(f"give {levels} weights (one per level), got {w.size}")
    if not (np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() > 0):
        raise TonemapParameterError(f"weights must be >= 0 and not all 0, got {list(w)}")
    return w


def bright_pass(rgb: np.ndarray, threshold: float) -> np.ndarray:
    """``C max(L - T, 0) / L`` with the excess capped at ``MAX_GAIN T`` (as in ``add_bloom``)."""
    t = np.float32(threshold)
    lum = luminance(rgb)
    above = np.minimum(np.maximum(lum - t, 0.0), np.float32(MAX_GAIN) * t)
    return rgb * (above / np.maximum(lum, np.float32(TINY)))[..., None]


def add_pyramid_bloom(
    image: np.ndarray,
    *,
    threshold: float | None = None,
    threshold_percentile: float = 99.0,
    strength: float = 0.1,
    levels: int | None = None,
    weights: Sequence[float] | None = None,
) -> np.ndarray:
    """``image + strength * sum_k w_k P_k(bright)``: glare spread by the blur pyramid.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    threshold : float, optional
        Luminance above which light blooms (scene units); default the
        ``threshold_percentile`` of luminance.
    threshold_percentile : float
        Used when no threshold is given.
    strength : float
        Fraction of the energy above the threshold spread into the halo.
    levels : int, optional
        Pyramid levels (default :func:`default_levels`).
    weights : sequence of float, optional
        One weight per level (default equal, :func:`bloom_weights`).

    Returns
    -------
    ndarray, float32, (H, W, 3), scene-linear
    """
    check_range("threshold_percentile", threshold_percentile, 0.0, 100.0)
    check_range("strength", strength, 0.0, 100.0)
    rgb = sanitize(image)
    if threshold is None:
        t = max(float(robust_percentile(luminance(rgb), threshold_percentile)), TINY)
    else:
        t = check_positive("threshold", threshold)
    k = default_levels(rgb.shape) if levels is None else int(check_range("levels", levels, 1, 16))
    w = _weights(weights, k, bloom_weights)
    if strength == 0:
        return rgb
    glow = collapse(blur_pyramid(bright_pass(rgb, t), k), w, rgb.shape[:2])
    out = rgb + np.float32(strength) * glow
    return np.clip(out, 0.0, 1e30, out=out)


def retinex_surround(
    image: np.ndarray,
    *,
    white: float,
    levels: int,
    weights: Sequence[float] | None = None,
) -> np.ndarray:
    """The log surround ``S = sum_n w_n log(F_n * Y)`` of ``Y = L(min(C / white, 1))``.

    ``weights`` (normalised here to sum 1) default to :func:`retinex_weights`.
    Returns float32 ``H x W``.
    """
    rgb = sanitize(image)
    check_positive("white", white)
    w = _weights(weights, int(levels), retinex_weights)
    rel = np.minimum(relative(rgb, white), np.float32(1.0))
    return collapse(blur_pyramid(luminance(rel), int(levels)), w / w.sum(), rgb.shape[:2], log=True)


def retinex_display(
    image: np.ndarray,
    surround: np.ndarray,
    *,
    white: float,
    gain: float,
    offset: float,
    saturation: float = 1.0,
) -> np.ndarray:
    """``D = clip(gain (log Y - S) + offset, 0, 1)`` shown as lightness, colour by ``C / Y``.

    ``image`` is clamped at ``white`` first (``Y`` its luminance); ``surround`` is ``S``
    from :func:`retinex_surround` (possibly of another image: a viewer takes it from the
    scene before the glare is added). Returns sRGB-encoded float32 ``H x W x 3``.
    """
    rgb = sanitize(image)
    s = np.asarray(surround, np.float32)
    if s.shape != rgb.shape[:2]:
        raise TonemapParameterError(
            f"the surround is {s.shape}, the image {rgb.shape[:2]}: they must match"
        )
    rel = np.minimum(relative(rgb, check_positive("white", white)), np.float32(1.0))
    lum = luminance(rel)
    r = np.log(np.maximum(lum, np.float32(LOG_FLOOR))) - s
    shown = np.clip(np.float32(gain) * r + np.float32(offset), 0.0, 1.0)
    return encode(recolor(rel, lum, srgb_decode(shown), saturation), None)


def tonemap_retinex_pyramid(
    image: np.ndarray,
    *,
    gain: float = 0.5,
    offset: float = 0.6,
    white: float | None = None,
    white_percentile: float = 99.9,
    levels: int | None = None,
    weights: tuple[float, ...] | None = None,
    saturation: float = 1.0,
) -> np.ndarray:
    """Multiscale retinex on the blur pyramid, shown with a fixed gain and offset.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    gain, offset : float
        ``D = clip(gain R + offset, 0, 1)``, ``R`` in natural-log units (Jobson et al.
        1997's canonical gain/offset).
    white : float, optional
        Scene value clamped to white before the retinex; default the
        ``white_percentile`` of luminance.
    white_percentile : float
        Used when ``white`` is not given.
    levels : int, optional
        Pyramid levels (default :func:`default_levels`).
    weights : tuple of float, optional
        One surround weight per level (default :func:`retinex_weights`).
    saturation : float
        Exponent on the colour ratio.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1] (sRGB-encoded)
    """
    if not (math.isfinite(float(gain)) and 0.0 <= float(gain) <= 100.0):
        raise TonemapParameterError(f"gain must lie in [0, 100], got {gain!r}")
    check_range("offset", offset, -10.0, 10.0)
    check_range("white_percentile", white_percentile, 0.0, 100.0)
    check_range("saturation", saturation, 0.0, 4.0)
    rgb = sanitize(image)
    k = default_levels(rgb.shape) if levels is None else int(check_range("levels", levels, 1, 16))
    if white is None:
        ref = reference_white(luminance(rgb), white_percentile)
    else:
        ref = check_positive("white", white)
    s = retinex_surround(rgb, white=ref, levels=k, weights=weights)
    return retinex_display(rgb, s, white=ref, gain=gain, offset=offset, saturation=saturation)


__all__ = [
    "BINOMIAL5",
    "LOG_FLOOR",
    "add_pyramid_bloom",
    "binomial_blur",
    "bloom_weights",
    "blur_pyramid",
    "bright_pass",
    "collapse",
    "default_levels",
    "level_sizes",
    "resize_bilinear",
    "retinex_display",
    "retinex_surround",
    "retinex_weights",
    "tonemap_retinex_pyramid",
]
