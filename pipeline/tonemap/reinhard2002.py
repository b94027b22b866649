"""Photographic tone reproduction: Reinhard, Stark, Shirley & Ferwerda 2002.

E. Reinhard, M. Stark, P. Shirley, J. Ferwerda, "Photographic tone reproduction for
digital images", ACM TOG 21(3) (SIGGRAPH 2002). On world luminance ``L_w``:

    L_av = exp(mean(log(delta + L_w)))                              (eq. 1)
    L    = (a / L_av) L_w           key a, 0.18 by default           (eq. 2)
    L_d  = L (1 + L / L_white^2) / (1 + L)     global operator       (eq. 4)

``L_white`` (the smallest luminance mapped to white) defaults to the 99.9th percentile of
``L`` instead of its maximum. The local operator dodges and burns with a scale space of
centre-surround Gaussian differences (eqs. 5-9):

    R_i(x, y, s) = exp(-(x^2 + y^2) / (alpha_i s)^2) / (pi (alpha_i s)^2)
    V_i(s)       = L * R_i(s),       alpha_1 = 1 / (2 sqrt 2), alpha_2 = 1.6 alpha_1
    V(s)         = (V_1(s) - V_2(s)) / (2^phi a / s^2 + V_1(s))
    s_m          = the largest s (of s_j = 1.6^j) with |V(s_j)| < eps for all s_j <= s
    L_d          = L / (1 + V_1(s_m))

``R_i`` is a Gaussian of standard deviation ``alpha_i s / sqrt 2``; since ``alpha_2 = 1.6
alpha_1`` and the scales grow by 1.6, ``V_2(s_j) = V_1(s_{j+1})``, so ``n`` scales cost
``n + 1`` blurs. Colour: ``C_d = (C_w / L_w)^saturation L_d``, then the sRGB curve.

The global operator is monotone in luminance (``dL_d/dL > 0``); the local one is not.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.tonemap.common import (
    check_positive,
    check_range,
    encode,
    gaussian_blur,
    log_average,
    luminance,
    recolor,
    relative,
    robust_percentile,
    sanitize,
)

ALPHA_1 = 1.0 / (2.0 * math.sqrt(2.0))
ALPHA_2 = 1.6 * ALPHA_1


def scaled_luminance(lum: np.ndarray, key: float, lum_av: float | None = None) -> np.ndarray:
    """``L = a L_w / L_av`` (eqs. 1-2), clamped so later squares stay finite.

    ``lum_av`` is ``L_av`` when the caller fixes it; None computes eq. 1 on ``lum``.
    """
    av = log_average(lum) if lum_av is None else lum_av
    return relative(lum, av / key)


def white_point(scaled: np.ndarray, percentile: float) -> float:
    """``L_white``: the ``percentile`` of scaled luminance (at least 1e-6)."""
    return max(float(robust_percentile(scaled, percentile)), 1e-6)


def global_curve(scaled: np.ndarray, l_white: float) -> np.ndarray:
    """``L (1 + L / L_white^2) / (1 + L)`` (eq. 4)."""
    w2 = np.float32(l_white) ** 2
    return (scaled * (1 + scaled / w2) / (1 + scaled)).astype(np.float32)


def local_adaptation(
    scaled: np.ndarray, *, key: float, phi: float, eps: float, num_scales: int
) -> np.ndarray:
    """``V_1(x, y, s_m)``: the surround at each pixel's largest uniform scale (eqs. 5-8)."""
    blur_next = gaussian_blur(scaled, ALPHA_1 / math.sqrt(2.0))  # V_1 at s_0 = 1
    chosen = blur_next.copy()
    active = np.ones(scaled.shape, dtype=bool)
    for j in range(num_scales):
        s = 1.6**j
        v1 = blur_next
        blur_next = gaussian_blur(scaled, ALPHA_1 * 1.6 ** (j + 1) / math.sqrt(2.0))
        v = (v1 - blur_next) / (np.float32(2.0**phi * key / (s * s)) + v1)
        active &= np.abs(v) < eps
        chosen[active] = v1[active]
    return chosen


def tonemap_reinhard_global(
    image: np.ndarray,
    *,
    key: float = 0.18,
    white_percentile: float = 99.9,
    l_white: float | None = None,
    log_average: float | None = None,
    saturation: float = 1.0,
    gamma: float | None = None,
) -> np.ndarray:
    """Global photographic operator (eqs. 1, 2, 4).

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    key : float
        Key value ``a`` (0.18 normal, 0.09 low key, 0.36-0.72 high key).
    white_percentile : float
        Percentile of scaled luminance used as ``L_white`` when it is not given.
    l_white : float, optional
        ``L_white`` in scaled units (multiples of ``a``-scaled luminance).
    log_average : float, optional
        ``L_av`` of eq. 1 in scene units, when the adaptation is fixed by the caller (one
        adaptation for every frame of a walk-through or a video, so the image does not
        pump as the view changes); None computes it from ``image``.
    saturation : float
        Exponent on the colour ratio.
    gamma : float, optional
        Output transfer (None: sRGB curve).

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    check_positive("key", key)
    check_range("white_percentile", white_percentile, 0.0, 100.0)
    check_range("saturation", saturation, 0.0, 4.0)
    lum_av = check_positive("log_average", log_average) if log_average is not None else None
    rgb = sanitize(image)
    lum = luminance(rgb)
    scaled = scaled_luminance(lum, key, lum_av)
    lw = check_positive("l_white", l_white) if l_white is not None else None
    if lw is None:
        lw = white_point(scaled, white_percentile)
    return encode(recolor(rgb, lum, global_curve(scaled, lw), saturation), gamma)


def tonemap_reinhard_local(
    image: np.ndarray,
    *,
    key: float = 0.18,
    phi: float = 8.0,
    eps: float = 0.05,
    num_scales: int = 8,
    saturation: float = 1.0,
    gamma: float | None = None,
) -> np.ndarray:
    """Local photographic operator, dodging and burning (eqs. 1, 2, 5-9).

    Parameters
    ----------
    image : ndarray, (H, W[, C])
        Scene-linear radiance (any shape :func:`~pipeline.tonemap.common.sanitize` takes).
    key : float
        Key value ``a``.
    phi : float
        Sharpening parameter (8 in the paper).
    eps : float
        Threshold on the normalised centre-surround difference (0.05 in the paper).
    num_scales : int
        Number of scales ``s_j = 1.6^j``, j = 0..n-1 (8 in the paper: up to ~43 px).
    saturation, gamma
        As in :func:`tonemap_reinhard_global`.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    check_positive("key", key)
    check_range("phi", phi, 0.0, 32.0)
    check_positive("eps", eps)
    check_range("num_scales", num_scales, 1, 16)
    check_range("saturation", saturation, 0.0, 4.0)
    rgb = sanitize(image)
    lum = luminance(rgb)
    scaled = scaled_luminance(lum, key)
    v1 = local_adaptation(scaled, key=key, phi=phi, eps=eps, num_scales=int(num_scales))
    out_lum = (scaled / (1 + v1)).astype(np.float32)
    return encode(recolor(rgb, lum, out_lum, saturation), gamma)
