"""Global square-root tone curve.

    L_d = sqrt(L / W)

A gamma-2 encoding of luminance relative to the white point ``W`` (default the 99th
luminance percentile); it compresses less than the log curve and keeps mid-tone
contrast. Colour is carried by the ratio ``C_in / L_in``. Monotone in luminance.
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


def tonemap_sqrt(
    image: np.ndarray,
    *,
    exposure: float = 0.0,
    white: float | None = None,
    white_percentile: float = 99.0,
    saturation: float = 1.0,
    gamma: float = 1.0,
) -> np.ndarray:
    """Map luminance through ``sqrt(2^EV L / W)``.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    exposure : float
        Offset in stops applied before the square root.
    white, white_percentile
        White point in scene units, or the luminance percentile used instead.
    saturation : float
        Exponent on the colour ratio.
    gamma : float
        Extra display gamma; 1 by default (the square root is the encoding).

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    check_range("exposure", exposure, -64.0, 64.0)
    check_range("white_percentile", white_percentile, 0.0, 100.0)
    check_range("saturation", saturation, 0.0, 4.0)
    rgb = sanitize(image)
    lum = luminance(rgb)
    ref = check_positive("white", white) if white is not None else None
    if ref is None:
        ref = reference_white(lum, white_percentile)
    lum_rel = relative(lum, ref / 2.0 ** float(exposure))
    out = recolor(rgb, lum, np.sqrt(np.minimum(lum_rel, 1.0)), saturation)
    return encode(out, gamma)
