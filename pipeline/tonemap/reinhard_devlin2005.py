"""Photoreceptor S-curve: Reinhard & Devlin 2005.

E. Reinhard and K. Devlin, "Dynamic range reduction inspired by photoreceptor
physiology", IEEE TVCG 11(1), 2005. Each channel passes through the Naka-Rushton
response of a photoreceptor (their eq. 1, here with the exponent ``n`` kept general):

    V = I^n / (I^n + sigma^n)

evaluated as ``I / (I + sigma)`` for n = 1 and otherwise as the logistic
``1 / (1 + exp(-n (ln I - ln sigma)))``, so no power overflows. ``sigma`` is either
given (absolute scene units: ``V(sigma) = 1/2``) or set by adaptation (their eqs. 6-9):

    sigma = (f I_a)^m,           f = exp(-f')
    I_a   = a I_local + (1 - a) I_global                       (light adaptation a)
    I_local  = c I_rgb + (1 - c) L,   I_global = c mean(I_rgb) + (1 - c) L_av
    m     = 0.3 + 0.7 k^1.4,     k = (ln L_max - ln L_av) / (ln L_max - ln L_min)

with ``L_av`` the log-average luminance and ``c`` chromatic adaptation. ``L_max`` and
``L_min`` are the 99th and 1st luminance percentiles here (the paper's extrema let one hot
pixel change the whole image). The paper finally stretches V linearly from its minimum
and maximum to the display range; here (``normalize=True``, the default) from its 0.1th
and 99.9th percentiles, clipping. Without that step a bright scene in absolute units
(``sigma`` grows only as ``I_a^m``, m < 1) sits near V = 1 and shows white. With
``normalize=False`` V is shown as is (the golden values of the S-curve).

Monotone in each channel for a global adaptation (``a = 0``) or a fixed ``sigma``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit

from pipeline.tonemap.common import (
    TINY,
    check_positive,
    check_range,
    encode,
    log_average,
    luminance,
    robust_percentile,
    sample_mean,
    sanitize,
)


def naka_rushton(intensity: np.ndarray, sigma: np.ndarray | float, n: float) -> np.ndarray:
    """``I^n / (I^n + sigma^n)`` computed as a logistic in log space (float32).

    ``I = 0`` gives 0; ``I = sigma`` gives exactly 1/2.
    """
    s = np.maximum(sigma, np.float32(TINY))
    if n == 1.0:
        # I / (I + sigma): no overflow for I <= the float32 maximum, sigma > 0
        i = np.asarray(intensity, dtype=np.float32)
        return (i / (i + s)).astype(np.float32, copy=False)
    log_i = np.log(np.maximum(intensity, np.float32(TINY)), dtype=np.float32)
    v = expit(np.float32(n) * (log_i - np.log(s, dtype=np.float32))).astype(np.float32)
    v[intensity <= 0] = 0.0
    return v


def key_exponent(lum: np.ndarray, lum_av: float) -> float:
    """The contrast exponent ``m = 0.3 + 0.7 k^1.4`` (eq. 9) from the image key ``k``."""
    lo, hi = robust_percentile(lum, (1.0, 99.0))
    lo = max(float(lo), lum_av * 1e-12, TINY)
    hi = max(float(hi), lum_av)
    if hi <= lo * (1 + 1e-9):
        return 0.3
    k = (np.log(hi) - np.log(lum_av)) / (np.log(hi) - np.log(lo))
    return float(0.3 + 0.7 * np.clip(k, 0.0, 1.0) ** 1.4)


def adaptation_sigma(
    rgb: np.ndarray, *, f: float = 0.0, m: float | None = None, a: float = 0.0, c: float = 0.0
) -> np.ndarray:
    """Semi-saturation ``sigma = (exp(-f) I_a)^m`` per pixel and channel (eqs. 6-9).

    Returns an array broadcastable against ``rgb`` (``1 x 1 x 3`` when ``a = 0``).
    """
    lum = luminance(rgb)
    lum_av = log_average(lum)
    if m is None:
        m = key_exponent(lum, lum_av)
    channel_mean = sample_mean(rgb, axis_last=True)
    i_global = (c * channel_mean + (1 - c) * lum_av).astype(np.float32).reshape(1, 1, 3)
    if a > 0:
        i_local = c * rgb + (1 - c) * lum[..., None]
        i_a = (a * i_local + (1 - a) * i_global).astype(np.float32)
    else:
        i_a = i_global
    base = np.maximum(np.float32(np.exp(-f)) * i_a, np.float32(TINY))
    return np.exp(np.float32(m) * np.log(base, dtype=np.float32), dtype=np.float32)


def tonemap_photoreceptor(
    image: np.ndarray,
    *,
    sigma: float | None = None,
    n: float = 1.0,
    f: float = 0.0,
    m: float | None = None,
    a: float = 0.0,
    c: float = 0.0,
    normalize: bool = True,
    gamma: float | None = None,
) -> np.ndarray:
    """Photoreceptor response per channel.

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    sigma : float, optional
        Semi-saturation constant in scene units; when given, ``f, m, a, c`` are unused.
    n : float
        Naka-Rushton exponent (slope of the S-curve in log intensity); 1 in the paper.
    f : float
        Intensity ``f'`` in [-8, 8]; larger is darker (``f = exp(-f')``).
    m : float, optional
        Contrast in [0.3, 1]; default from the image key (eq. 9).
    a : float
        Light adaptation in [0, 1]: 0 global, 1 per pixel.
    c : float
        Chromatic adaptation in [0, 1]: 0 adapts to luminance, 1 to each channel.
    normalize : bool
        Stretch V from its 0.1th and 99.9th percentiles to [0, 1] (the paper's final
        step, with percentiles for the extrema).
    gamma : float, optional
        Output transfer (None: the sRGB curve; 1: V as is).

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    check_positive("n", n)
    if n > 16:
        check_range("n", n, 0.0, 16.0)
    check_range("f", f, -8.0, 8.0)
    check_range("a", a, 0.0, 1.0)
    check_range("c", c, 0.0, 1.0)
    if m is not None:
        check_range("m", m, 0.01, 1.0)
    rgb = sanitize(image)
    if sigma is not None:
        s: np.ndarray | float = check_positive("sigma", sigma)
    else:
        s = adaptation_sigma(rgb, f=f, m=m, a=a, c=c)
    v = naka_rushton(rgb, s, n)
    if normalize:
        lo, hi = (float(x) for x in robust_percentile(v, (0.1, 99.9)))
        if hi - lo > 1e-6:
            v = (v - np.float32(lo)) / np.float32(hi - lo)
    return encode(v, gamma)
