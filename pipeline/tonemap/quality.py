"""Tone-mapped image quality: TMQI, Yeganeh & Wang 2013.

H. Yeganeh and Z. Wang, "Objective quality assessment of tone-mapped images", IEEE
Transactions on Image Processing 22(2), 2013, with the constants and conventions of the
authors' reference MATLAB code (TMQI.m, version 1.0):

    Q = a S^alpha + (1 - a) N^beta,   a = 0.8012, alpha = 0.3046, beta = 0.7088   (eq. 9)

Structural fidelity S (eqs. 1-5) compares the HDR and LDR luminance at 5 scales, each a
2x2-mean downsampling of the one before, with an 11 x 11 Gaussian window (sigma 1.5,
'valid' region only):

    S_local = (2 s'_x s'_y + C1) / (s'_x^2 + s'_y^2 + C1) * (s_xy + C2) / (s_x s_y + C2)
    s'      = Phi((s - tau) / (tau / 3)),   tau = 128 / (1.4 CSF(f))
    CSF(f)  = 100 * 2.6 (0.0192 + 0.114 f) exp(-(0.114 f)^1.1)  (Mannos & Sakrison)
    S       = prod_l mean(S_local,l)^w_l,  w = (0.0448, 0.2856, 0.3001, 0.2363, 0.1333)

with ``f`` = 16, 8, 4, 2, 1 cycles/degree at the 5 scales, C1 = 0.01, C2 = 10. Statistical
naturalness N (eqs. 6-8) scores the LDR mean brightness ``m`` and the mean of 11 x 11 block
standard deviations ``d`` against natural-image statistics:

    N = P_m P_d / K,  P_m = Gaussian(m; 115.94, 27.99),  P_d = Beta(d / 64.29; 4.4, 10.1)

normalised so each factor is 1 at its mode. Luminance is the Y of the sRGB-to-XYZ matrix
applied to the values as given (the reference code does not linearise the LDR codes), the
LDR in 0..255 and the HDR stretched to 0..2^32-1 by its minimum and maximum, as in TMQI.m.

Deviations, all at the edges: non-finite HDR samples are replaced by the sanitising
policy of :mod:`common` first; a negative mean local fidelity (anti-correlated structure,
where MATLAB would return a complex number) counts as 0; blocks of the naturalness
statistic are zero-padded at the right and bottom edges as MATLAB's ``blkproc`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import betaln, ndtr

from pipeline.tonemap.common import TonemapInputError, sanitize

A, ALPHA, BETA = 0.8012, 0.3046, 0.7088
LEVEL_WEIGHTS = (0.0448, 0.2856, 0.3001, 0.2363, 0.1333)
C1, C2 = 0.01, 10.0
WINDOW = 11
MIN_SIZE = WINDOW * 2 ** (len(LEVEL_WEIGHTS) - 1)
_Y = np.array([0.2126, 0.7152, 0.0722])


@dataclass(frozen=True)
class TMQIScore:
    """TMQI result, every score in [0, 1], higher is better.

    ``q`` overall, ``s`` structural fidelity, ``n`` statistical naturalness, and the
    fidelity at each of the 5 scales in ``s_levels``.
    """

    q: float
    s: float
    n: float
    s_levels: tuple[float, ...]


def _gaussian_window(size: int = WINDOW, sigma: float = 1.5) -> np.ndarray:
    ax = np.arange(size) - (size - 1) / 2
    g = np.exp(-(ax**2) / (2 * sigma**2))
    win = np.outer(g, g)
    return win / win.sum()


def _filter_valid(img: np.ndarray, win: np.ndarray) -> np.ndarray:
    import cv2

    full = cv2.filter2D(img, cv2.CV_64F, win, borderType=cv2.BORDER_REFLECT)
    r = win.shape[0] // 2
    return full[r : img.shape[0] - r, r : img.shape[1] - r]


def csf(f: float) -> float:
    """Mannos-Sakrison contrast sensitivity at ``f`` cycles/degree (TMQI eq. 4 scale)."""
    return 100.0 * 2.6 * (0.0192 + 0.114 * f) * np.exp(-((0.114 * f) ** 1.1))


def local_fidelity(hdr_y: np.ndarray, ldr_y: np.ndarray, f: float) -> float:
    """Mean of the local structural fidelity map at one scale (eqs. 1-4)."""
    win = _gaussian_window()
    mu1 = _filter_valid(hdr_y, win)
    mu2 = _filter_valid(ldr_y, win)
    s1 = np.sqrt(np.maximum(_filter_valid(hdr_y * hdr_y, win) - mu1 * mu1, 0))
    s2 = np.sqrt(np.maximum(_filter_valid(ldr_y * ldr_y, win) - mu2 * mu2, 0))
    s12 = _filter_valid(hdr_y * ldr_y, win) - mu1 * mu2
    tau = 128.0 / (1.4 * csf(f))
    s1p = ndtr((s1 - tau) / (tau / 3))
    s2p = ndtr((s2 - tau) / (tau / 3))
    smap = (2 * s1p * s2p + C1) / (s1p**2 + s2p**2 + C1) * (s12 + C2) / (s1 * s2 + C2)
    return float(np.mean(smap))


def _halve(img: np.ndarray) -> np.ndarray:
    # MATLAB: imfilter(ones(2)/4, 'symmetric', 'same') then (1:2:end, 1:2:end)
    if img.shape[0] % 2:
        img = np.concatenate([img, img[-1:]], axis=0)
    if img.shape[1] % 2:
        img = np.concatenate([img, img[:, -1:]], axis=1)
    return 0.25 * (img[0::2, 0::2] + img[1::2, 0::2] + img[0::2, 1::2] + img[1::2, 1::2])


def structural_fidelity(hdr_y: np.ndarray, ldr_y: np.ndarray) -> tuple[float, tuple[float, ...]]:
    """``S`` and its per-scale values (eq. 5).

    Inputs are luminance planes: HDR stretched to 0..2^32-1, LDR in 0..255.
    """
    f = 32.0
    levels = []
    h, l_ = hdr_y, ldr_y
    for _ in LEVEL_WEIGHTS:
        f /= 2
        levels.append(max(local_fidelity(h, l_, f), 0.0))
        h, l_ = _halve(h), _halve(l_)
    s = float(np.prod(np.power(levels, LEVEL_WEIGHTS)))
    return s, tuple(levels)


def _beta_pdf(x: float, a: float, b: float) -> float:
    if not 0 < x < 1:
        return 0.0
    return float(np.exp((a - 1) * np.log(x) + (b - 1) * np.log1p(-x) - betaln(a, b)))


def statistical_naturalness(ldr_y: np.ndarray) -> float:
    """``N`` (eqs. 6-8) from LDR luminance in 0..255."""
    h, w = ldr_y.shape
    ph, pw = -h % WINDOW, -w % WINDOW
    padded = np.pad(ldr_y, ((0, ph), (0, pw)))
    blocks = padded.reshape(padded.shape[0] // WINDOW, WINDOW, padded.shape[1] // WINDOW, WINDOW)
    block_std = blocks.std(axis=(1, 3), ddof=1)
    per_pixel = np.repeat(np.repeat(block_std, WINDOW, axis=0), WINDOW, axis=1)[:h, :w]
    d = float(per_pixel.mean())
    m = float(ldr_y.mean())
    a, b = 4.4, 10.1
    mode = (a - 1) / (a + b - 2)
    p_d = _beta_pdf(d / 64.29, a, b) / _beta_pdf(mode, a, b)
    p_m = float(np.exp(-0.5 * ((m - 115.94) / 27.99) ** 2))
    return p_m * p_d


def tmqi(hdr: np.ndarray, ldr: np.ndarray) -> TMQIScore:
    """Score a tone-mapped image against its HDR source.

    Parameters
    ----------
    hdr : ndarray, (H, W) or (H, W, 3)
        Scene-linear radiance.
    ldr : ndarray, same H x W
        The tone-mapped image: uint8 codes, or floats in [0, 1] (taken as code / 255).

    Returns
    -------
    TMQIScore

    Raises
    ------
    TonemapInputError
        If the shapes differ or the image is smaller than 176 px on a side (5 scales of
        an 11-pixel window).
    """
    ldr_arr = np.asarray(ldr)
    scale = 1.0 if ldr_arr.dtype.kind in "ui" else 255.0
    if ldr_arr.dtype.kind in "ui" and ldr_arr.dtype != np.uint8:
        scale = 255.0 / np.iinfo(ldr_arr.dtype).max
    ldr_rgb = sanitize(ldr_arr).astype(np.float64) * scale
    hdr_rgb = sanitize(hdr).astype(np.float64)
    if hdr_rgb.shape != ldr_rgb.shape:
        raise TonemapInputError(
            f"HDR {hdr_rgb.shape[:2]} and tone-mapped {ldr_rgb.shape[:2]} differ in size"
        )
    if min(hdr_rgb.shape[:2]) < MIN_SIZE:
        raise TonemapInputError(
            f"TMQI needs at least {MIN_SIZE} x {MIN_SIZE} pixels, got {hdr_rgb.shape[:2]}"
        )
    hdr_y = hdr_rgb @ _Y
    ldr_y = np.clip(ldr_rgb, 0, 255) @ _Y
    lo, hi = float(hdr_y.min()), float(hdr_y.max())
    hdr_y = (hdr_y - lo) * np.round((2.0**32 - 1) / (hi - lo)) if hi > lo else hdr_y * 0
    s, levels = structural_fidelity(hdr_y, ldr_y)
    n = statistical_naturalness(ldr_y)
    q = A * s**ALPHA + (1 - A) * n**BETA
    return TMQIScore(q=float(q), s=s, n=n, s_levels=levels)
