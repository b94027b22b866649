"""Robertson, Borman & Stevenson 2003: iterative response estimation.

M. A. Robertson, S. Borman and R. L. Stevenson, "Estimation-theoretic approach to
dynamic range enhancement using multiple exposures", J. Electronic Imaging 12(2),
2003, Sec. 3: alternate between the radiance estimate (eq. 7)

    x_i = sum_j w(y_ij) t_j I(y_ij) / sum_j w(y_ij) t_j^2

and the response update (eq. 8)

    I(m) = mean over {(i, j): y_ij = m} of t_j x_i,

normalised so that I(mid) = 1, with the weight w(m) = exp(-4 (m - c)^2 / c^2),
c = (L - 1) / 2 (their eq. 9). Clipped levels (0 and L-1) get zero weight in eq. 7.
Levels no pixel shows are interpolated and flagged as unconstrained.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.response._stack import as_code_stack, monotone
from pipeline.response.curve import ResponseCurve
from pipeline.response.samples import select_samples

#: Pixels used per channel (a regular subsample of the frame).
DEFAULT_PIXELS = 60_000


def weights(levels: int) -> np.ndarray:
    """Eq. 9 weight over levels 0..L-1, zero at the clipped ends."""
    c = (levels - 1) / 2.0
    z = np.arange(levels, dtype=np.float64)
    w = np.exp(-4.0 * (z - c) ** 2 / c**2)
    # Near-clipped codes get no weight: with the t^2 of eq. 7 a nearly saturated long
    # exposure would otherwise dominate x_i with a clipped (biased) value.
    w[(z <= 0.02 * (levels - 1)) | (z >= 0.97 * (levels - 1))] = 0.0
    return w


def solve_channel(
    Z: np.ndarray,
    t: np.ndarray,
    levels: int,
    *,
    ok: np.ndarray | None = None,
    iterations: int = 60,
    tol: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Iterate eqs. 7-8 for one channel; return (I per level, constrained mask)."""
    wl = weights(levels)
    w = wl[Z]
    if ok is not None:
        w = np.where(ok, w, 0.0)
    use = np.ones(Z.shape, bool) if ok is None else ok
    counts = np.bincount(Z[use], minlength=levels).astype(np.float64)
    # A level seen only a handful of times (outliers, hot pixels) does not constrain it.
    constrained = counts >= max(5, 1e-4 * Z.size)
    mid = levels // 2
    curve = np.arange(levels, dtype=np.float64) / mid
    curve[0] = 0.5 / mid
    known = np.flatnonzero(constrained)
    tz = np.broadcast_to(t, Z.shape)
    den = (w * tz**2).sum(1)
    good = den > 0
    for _ in range(iterations):
        x = np.zeros(Z.shape[0])
        x[good] = (w * tz * curve[Z]).sum(1)[good] / den[good]
        sel = use & good[:, None]
        # Each observation counts in eq. 8 with the confidence of its x_i (sum of
        # eq. 7 weights, scaled by t_j^2 so frames compare): an x_i resting on
        # near-clipped codes only must not set the toe of the curve.
        conf = np.broadcast_to((den / np.maximum(tz.max(1) ** 2, 1e-300))[:, None], Z.shape)
        s = np.bincount(Z[sel], weights=(tz * x[:, None] * conf)[sel], minlength=levels)
        cw = np.bincount(Z[sel], weights=conf[sel], minlength=levels)
        new = curve.copy()
        has = known[cw[known] > 0]
        new[has] = s[has] / cw[has]
        if has.size >= 2:
            new = np.interp(np.arange(levels), has, new[has])
        new = np.maximum(new, 1e-12)
        new /= new[mid] if new[mid] > 0 else 1.0
        change = np.max(np.abs(np.log(new[known]) - np.log(np.maximum(curve[known], 1e-12))))
        curve = new
        if change < tol:
            break
    log_curve = monotone(np.log(np.maximum(curve, 1e-300)), mid)
    return np.exp(log_curve), constrained


def recover(
    frames: Sequence[np.ndarray] | np.ndarray,
    times: Sequence[float],
    *,
    pixels: int = DEFAULT_PIXELS,
    valid: np.ndarray | None = None,
    seed: int = 0,
) -> ResponseCurve:
    """Recover the inverse response of an 8- or 16-bit bracket (eqs. 7-9).

    Parameters
    ----------
    frames : sequence of ndarray
        uint8/uint16 frames, shape (H, W, C).
    times : sequence of float
        Exposure times, seconds.
    pixels : int
        Pixels per channel entering the iteration (stratified, every level covered).
    valid : ndarray of bool, shape (P, H, W), optional
        False where a frame's pixel must be ignored.
    seed : int
        Seed of the sample selection.
    """
    levels_stack, t, code_max, shift, v = as_code_stack(frames, times, valid)
    P, C = levels_stack.shape[0], levels_stack.shape[3]
    L = (code_max >> shift) + 1
    curves, cons = [], []
    for c in range(C):
        ch = levels_stack[..., c]
        idx = select_samples(ch, samples=pixels, valid=v, seed=seed + c, order=np.argsort(t))
        Z = ch.reshape(P, -1)[:, idx].T
        ok = None if v is None else v.reshape(P, -1)[:, idx].T
        curve, k = solve_channel(Z, t, L, ok=ok)
        curves.append(curve)
        cons.append(k)
    codes = (np.arange(L) << shift) + ((1 << shift) - 1) / 2.0 if shift else np.arange(L)
    return ResponseCurve(
        np.asarray(codes, np.float64), np.stack(curves, 1), code_max, "robertson2003",
        np.stack(cons, 1), {"pixels": pixels},
    )  # fmt: skip


__all__ = ["recover", "solve_channel", "weights"]
