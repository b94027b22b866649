"""Refocus, synthetic aperture and focal stacks: the one entry point with a method choice.

``refocus(lf, alpha=...)`` or ``refocus(lf, depth_mm=...)`` gives one image;
``focal_stack(lf, n=32)`` gives many. Two methods compute the same thing,
``E_alpha(p) = sum_v w_v L_v(p - alpha d_v)`` (Isaksen et al. 2000):

``"shift-add"``
    image-domain B-spline shifts (:mod:`pipeline.lightfield.shift_add`); cheap for a
    few depths, memory of two images per depth.
``"fourier-slice"``
    Ng (2005) slices of the 4D spectrum (:mod:`pipeline.lightfield.fourier_slice`); one
    FFT per view then every depth from one matrix product per frequency block; exact
    band-limited interpolation.

``method="auto"`` takes shift-add for fewer than :data:`FOURIER_MIN_DEPTHS` depths and
Fourier slices otherwise; the result records which ran (``result.method``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.lightfield._geometry import coverage, plan_views
from pipeline.lightfield.container import LightField
from pipeline.lightfield.errors import LightFieldOptionError
from pipeline.lightfield.fourier_slice import fourier_slice_stack
from pipeline.lightfield.shift_add import shift_add_stack

#: method name -> stack function (views, offsets, weights, alphas) -> (D, H, W, C)
METHODS: dict[str, Callable[..., np.ndarray]] = {
    "shift-add": shift_add_stack,
    "fourier-slice": fourier_slice_stack,
}

#: ``method="auto"`` uses Fourier slices from this many depths up. Fourier slices pay
#: one FFT per view and channel up front, then little per depth; shift-add pays a
#: prefilter per view, then views x taps image passes per depth. On 17 x 17 views
#: (bench/lightfield.py, a loaded 2-core machine) shift-add won at 1-4 depths and Fourier
#: slices at 32; the crossover lies between.
FOURIER_MIN_DEPTHS = 8


@dataclass
class FocalStack:
    """Refocused images at several depths.

    Attributes
    ----------
    images : ndarray, float32, shape (D, H, W, C)
        Linear radiance, one image per alpha.
    alphas : ndarray, float64, shape (D,)
        Refocus parameters (pixels per position unit), as asked.
    depths_mm : ndarray or None, shape (D,)
        Metric depth in focus per image when the geometry is known (``inf`` for
        ``alpha <= 0``).
    confidence : ndarray, float32, shape (D, H, W)
        Fraction of the aperture weight sampled inside its view (1 = no extrapolated
        border samples).
    method : str
        The method that ran.
    weights : ndarray, shape (rows, cols)
        The synthetic-aperture weights used.
    """

    images: np.ndarray
    alphas: np.ndarray
    depths_mm: np.ndarray | None
    confidence: np.ndarray
    method: str
    weights: np.ndarray

    def __len__(self) -> int:
        return int(self.images.shape[0])


@dataclass
class Refocused:
    """One refocused image (see :class:`FocalStack` for the fields)."""

    image: np.ndarray
    alpha: float
    depth_mm: float | None
    confidence: np.ndarray
    method: str
    weights: np.ndarray


def choose_method(n_depths: int, method: str = "auto") -> str:
    """The method that runs for ``n_depths`` depths under ``method``."""
    if method == "auto":
        return "fourier-slice" if n_depths >= FOURIER_MIN_DEPTHS else "shift-add"
    if method not in METHODS:
        raise LightFieldOptionError(
            f"unknown refocus method {method!r}; use 'auto' or one of {list(METHODS)}"
        )
    return method


def _alphas(
    lf: LightField,
    alphas: np.ndarray | list[float] | float | None,
    depths_mm: np.ndarray | list[float] | float | None,
) -> np.ndarray:
    if (alphas is None) == (depths_mm is None):
        raise LightFieldOptionError("give exactly one of alpha(s) or depth(s) in mm")
    if depths_mm is not None:
        return np.atleast_1d(lf.alpha_for_depth(np.asarray(depths_mm, dtype=np.float64)))
    a = np.atleast_1d(np.asarray(alphas, dtype=np.float64)).ravel()
    if a.size == 0 or not np.isfinite(a).all():
        raise LightFieldOptionError(f"alphas must be finite numbers, got {a}")
    return a


def focal_stack(
    lf: LightField,
    *,
    alphas: np.ndarray | list[float] | None = None,
    depths_mm: np.ndarray | list[float] | None = None,
    n: int | None = None,
    alpha_range: tuple[float, float] | None = None,
    depth_range_mm: tuple[float, float] | None = None,
    aperture: float | np.ndarray | None = None,
    method: str = "auto",
    order: int = 3,
) -> FocalStack:
    """Refocus ``lf`` at several depths.

    Give the depths one way: ``alphas``; ``depths_mm``; ``n`` with ``alpha_range``
    (uniform in alpha); ``n`` with ``depth_range_mm`` (uniform in alpha between the two
    depths, i.e. uniform in disparity); or ``n`` alone, which estimates the alpha range
    from the views (:func:`estimate_alpha_range`).

    Parameters
    ----------
    lf : LightField
        The views and their positions.
    alphas, depths_mm : array-like, optional
        Explicit refocus parameters (pixels per position unit) or depths (mm).
    n : int, optional
        Number of depths, with ``alpha_range`` / ``depth_range_mm`` or estimated.
    alpha_range, depth_range_mm : (float, float), optional
        Range of the ``n`` depths.
    aperture : float or ndarray, optional
        Synthetic aperture: a radius in position units, or a (rows, cols) mask/weights.
    method : {"auto", "shift-add", "fourier-slice"}
        See the module docstring.
    order : {3, 5}
        B-spline order of ``"shift-add"``.

    Raises
    ------
    LightFieldOptionError
        For contradictory or impossible options.
    """
    if n is not None:
        if alphas is not None or depths_mm is not None:
            raise LightFieldOptionError("give n with a range, or explicit alphas/depths")
        if int(n) < 1:
            raise LightFieldOptionError(f"n must be >= 1, got {n}")
        if depth_range_mm is not None:
            lo, hi = (float(v) for v in lf.alpha_for_depth(np.asarray(depth_range_mm)))
        elif alpha_range is not None:
            lo, hi = float(alpha_range[0]), float(alpha_range[1])
        else:
            lo, hi = estimate_alpha_range(lf)
        a = np.linspace(min(lo, hi), max(lo, hi), int(n))
    else:
        a = _alphas(lf, alphas, depths_mm)
    weights = lf.aperture_weights(aperture)
    name = choose_method(a.size, method)
    offsets = lf.offsets
    if name == "shift-add":
        images = shift_add_stack(lf.views, offsets, weights, a, order=order)
    else:
        images = METHODS[name](lf.views, offsets, weights, a)
    h, w, _ = lf.image_shape
    conf = coverage(plan_views(offsets, weights, a), h, w)
    return FocalStack(
        images=images,
        alphas=a,
        depths_mm=lf.depth_for_alpha(a),
        confidence=conf,
        method=name,
        weights=weights,
    )


def refocus(
    lf: LightField,
    *,
    alpha: float | None = None,
    depth_mm: float | None = None,
    aperture: float | np.ndarray | None = None,
    method: str = "auto",
    order: int = 3,
) -> Refocused:
    """Refocus ``lf`` at one ``alpha`` (pixels per position unit) or metric depth (mm)."""
    if alpha is not None and np.ndim(alpha) != 0:
        raise LightFieldOptionError("refocus takes one alpha; use focal_stack for several")
    a = _alphas(lf, alpha, depth_mm)
    stack = focal_stack(lf, alphas=a, aperture=aperture, method=method, order=order)
    depth = None if stack.depths_mm is None else float(stack.depths_mm[0])
    return Refocused(
        image=stack.images[0],
        alpha=float(a[0]),
        depth_mm=depth,
        confidence=stack.confidence[0],
        method=stack.method,
        weights=stack.weights,
    )


def _luma(image: np.ndarray) -> np.ndarray:
    lum = image.mean(axis=-1, dtype=np.float64)
    eps = 1e-2 * max(float(lum.mean()), 1e-12)
    return np.log(np.maximum(lum, 0.0) + eps)


def estimate_alpha_range(
    lf: LightField, *, tile: int = 64, margin: float = 0.25
) -> tuple[float, float]:
    """Estimate the span of alphas the scene needs, from the centre view and a neighbour.

    Phase correlation (Kuglin & Hines 1975) of log-luminance tiles between the view
    nearest the grid centre and its horizontal (else vertical) neighbour gives one
    disparity per textured tile; ``alpha = -shift . d / |d|^2``. The 5th-95th
    percentile of the tile alphas, widened by ``margin`` of the span (and by one
    pixel of disparity per neighbour step), is returned.

    Raises
    ------
    LightFieldOptionError
        When the light field has one view or no tile correlates: give the range.
    """
    rows, cols = lf.grid_shape
    h, w, _ = lf.image_shape
    if rows * cols < 2:
        raise LightFieldOptionError("one view has no parallax: give alphas explicitly")
    off = lf.offsets
    dist = np.linalg.norm(off, axis=-1)
    r0, c0 = np.unravel_index(int(np.argmin(dist)), dist.shape)
    if cols > 1:
        r1, c1 = r0, c0 + 1 if c0 + 1 < cols else c0 - 1
    else:
        r1, c1 = r0 + 1 if r0 + 1 < rows else r0 - 1, c0
    d = off[r1, c1] - off[r0, c0]
    base, other = _luma(lf.views[r0, c0]), _luma(lf.views[r1, c1])
    t = min(tile, h, w)
    win = np.outer(np.hanning(t), np.hanning(t))
    found = []
    for y in range(0, h - t + 1, t // 2):
        for x in range(0, w - t + 1, t // 2):
            a = base[y : y + t, x : x + t]
            b = other[y : y + t, x : x + t]
            if a.std() < 1e-3:
                continue
            fa = np.fft.fft2((a - a.mean()) * win)
            fb = np.fft.fft2((b - b.mean()) * win)
            cross = fb * np.conj(fa)
            corr = np.fft.ifft2(cross / np.maximum(np.abs(cross), 1e-12)).real
            peak = np.unravel_index(int(np.argmax(corr)), corr.shape)
            if corr[peak] < 0.2:
                continue
            sy = peak[0] if peak[0] <= t // 2 else peak[0] - t
            sx = peak[1] if peak[1] <= t // 2 else peak[1] - t
            found.append(-(sx * d[0] + sy * d[1]) / float(d @ d))
    if not found:
        raise LightFieldOptionError(
            "could not estimate the depth range (no textured tile correlates between "
            "neighbouring views): give alphas, an alpha range or a depth range"
        )
    lo, hi = np.percentile(found, [5, 95])
    pad = margin * (hi - lo) + 1.0 / float(np.linalg.norm(d))
    return float(lo - pad), float(hi + pad)


__all__ = [
    "FOURIER_MIN_DEPTHS",
    "METHODS",
    "FocalStack",
    "Refocused",
    "choose_method",
    "estimate_alpha_range",
    "focal_stack",
    "refocus",
]
