"""Mitsunaga & Nayar 1999: a low-order polynomial response for scarce data.

T. Mitsunaga and S. K. Nayar, "Radiometric Self Calibration", CVPR 1999, eqs. 2-6:
the inverse response is a polynomial of the normalised code x = z / z_max,

    f^-1(x) = sum_{n=0..N} c_n x^n,        with f^-1(1) = sum c_n = 1 (eq. 3),

fitted to every pair of consecutive exposures j, j+1 of the same pixel with known
ratio R_j = t_j / t_{j+1}: minimise sum [ f^-1(x_{i,j}) - R_j f^-1(x_{i,j+1}) ]^2 (eq. 5).
Here the ratios are the known exposure times (the paper also re-estimates them).
With 2-4 parameters this needs far fewer observations than a 256-level curve; the
order is chosen by held-out error (:func:`pipeline.response.recover_response`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.response._stack import as_code_stack, hat
from pipeline.response.curve import ResponseCurve
from pipeline.response.samples import select_samples

#: Polynomial degree used when none is given.
DEFAULT_DEGREE = 4


def solve_channel(
    Z: np.ndarray, t: np.ndarray, levels: int, degree: int, ok: np.ndarray | None = None
) -> np.ndarray:
    """Fit eq. 5 for one channel; return f^-1 per level (1 at the top level)."""
    order = np.argsort(-t)
    Z, t = Z[:, order], t[order]
    ok = None if ok is None else ok[:, order]
    x = Z / (levels - 1.0)
    wl = hat(levels)
    rows, wts = [], []
    for j in range(Z.shape[1] - 1):
        r = t[j] / t[j + 1]
        a, b = x[:, j], x[:, j + 1]
        w = np.minimum(wl[Z[:, j]], wl[Z[:, j + 1]])
        if ok is not None:
            w = w * (ok[:, j] & ok[:, j + 1])
        keep = w > 0
        powers = np.arange(degree + 1)
        # Scale each row by 1/(1 + r) so long and short pairs weigh alike.
        rows.append((a[keep, None] ** powers - r * b[keep, None] ** powers) / (1.0 + r))
        wts.append(w[keep])
    A = np.concatenate(rows) if rows else np.zeros((0, degree + 1))
    w = np.concatenate(wts) if wts else np.zeros(0)
    # Constraint sum c = 1: substitute c_N = 1 - sum_{n<N} c_n.
    An = A[:, :-1] - A[:, -1:]
    bn = -A[:, -1]
    sw = np.sqrt(w)[:, None]
    if An.shape[0] < degree:
        coef = np.zeros(degree + 1)
        coef[1] = 1.0  # too little data: linear
    else:
        c_head = np.linalg.lstsq(An * sw, bn * sw[:, 0], rcond=None)[0]
        coef = np.append(c_head, 1.0 - c_head.sum())
    curve = np.polyval(coef[::-1], np.linspace(0.0, 1.0, levels))
    curve = np.maximum.accumulate(np.maximum(curve, 0.0))
    return curve


def recover(
    frames: Sequence[np.ndarray] | np.ndarray,
    times: Sequence[float],
    *,
    degree: int = DEFAULT_DEGREE,
    samples: int = 4000,
    valid: np.ndarray | None = None,
    seed: int = 0,
) -> ResponseCurve:
    """Recover a polynomial inverse response (eqs. 2-5) from an 8- or 16-bit bracket.

    Parameters
    ----------
    frames : sequence of ndarray
        uint8/uint16 frames, shape (H, W, C).
    times : sequence of float
        Exposure times in seconds (two distinct times at least).
    degree : int
        Polynomial degree N (N parameters after the f^-1(1) = 1 constraint).
    samples : int
        Pixels per channel.
    valid : ndarray of bool, shape (P, H, W), optional
        False where a frame's pixel must be ignored.
    seed : int
        Seed of the sample selection.
    """
    levels_stack, t, code_max, shift, v = as_code_stack(frames, times, valid)
    P, C = levels_stack.shape[0], levels_stack.shape[3]
    L = (code_max >> shift) + 1
    curves = []
    for c in range(C):
        ch = levels_stack[..., c]
        idx = select_samples(ch, samples=samples, valid=v, seed=seed + c, order=np.argsort(t))
        Z = ch.reshape(P, -1)[:, idx].T
        ok = None if v is None else v.reshape(P, -1)[:, idx].T
        curve = solve_channel(Z, t, L, degree, ok)
        curves.append(curve / max(curve[L // 2], 1e-12))
    exposure = np.stack(curves, 1)
    exposure[0] = np.maximum(exposure[0], 0.0)
    codes = (np.arange(L) << shift) + ((1 << shift) - 1) / 2.0 if shift else np.arange(L)
    return ResponseCurve(
        np.asarray(codes, np.float64), exposure, code_max, "mitsunaga1999",
        None, {"degree": degree},
    )  # fmt: skip


__all__ = ["DEFAULT_DEGREE", "recover", "solve_channel"]
