"""All-in-focus image and depth map from a focal stack (depth from focus).

Focus measure: the sum-modified-Laplacian of Nayar & Nakagawa (1994, "Shape from
Focus", IEEE PAMI 16(8)): ``ML = |2I - I(x-1) - I(x+1)| + |2I - I(y-1) -
I(y+1)|`` summed over a ``(2 radius + 1)^2`` window, computed on log luminance so a
bright region does not outvote a dark one in an HDR stack. The best image index per
pixel is refined by the three-point Gaussian fit of the same paper: a
parabola through ``ln F`` at the peak and its two neighbours.

Confidence per pixel, in [0, 1]: ``(F_max - F_median) / (F_max + floor)`` over the stack,
where ``floor`` is a contrast floor in log-luminance units (default 0.002, i.e. 0.2 %
local contrast): 0 where nothing changes with focus (untextured, black or saturated
regions, whose focus measure is numerical noise), times the coverage of the chosen
image (0 where every view sampled outside its frame). Pixels whose best alpha
is ``<= 0`` (at or beyond infinity) get depth 0 mm and confidence 0 in the metric map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.lightfield.errors import LightFieldOptionError
from pipeline.lightfield.refocus import FocalStack

#: focus-measure name -> function (log-luminance stack (D, H, W), radius) -> (D, H, W)
FOCUS_MEASURES: dict[str, object] = {}


def sum_modified_laplacian(stack: np.ndarray, radius: int) -> np.ndarray:
    """Sum-modified-Laplacian (Nayar & Nakagawa 1994) of each image.

    Parameters
    ----------
    stack : ndarray, shape (D, H, W)
        One channel per image (log luminance).
    radius : int
        Half-width of the summing window (pixels).
    """
    from scipy.ndimage import uniform_filter

    s = np.pad(stack, ((0, 0), (1, 1), (1, 1)), mode="edge")
    c = s[:, 1:-1, 1:-1]
    ml = np.abs(2 * c - s[:, 1:-1, :-2] - s[:, 1:-1, 2:])
    ml += np.abs(2 * c - s[:, :-2, 1:-1] - s[:, 2:, 1:-1])
    size = (1, 2 * radius + 1, 2 * radius + 1)
    return uniform_filter(ml, size=size, mode="nearest").astype(np.float32)


FOCUS_MEASURES["sml"] = sum_modified_laplacian


@dataclass
class DepthFromFocus:
    """What depth from focus recovers.

    Attributes
    ----------
    all_in_focus : ndarray, float32, shape (H, W, C)
        Per pixel, the stack image that is sharpest there.
    alpha : ndarray, float32, shape (H, W)
        Refocus parameter in focus, refined between stack images.
    depth_mm : ndarray or None, float32, shape (H, W)
        Metric depth (mm) when the stack has geometry; 0 where alpha <= 0.
    confidence : ndarray, float32, shape (H, W)
        In [0, 1]; see the module docstring.
    index : ndarray, int, shape (H, W)
        Stack image chosen per pixel.
    """

    all_in_focus: np.ndarray
    alpha: np.ndarray
    depth_mm: np.ndarray | None
    confidence: np.ndarray
    index: np.ndarray


def depth_from_focus(
    stack: FocalStack, *, radius: int = 4, measure: str = "sml", floor: float = 2e-3
) -> DepthFromFocus:
    """All-in-focus image, depth map and confidence from a focal stack.

    Parameters
    ----------
    stack : FocalStack
        At least three depths, sorted by alpha.
    radius : int
        Focus-measure window half-width (pixels).
    measure : {"sml"}
        Focus measure.
    floor : float
        Contrast floor of the confidence (log-luminance units, see the module docstring).

    Raises
    ------
    LightFieldOptionError
        Fewer than 3 images, unsorted alphas, bad radius or measure.
    """
    images, alphas = stack.images, np.asarray(stack.alphas, dtype=np.float64)
    if len(alphas) < 3:
        raise LightFieldOptionError("depth from focus needs a stack of at least 3 depths")
    if np.any(np.diff(alphas) <= 0):
        raise LightFieldOptionError("the focal stack's alphas must be strictly increasing")
    if not (np.isfinite(floor) and floor > 0):
        raise LightFieldOptionError(f"floor must be a positive number, got {floor!r}")
    if radius < 1:
        raise LightFieldOptionError(f"radius must be >= 1, got {radius}")
    if measure not in FOCUS_MEASURES:
        raise LightFieldOptionError(
            f"unknown focus measure {measure!r}; have {list(FOCUS_MEASURES)}"
        )
    lum = images.mean(axis=-1)
    eps = np.float32(1e-2 * max(float(lum.mean()), 1e-12))
    np.maximum(lum, 0.0, out=lum)
    lum += eps
    np.log(lum, out=lum)
    fm = FOCUS_MEASURES[measure](lum, radius)  # type: ignore[operator]
    del lum
    depths = fm.shape[0]
    best = np.argmax(fm, axis=0)
    fmax = np.take_along_axis(fm, best[None], axis=0)[0].astype(np.float64)
    fmed = np.median(fm, axis=0).astype(np.float64)
    tiny = 1e-6
    conf = (fmax - fmed) / (fmax + floor)
    # three-point Gaussian fit on ln F around the peak (Nayar & Nakagawa 1994)
    m = np.clip(best, 1, depths - 2)
    lf_ = np.log(np.maximum(fm, tiny).astype(np.float64))
    l0 = np.take_along_axis(lf_, (m - 1)[None], axis=0)[0]
    l1 = np.take_along_axis(lf_, m[None], axis=0)[0]
    l2 = np.take_along_axis(lf_, (m + 1)[None], axis=0)[0]
    curv = l0 - 2 * l1 + l2
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(curv < 0, 0.5 * (l0 - l2) / curv, 0.0)
    interior = (best >= 1) & (best <= depths - 2)
    delta = np.where(interior, np.clip(delta, -0.5, 0.5), 0.0)
    pos = best + delta
    alpha = np.interp(pos, np.arange(depths), alphas)
    coverage = np.take_along_axis(stack.confidence, best[None], axis=0)[0]
    conf = np.clip(conf * coverage, 0.0, 1.0)
    aif = np.take_along_axis(images, best[None, :, :, None], axis=0)[0]
    depth = None
    if stack.depths_mm is not None:
        da = np.asarray(stack.depths_mm, dtype=np.float64)
        with np.errstate(divide="ignore"):
            # depth = f_px / alpha; recover f_px from any finite entry of the stack
            finite = np.isfinite(da) & (alphas > 0)
            if finite.any():
                fpx = float(np.median(da[finite] * alphas[finite]))
                depth = np.where(alpha > 0, fpx / np.where(alpha > 0, alpha, 1.0), 0.0)
                conf = np.where(alpha > 0, conf, 0.0)
                depth = depth.astype(np.float32)
    return DepthFromFocus(
        all_in_focus=np.ascontiguousarray(aif, dtype=np.float32),
        alpha=alpha.astype(np.float32),
        depth_mm=depth,
        confidence=conf.astype(np.float32),
        index=best,
    )


__all__ = ["FOCUS_MEASURES", "DepthFromFocus", "depth_from_focus", "sum_modified_laplacian"]
