"""Exposure fusion: Mertens, Kautz & Van Reeth 2007.

T. Mertens, J. Kautz, F. Van Reeth, "Exposure fusion", Pacific Graphics 2007. The LDR
frames of a bracket are blended directly, with no HDR radiance in between. Per frame k
and pixel (section 3.1):

    C = |laplacian(grey)|                              contrast
    S = std(R, G, B)                                   saturation
    E = prod_c exp(-(I_c - 0.5)^2 / (2 sigma^2))       well-exposedness, sigma = 0.2
    W_k = C^w_C S^w_S E^w_E,     W_k <- W_k / sum_k W_k

and the blend is made per level of a Laplacian pyramid of each frame with a Gaussian
pyramid of its weight (section 3.2, Burt & Adelson 1983):

    L{R}_l = sum_k G{W_k}_l L{I_k}_l,   R = collapse(L{R})

This is our own pyramid (OpenCV ``pyrDown``/``pyrUp`` for the 5-tap Burt kernel) rather
than a wrapper of ``cv2.createMergeMertens``: the weights stay visible and testable, frames
can be uint8 or float, and the pyramid is built one frame at a time so memory grows with
one frame, not the whole bracket. OpenCV's version is the peer in the tests and bench.

For an HDR input, :func:`tonemap_mertens` first renders a virtual bracket
(:func:`virtual_bracket`): sRGB-encoded 8-bit exposures 2 EV apart spanning the image's
1st-99.9th luminance percentiles, as a camera would have shot them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from pipeline.tonemap.common import (
    TonemapInputError,
    TonemapParameterError,
    check_positive,
    check_range,
    linear_to_srgb8,
    luminance,
    reference_white,
    relative,
    robust_percentile,
    sanitize,
)

_WEIGHT_EPS = 1e-12
_UNIT_LUT = np.arange(256, dtype=np.float32) / np.float32(255)


def as_unit_frame(frame: np.ndarray) -> np.ndarray:
    """An LDR frame as float32 ``H x W x 3`` in [0, 1] (uint8/uint16 by code range)."""
    arr = np.asarray(frame)
    if arr.dtype == np.uint8 and arr.ndim == 3 and arr.shape[2] == 3:
        return _UNIT_LUT[arr]  # codes are always finite: no sanitising pass needed
    if arr.dtype.kind in "ui":
        arr = arr.astype(np.float32) / np.float32(np.iinfo(arr.dtype).max)
    out = sanitize(arr)
    return np.clip(out, 0.0, 1.0, out=out)


def frame_weight(
    frame: np.ndarray,
    *,
    contrast_weight: float = 1.0,
    saturation_weight: float = 1.0,
    exposure_weight: float = 1.0,
    sigma: float = 0.2,
) -> np.ndarray:
    """``W = C^w_C S^w_S E^w_E`` of one frame in [0, 1] (section 3.1), ``H x W`` float32."""
    import cv2

    r, g, b = cv2.split(np.ascontiguousarray(frame, dtype=np.float32))
    grey = (r + g + b) * np.float32(1 / 3)
    contrast = np.abs(cv2.Laplacian(grey, cv2.CV_32F, ksize=1, borderType=cv2.BORDER_REFLECT))
    # population standard deviation of the three channels
    saturation = np.sqrt(((r - grey) ** 2 + (g - grey) ** 2 + (b - grey) ** 2) * np.float32(1 / 3))
    spread = (r - 0.5) ** 2 + (g - 0.5) ** 2 + (b - 0.5) ** 2
    exposure = np.exp(spread * np.float32(-1 / (2 * sigma * sigma)))
    w = np.ones(grey.shape, dtype=np.float32)
    for term, power in (
        (contrast, contrast_weight),
        (saturation, saturation_weight),
        (exposure, exposure_weight),
    ):
        if power != 0:
            w *= np.power(term, np.float32(power), dtype=np.float32)
    return w


def pyramid_levels(h: int, w: int, levels: int | None = None) -> int:
    """Levels so the coarsest one is at least 1 px: ``floor(log2 min(H, W)) + 1``."""
    most = math.floor(math.log2(max(1, min(h, w)))) + 1
    return most if levels is None else max(1, min(int(levels), most))


def gaussian_pyramid(image: np.ndarray, levels: int) -> list[np.ndarray]:
    """Burt-Adelson Gaussian pyramid (OpenCV's 5-tap kernel), finest first."""
    import cv2

    pyr = [np.ascontiguousarray(image, dtype=np.float32)]
    for _ in range(levels - 1):
        pyr.append(cv2.pyrDown(pyr[-1], borderType=cv2.BORDER_REFLECT101))
    return pyr


def laplacian_pyramid(image: np.ndarray, levels: int) -> list[np.ndarray]:
    """Band-pass pyramid: ``G_l - expand(G_{l+1})``; the last level is the residual."""
    import cv2

    gauss = gaussian_pyramid(image, levels)
    out = []
    for fine, coarse in itertools.pairwise(gauss):
        up = cv2.pyrUp(coarse, dstsize=(fine.shape[1], fine.shape[0]))
        out.append(fine - up.reshape(fine.shape))
    out.append(gauss[-1])
    return out


def collapse(pyramid: list[np.ndarray]) -> np.ndarray:
    """Inverse of :func:`laplacian_pyramid`."""
    import cv2

    img = pyramid[-1]
    for band in reversed(pyramid[:-1]):
        img = cv2.pyrUp(img, dstsize=(band.shape[1], band.shape[0])).reshape(band.shape) + band
    return img


def fuse(
    frames: Sequence[np.ndarray],
    *,
    contrast_weight: float = 1.0,
    saturation_weight: float = 1.0,
    exposure_weight: float = 1.0,
    sigma: float = 0.2,
    levels: int | None = None,
) -> np.ndarray:
    """Fuse LDR frames of one scene into one display image (Mertens et al. 2007).

    Parameters
    ----------
    frames : sequence of ndarray, each (H, W[, 3])
        The bracket, all the same shape: uint8/uint16 codes or floats in [0, 1],
        display-encoded (as the camera wrote them). Order does not matter.
    contrast_weight, saturation_weight, exposure_weight : float
        Exponents ``w_C, w_S, w_E`` (1 in the paper).
    sigma : float
        Width of the well-exposedness Gaussian (0.2 in the paper).
    levels : int, optional
        Pyramid depth; default down to a 1-pixel level.

    Returns
    -------
    ndarray, float32, (H, W, 3), in [0, 1]
    """
    if len(frames) == 0:
        raise TonemapInputError("exposure fusion needs at least one frame")
    for name, value in (
        ("contrast_weight", contrast_weight),
        ("saturation_weight", saturation_weight),
        ("exposure_weight", exposure_weight),
    ):
        check_range(name, value, 0.0, 16.0)
    check_positive("sigma", sigma)
    shape = np.asarray(frames[0]).shape[:2]
    for k, f in enumerate(frames):
        if np.asarray(f).shape[:2] != shape:
            raise TonemapInputError(
                f"frame {k} is {np.asarray(f).shape[:2]}, frame 0 is {shape}: fusion needs "
                "aligned frames of one size"
            )
    params = dict(
        contrast_weight=contrast_weight,
        saturation_weight=saturation_weight,
        exposure_weight=exposure_weight,
        sigma=sigma,
    )
    weights = [frame_weight(as_unit_frame(f), **params) for f in frames]
    total = np.sum(weights, axis=0, dtype=np.float32) + np.float32(_WEIGHT_EPS * len(frames))
    n = pyramid_levels(*shape, levels)
    blended: list[np.ndarray] | None = None
    for f, w in zip(frames, weights, strict=True):
        np.add(w, np.float32(_WEIGHT_EPS), out=w)
        np.divide(w, total, out=w)
        gw = gaussian_pyramid(w, n)
        lp = laplacian_pyramid(as_unit_frame(f), n)
        for g, band in zip(gw, lp, strict=True):
            np.multiply(band, g[..., None], out=band)
        if blended is None:
            blended = lp
        else:
            for acc, band in zip(blended, lp, strict=True):
                np.add(acc, band, out=acc)
    assert blended is not None
    return np.clip(collapse(blended), 0.0, 1.0).astype(np.float32)


def virtual_bracket(
    image: np.ndarray, *, step_ev: float = 2.0, max_frames: int = 8, headroom_ev: float = 1.0
) -> list[np.ndarray]:
    """Render an HDR image as the 8-bit sRGB bracket a camera would shoot.

    The darkest frame puts the 99.9th percentile of the brightest channel ``headroom_ev``
    stops below white (so the highlights have a well-exposed frame of their own); the
    others are ``step_ev`` stops brighter each until the 1st luminance percentile reaches
    a quarter of white (at most ``max_frames``; the step widens to fit).
    """
    check_positive("step_ev", step_ev)
    check_range("max_frames", max_frames, 1, 64)
    check_range("headroom_ev", headroom_ev, 0.0, 16.0)
    rgb = sanitize(image)
    brightest = rgb.max(axis=2)  # a channel clips before the luminance does
    white = reference_white(brightest, 99.9)
    dark = max(float(robust_percentile(luminance(rgb), 1.0)), white * 2.0**-40)
    # from the highlights below white to the dark pixels at a quarter of white
    span = max(0.0, math.log2(white / max(dark, 1e-300)) - 2.0 + headroom_ev)
    count = min(int(max_frames), math.ceil(span / step_ev) + 1)
    step = span / (count - 1) if count > 1 else 0.0
    rel = relative(rgb, white)
    return [
        linear_to_srgb8(rel * np.float32(2.0 ** (k * step - headroom_ev))) for k in range(count)
    ]


def tonemap_mertens(
    image: np.ndarray,
    *,
    step_ev: float = 2.0,
    max_frames: int = 8,
    headroom_ev: float = 1.0,
    contrast_weight: float = 1.0,
    saturation_weight: float = 1.0,
    exposure_weight: float = 1.0,
    sigma: float = 0.2,
) -> np.ndarray:
    """Exposure fusion of the :func:`virtual_bracket` of an HDR image.

    To fuse a real bracket, call :func:`fuse` on its frames.
    """
    if not isinstance(max_frames, int | np.integer):
        raise TonemapParameterError(f"max_frames must be an integer, got {max_frames!r}")
    frames = virtual_bracket(
        image, step_ev=step_ev, max_frames=int(max_frames), headroom_ev=headroom_ev
    )
    return fuse(
        frames,
        contrast_weight=contrast_weight,
        saturation_weight=saturation_weight,
        exposure_weight=exposure_weight,
        sigma=sigma,
    )
