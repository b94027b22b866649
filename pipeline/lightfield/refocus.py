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

``method="auto"`` runs the one a cost model predicts faster for the job (grid, image
size, shift range, depths), with unit costs timed on this machine on first use
(:mod:`pipeline.lightfield.cost`); jobs too small for the choice to matter take
shift-add without timing anything. The result records which ran and why
(``result.method``, ``result.method_reason``, ``result.predicted_seconds``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.lightfield import cost
from pipeline.lightfield._geometry import ViewPlan, coverage, plan_views
from pipeline.lightfield.container import LightField
from pipeline.lightfield.errors import LightFieldOptionError
from pipeline.lightfield.fourier_slice import fourier_slice_stack
from pipeline.lightfield.shift_add import shift_add_stack

#: method name -> stack function (views, offsets, weights, alphas) -> (D, H, W, C)
METHODS: dict[str, Callable[..., np.ndarray]] = {
    "shift-add": shift_add_stack,
    "fourier-slice": fourier_slice_stack,
}

#: ``method="auto"`` takes shift-add without timing anything below this much
#: shift-and-add work (:func:`pipeline.lightfield.cost.work`; about 0.05 s)
SMALL_JOB = 6e7


@dataclass(frozen=True)
class MethodChoice:
    """Which refocus method runs, and why.

    Attributes
    ----------
    method : str
        The method that runs.
    reason : str
        One line for people: asked for, or the predicted times that decided.
    predicted_seconds : dict or None
        Predicted seconds per method (None when nothing was predicted).
    """

    method: str
    reason: str
    predicted_seconds: dict[str, float] | None = None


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
    method_reason : str
        Why that method ran (see :class:`MethodChoice`).
    predicted_seconds : dict or None
        The cost model's seconds per method, when ``method="auto"`` consulted it.
    """

    images: np.ndarray
    alphas: np.ndarray
    depths_mm: np.ndarray | None
    confidence: np.ndarray
    method: str
    weights: np.ndarray
    method_reason: str = ""
    predicted_seconds: dict[str, float] | None = None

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
    method_reason: str = ""
    predicted_seconds: dict[str, float] | None = None


def choose_method(
    plan: ViewPlan,
    image_shape: tuple[int, int, int],
    method: str = "auto",
    *,
    order: int = 3,
    costs: cost.Costs | None = None,
) -> MethodChoice:
    """The method that runs for the job ``plan`` describes, and why.

    Parameters
    ----------
    plan : ViewPlan
        Views, row groups and shifts (:func:`pipeline.lightfield._geometry.plan_views`).
    image_shape : (height, width, channels)
        View size.
    method : {"auto", "shift-add", "fourier-slice"}
        ``"auto"``: the method the cost model predicts faster.
    order : int
        B-spline order of shift-and-add.
    costs : Costs, optional
        Unit costs; default :func:`pipeline.lightfield.cost.measured_costs`.
    """
    if method != "auto":
        if method not in METHODS:
            raise LightFieldOptionError(
                f"unknown refocus method {method!r}; use 'auto' or one of {list(METHODS)}"
            )
        return MethodChoice(method, f"{method} as asked")
    h, w, c = image_shape
    xs, ys = cost.work(plan, h, w, c, order=order)["shift-add"]
    if xs + ys < SMALL_JOB and costs is None:
        return MethodChoice("shift-add", "auto: shift-add (a small job, no timing needed)")
    predicted = cost.predict(plan, h, w, c, order=order, costs=costs)
    name = min(predicted, key=predicted.__getitem__)
    other = "fourier-slice" if name == "shift-add" else "shift-add"
    reason = (
        f"auto: {name}, predicted {predicted[name]:.2g} s against {predicted[other]:.2g} s "
        f"for {other} (costs timed on this machine)"
    )
    return MethodChoice(name, reason, predicted)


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
    offsets = lf.offsets
    plan = plan_views(offsets, weights, a)
    choice = choose_method(plan, lf.image_shape, method, order=order)
    name = choice.method
    if name == "shift-add":
        images = shift_add_stack(lf.views, offsets, weights, a, order=order)
    else:
        images = METHODS[name](lf.views, offsets, weights, a)
    h, w, _ = lf.image_shape
    conf = coverage(plan, h, w)
    return FocalStack(
        images=images,
        alphas=a,
        depths_mm=lf.depth_for_alpha(a),
        confidence=conf,
        method=name,
        weights=weights,
        method_reason=choice.reason,
        predicted_seconds=choice.predicted_seconds,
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
        method_reason=stack.method_reason,
        predicted_seconds=stack.predicted_seconds,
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
    "METHODS",
    "SMALL_JOB",
    "FocalStack",
    "MethodChoice",
    "Refocused",
    "choose_method",
    "estimate_alpha_range",
    "focal_stack",
    "refocus",
]
