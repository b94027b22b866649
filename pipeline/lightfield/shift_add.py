"""Shift-and-add refocusing in the image domain with B-spline interpolation.

Implements ``E_alpha(p) = sum_v w_v L_v(p - alpha d_v)`` (Isaksen, McMillan & Gortler
2000; synthetic aperture weights after Vaish et al. 2004). Sub-pixel shifts use
cardinal B-spline interpolation of order 3 (cubic) or 5 (Unser, Aldroubi & Eden 1991,
"Fast B-spline transforms for continuous image representation and interpolation";
Unser 1999, "Splines: a perfect fit for signal and image processing"): each view is
prefiltered once into spline coefficients ``c``, then ``L(y) = sum_k c[k] beta_n(y - k)``.
Unlike bilinear interpolation, whose gain at Nyquist is ``|1 - 2 t|`` (zero at a
half-pixel shift, so views blur by different amounts), the cubic spline's gain stays
within 3 % up to half Nyquist for every shift. The shift is constant over an image, so
each pass is a separable ``n + 1`` tap correlation; on a rectilinear grid the vertical
pass runs once per grid row on the sum of that row's horizontally shifted views
(interpolation is linear). Views outside the image are extended by mirror symmetry; the
coverage map says where that happened.

Cost: one prefilter per view, then ``views x depths`` horizontal passes and
``rows x depths`` vertical passes; memory ``2 x depths`` images. Best for a few depths;
:mod:`pipeline.lightfield.fourier_slice` serves many at once.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.lightfield._geometry import plan_views
from pipeline.lightfield.errors import LightFieldOptionError

ORDERS = (3, 5)


def bspline(x: np.ndarray, order: int) -> np.ndarray:
    """Centred cardinal B-spline ``beta_n(x)`` (Unser 1999), vectorised."""
    x = np.asarray(x, dtype=np.float64)
    n = order
    out = np.zeros_like(x)
    for k in range(n + 2):
        out += (-1) ** k * math.comb(n + 1, k) * np.maximum(0.0, x + (n + 1) / 2 - k) ** n
    return out / math.factorial(n)


def _taps(shift: float, order: int) -> tuple[int, np.ndarray]:
    """First tap offset ``m`` and weights so that ``f(X - s) = sum_j w_j c[X + m + j]``."""
    m = math.ceil(-shift - (order + 1) / 2)
    j = np.arange(order + 1)
    return m, bspline(-shift - m - j, order)


def _shift_axis(
    coef: np.ndarray, shift: float, *, order: int, pad: int, length: int, axis: int, scale: float
) -> np.ndarray:
    """Evaluate the spline at ``X - shift`` for the ``length`` unpadded samples of ``axis``."""
    m, w = _taps(shift, order)
    w = w * scale
    start = pad + m
    out = None
    for j in range(order + 1):
        sl = [slice(None)] * coef.ndim
        sl[axis] = slice(start + j, start + j + length)
        term = coef[tuple(sl)] * np.float32(w[j])
        if out is None:
            out = term
        else:
            out += term
    assert out is not None
    return out


def shift_add_stack(
    views: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    alphas: np.ndarray,
    *,
    order: int = 3,
) -> np.ndarray:
    """Refocus a light field at each alpha by spline shift-and-add.

    Parameters
    ----------
    views : ndarray, float32, shape (rows, cols, H, W, C)
        Linear radiance.
    offsets : ndarray, shape (rows, cols, 2)
        ``(u, v)`` offsets of the views from the refocus centre (position units).
    weights : ndarray, shape (rows, cols)
        Synthetic-aperture weights, summing to 1.
    alphas : ndarray, shape (D,)
        Refocus parameters, pixels of shift per unit of offset.
    order : {3, 5}
        B-spline order.

    Returns
    -------
    ndarray, float32, shape (D, H, W, C)
    """
    from scipy.ndimage import spline_filter1d

    if order not in ORDERS:
        raise LightFieldOptionError(f"spline order must be one of {ORDERS}, got {order}")
    rows, cols, height, width, channels = views.shape
    plan = plan_views(offsets, weights, alphas)
    depths = plan.dx.shape[0]
    pad = math.ceil(plan.max_shift) + order + 2
    flat = views.reshape(rows * cols, height, width, channels)
    out = np.zeros((depths, height, width, channels), dtype=np.float32)
    acc = np.empty((depths, height + 2 * pad, width, channels), dtype=np.float32)
    for g in range(plan.index.shape[0]):
        acc.fill(0.0)
        for k in range(plan.index.shape[1]):
            wgt = plan.weight[g, k]
            if wgt == 0:
                continue
            padded = np.pad(flat[plan.index[g, k]], ((pad, pad), (pad, pad), (0, 0)), "symmetric")
            coef = spline_filter1d(padded, order, axis=0, mode="mirror", output=np.float32)
            coef = spline_filter1d(coef, order, axis=1, mode="mirror", output=np.float32)
            for d in range(depths):
                acc[d] += _shift_axis(
                    coef, plan.dx[d, g, k], order=order, pad=pad, length=width, axis=1, scale=wgt
                )
        for d in range(depths):
            out[d] += _shift_axis(
                acc[d], plan.dy[d, g], order=order, pad=pad, length=height, axis=0, scale=1.0
            )
    return out


__all__ = ["ORDERS", "bspline", "shift_add_stack"]
