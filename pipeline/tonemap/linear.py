"""Linear tone mapping: exposure, clip, gamma.

The baseline every camera preview uses:

    D = clip(2^EV * I / W, 0, 1)^(1 / gamma)

(or the sRGB transfer curve of IEC 61966-2-1 in place of the power, ``gamma=None``) with
``W`` the white point (default: the 99th percentile of luminance, so hot pixels
clip instead of darkening the frame) and ``EV`` an exposure offset in stops.
Monotone: a brighter input channel never gives a darker output channel.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.tonemap.common import (
    TonemapParameterError,
    check_positive,
    check_range,
    encode,
    luminance,
    reference_white,
    relative,
    sanitize,
)


def tonemap_linear(
    image: np.ndarray,
    *,
    exposure: float = 0.0,
    gamma: float | None = 2.2,
    white: float | None = None,
    white_percentile: float = 99.0,
) -> np.ndarray:
    """Scale, clip and gamma-encode.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear values.
    exposure : float
        Offset in stops (EV) applied after the white point: +1 doubles brightness.
    gamma : float, optional
        Display gamma; the output is ``x^(1/gamma)``. 1 leaves it linear; None applies
        the sRGB curve instead (what a real-time viewer writes to an sRGB display).
    white : float, optional
        Scene value that maps to display 1 at ``exposure=0`` (absolute units).
    white_percentile : float
        Luminance percentile used as white when ``white`` is not given.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    if not math.isfinite(float(exposure)) or abs(float(exposure)) > 64:
        raise TonemapParameterError(f"exposure must be a finite EV in [-64, 64], got {exposure!r}")
    if gamma is not None:
        check_positive("gamma", gamma)
    check_range("white_percentile", white_percentile, 0.0, 100.0)
    rgb = sanitize(image)
    ref = check_positive("white", white) if white is not None else None
    if ref is None:
        ref = reference_white(luminance(rgb), white_percentile)
    rel = relative(rgb, ref / 2.0 ** float(exposure))
    return encode(rel, gamma)
