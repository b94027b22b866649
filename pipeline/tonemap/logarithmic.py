"""Global logarithmic tone curve.

    L_d = log(1 + (C - 1) L / W) / log(C)

``W`` is the white point (default the 99.9th luminance percentile), ``C`` the
contrast the curve compresses into the display range: a pixel ``1/C`` of white lands
at ``log(2 - 1/C)/log(C)``. The curve is the classic logarithmic mapping (Stockham
1972; Drago et al. 2003 adapt its base); applied to luminance, colour carried by the
ratio ``C_in / L_in`` (Schlick 1994). Monotone in luminance.
"""

from __future__ import annotations

import numpy as np

from pipeline.tonemap.common import (
    check_positive,
    check_range,
    encode,
    luminance,
    recolor,
    reference_white,
    relative,
    sanitize,
)


def log_curve(lum_rel: np.ndarray, contrast: float) -> np.ndarray:
    """``log(1 + (C - 1) x) / log(C)`` for relative luminance ``x`` (float32)."""
    c = np.float32(contrast)
    return (np.log1p((c - 1) * lum_rel) / np.log(c)).astype(np.float32)


def tonemap_log(
    image: np.ndarray,
    *,
    contrast: float = 1e4,
    white: float | None = None,
    white_percentile: float = 99.9,
    saturation: float = 1.0,
    gamma: float = 1.0,
) -> np.ndarray:
    """Map luminance through :func:`log_curve`.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    contrast : float
        ``C`` > 1: the scene contrast (white over darkest shown shade) compressed.
    white, white_percentile
        White point in scene units, or the luminance percentile used instead.
    saturation : float
        Exponent on the colour ratio (1 keeps colour, 0 is grey).
    gamma : float
        Extra display gamma on top of the curve; 1 (default) because the log curve
        already is a perceptual encoding.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    contrast = check_positive("contrast", contrast)
    if contrast <= 1.0:
        check_range("contrast", contrast, 1.0 + 1e-6, 1e30)
    check_range("white_percentile", white_percentile, 0.0, 100.0)
    check_range("saturation", saturation, 0.0, 4.0)
    rgb = sanitize(image)
    lum = luminance(rgb)
    ref = check_positive("white", white) if white is not None else None
    if ref is None:
        ref = reference_white(lum, white_percentile)
    lum_rel = relative(lum, ref)
    out = recolor(rgb, lum, log_curve(lum_rel, contrast), saturation)
    return encode(out, gamma)
