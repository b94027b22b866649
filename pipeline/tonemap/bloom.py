"""Bloom (veiling glare) above a threshold, then a tone curve.

Light scattered in the eye and in lenses spreads bright sources into a halo; adding it
before tone mapping makes clipped highlights read as bright (Spencer, Shirley, Zimmerman,
Greenberg, "Physically-based glare effects for digital images", SIGGRAPH 1995, whose
point-spread function falls off steeply near the source and slowly far away). Here that
PSF is approximated by a sum of Gaussians with radii ``r, 2r, 4r, 8r`` and weights
``1, 1/2, 1/4, 1/8`` (normalised), applied to the energy above the threshold only:

    B      = C max(L - T, 0) / L                 (the part of each pixel above T)
    B      <- min(B, max of its 8 neighbours)    (isolated hot pixels do not bloom)
    glow   = sum_k w_k G(B; 2^k r)
    C_out  = C + strength * glow,   then the chosen tone curve

The threshold ``T`` defaults to the 99th luminance percentile, so the glare follows the
scene rather than its units, and hot pixels (single bright samples) make small halos in
proportion to their energy instead of changing the exposure of the frame. Energy above
``MAX_GAIN = 1e4`` times the threshold counts as that much, so an Inf or a wildly hot
sample makes a bright halo, not a white frame.
"""

from __future__ import annotations

import numpy as np

from pipeline.tonemap.common import (
    TINY,
    TonemapParameterError,
    check_positive,
    check_range,
    gaussian_blur,
    luminance,
    robust_percentile,
    sanitize,
)

#: Energy above the threshold is clamped at this multiple of the threshold.
MAX_GAIN = 1e4


def add_bloom(
    image: np.ndarray,
    *,
    threshold: float | None = None,
    threshold_percentile: float = 99.0,
    strength: float = 0.05,
    radius: float = 0.01,
    reject_hot_pixels: bool = True,
) -> np.ndarray:
    """Return the scene-linear image with glare added (float32 ``H x W x 3``).

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    threshold : float, optional
        Luminance above which light blooms (scene units).
    threshold_percentile : float
        Luminance percentile used as threshold when none is given.
    strength : float
        Fraction of the energy above the threshold spread into the halo.
    radius : float
        Radius ``r`` of the narrowest Gaussian as a fraction of the long image side.
    reject_hot_pixels : bool
        Clamp each pixel's energy above the threshold to that of its brightest
        8-neighbour, so isolated hot pixels do not bloom; any source two or more pixels
        wide keeps all its energy (a point source one pixel wide does not bloom either).
    """
    check_range("threshold_percentile", threshold_percentile, 0.0, 100.0)
    check_range("strength", strength, 0.0, 100.0)
    check_positive("radius", radius)
    rgb = sanitize(image)
    lum = luminance(rgb)
    t = check_positive("threshold", threshold) if threshold is not None else None
    if t is None:
        t = float(robust_percentile(lum, threshold_percentile))
    above = np.maximum(lum - np.float32(t), 0.0)
    above = np.minimum(above, np.float32(MAX_GAIN * t)) / np.maximum(lum, np.float32(TINY))
    bright = rgb * above[..., None]
    if reject_hot_pixels:
        import cv2

        # a lone bright sample is a sensor defect, a light source covers several pixels:
        # no pixel may bloom more than its brightest 8-neighbour
        ring = np.ones((3, 3), np.uint8)
        ring[1, 1] = 0
        neighbours = cv2.dilate(bright, ring, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        bright = np.minimum(bright, neighbours.reshape(bright.shape))
    r = radius * max(rgb.shape[:2])
    weights = np.array([1.0, 0.5, 0.25, 0.125])
    weights /= weights.sum()
    glow = np.zeros_like(rgb)
    for k, w in enumerate(weights):
        glow += np.float32(w) * gaussian_blur(bright, r * 2.0**k)
    out = rgb + np.float32(strength) * glow
    return np.clip(out, 0.0, 1e30, out=out)


def tonemap_bloom(
    image: np.ndarray,
    *,
    threshold: float | None = None,
    threshold_percentile: float = 99.0,
    strength: float = 0.05,
    radius: float = 0.01,
    reject_hot_pixels: bool = True,
    then: str = "reinhard-global",
) -> np.ndarray:
    """Glare by :func:`add_bloom`, then the operator ``then`` with its defaults.

    ``then`` is any name in ``METHODS`` except ``bloom``; the other parameters are those
    of :func:`add_bloom`.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    from pipeline.tonemap import METHODS

    if then == "bloom" or then not in METHODS:
        raise TonemapParameterError(
            f"then must name a tone-mapping operator other than bloom, got {then!r}; "
            f"choose from {', '.join(m for m in METHODS if m != 'bloom')}"
        )
    glared = add_bloom(
        image,
        threshold=threshold,
        threshold_percentile=threshold_percentile,
        strength=strength,
        radius=radius,
        reject_hot_pixels=reject_hot_pixels,
    )
    return METHODS[then](glared)
