"""Debevec & Malik 1997: recover the camera response by linear least squares.

P. E. Debevec and J. Malik, "Recovering High Dynamic Range Radiance Maps from
Photographs", SIGGRAPH 1997, Sec. 2.1, eq. 3: minimise over g and ln E_i

    sum_i sum_j [ w(Z_ij) (g(Z_ij) - ln E_i - ln t_j) ]^2
      + lambda^2 sum_z [ w(z) g''(z) ]^2,                       g(z_mid) = 0,

with the hat weight w of eq. 4. The ln E_i unknowns appear only in their own rows, so
the normal equations are reduced exactly (Schur complement of the diagonal E block)
to one dense L x L float64 system in g, solved directly: no SVD of the
(NP + L) x (N + L) matrix OpenCV builds, and the same answer on every platform.

Two choices make the curve stable across sample counts and smoothness settings:
samples cover every observed code (:func:`pipeline.response.samples.select_samples`)
and ``lambda`` is relative: the smoothness rows are scaled by the data weight per
level, so ``smoothness=1`` means the same balance whatever the number of samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from pipeline.response._stack import as_code_stack, hat, monotone
from pipeline.response.curve import ResponseCurve
from pipeline.response.samples import select_samples

#: Default relative smoothness (lambda in eq. 3, scaled as described above).
DEFAULT_SMOOTHNESS = 10.0

#: Default minimum sample count (N); coverage and N (P - 1) > L can raise it.
DEFAULT_SAMPLES = 2000


def solve_channel(
    Z: np.ndarray,
    log_t: np.ndarray,
    levels: int,
    smoothness: float,
    ok: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve eq. 3 for one channel.

    Parameters
    ----------
    Z : ndarray, int, shape (N, P)
        Level of sample i in frame j.
    log_t : ndarray, float64, shape (P,)
        ln of the exposure times (seconds).
    levels : int
        Number of levels L.
    smoothness : float
        Relative lambda (see the module docstring).
    ok : ndarray of bool, shape (N, P), optional
        False for observations to leave out.

    Returns
    -------
    g : ndarray, float64, shape (L,)
        ln relative exposure per level, g(L // 2) = 0, non-decreasing.
    constrained : ndarray of bool, shape (L,)
        Levels with at least one data row of non-zero weight.
    """
    import scipy.sparse.linalg as spla

    N, P = Z.shape
    wl = hat(levels)
    w = wl[Z]
    if ok is not None:
        w = np.where(ok, w, 0.0)
    keep = w > 0
    zf = Z[keep]
    w2 = w[keep] ** 2
    ri = np.nonzero(keep)[0]
    lt = np.broadcast_to(log_t, (N, P))[keep]
    # Normal equations of the data rows w (g[z] - e_i) = w ln t_j, with the e block
    # (diagonal, D) eliminated: S = diag(sum w^2 at z) - B D^-1 B^T.
    agg = np.bincount(zf, weights=w2, minlength=levels)
    bg = np.bincount(zf, weights=w2 * lt, minlength=levels)
    d = np.bincount(ri, weights=w2, minlength=N)
    be = -np.bincount(ri, weights=w2 * lt, minlength=N)
    used = d > 0
    B = sp.csr_matrix((-w2, (zf, ri)), shape=(levels, N))[:, used]
    dinv = 1.0 / d[used]
    S = sp.diags(agg) - B @ sp.diags(dinv) @ B.T
    rhs = bg - B @ (dinv * be[used])
    # Smoothness rows lambda w(z) (g[z-1] - 2 g[z] + g[z+1]), z = 1..L-2.
    data_per_level = float(w2.sum()) / max(levels, 1)
    ws = wl[1:-1]
    lam2 = smoothness**2 * data_per_level / max(float(np.mean(ws**2)), 1e-12)
    lap = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(levels - 2, levels))
    S = S + lam2 * (lap.T @ sp.diags(ws**2) @ lap)
    # Fix g(mid) = 0 by removing that unknown; sparse LU (no threaded BLAS: the
    # system is small and the machine may be shared).
    mid = levels // 2
    free = np.flatnonzero(np.arange(levels) != mid)
    A = S.tocsr()[free][:, free].tocsc()
    g = np.zeros(levels)
    g[free] = spla.spsolve(A, rhs[free])
    if not np.all(np.isfinite(g)):
        g[free] = spla.lsqr(A, rhs[free])[0]
    constrained = np.bincount(zf, minlength=levels) > 0
    return monotone(g, mid), constrained


def _consistent_samples(
    Z: np.ndarray, g: np.ndarray, log_t: np.ndarray, levels: int, ok: np.ndarray | None
) -> np.ndarray:
    """Samples whose worst residual |g(Z_ij) - ln E_i - ln t_j| is not an outlier."""
    w = hat(levels)[Z]
    if ok is not None:
        w = np.where(ok, w, 0.0)
    x = g[Z] - log_t
    sw = w.sum(1)
    lnE = (w * x).sum(1) / np.maximum(sw, 1e-12)
    worst = np.where(w > 0, np.abs(x - lnE[:, None]), 0.0).max(1)
    med = np.median(worst[sw > 0]) if np.any(sw > 0) else 0.0
    mad = np.median(np.abs(worst[sw > 0] - med)) if np.any(sw > 0) else 0.0
    return worst <= max(0.1, med + 6.0 * 1.4826 * mad)


def recover(
    frames: Sequence[np.ndarray] | np.ndarray,
    times: Sequence[float],
    *,
    samples: int = DEFAULT_SAMPLES,
    smoothness: float = DEFAULT_SMOOTHNESS,
    valid: np.ndarray | None = None,
    seed: int = 0,
) -> ResponseCurve:
    """Recover the inverse response from an 8- or 16-bit bracket.

    Parameters
    ----------
    frames : sequence of ndarray, uint8/uint16, shape (H, W, C)
        The bracket, any order.
    times : sequence of float
        Exposure time of each frame, seconds.
    samples : int
        Minimum sample count (coverage of every code comes first).
    smoothness : float
        Relative lambda of eq. 3.
    valid : ndarray of bool, shape (P, H, W), optional
        False where a frame's pixel must be ignored.
    seed : int
        Seed for the sample top-up.

    Returns
    -------
    ResponseCurve
        ``exposure = exp(g)``, 1 at the middle level.
    """
    levels_stack, t, code_max, shift, v = as_code_stack(frames, times, valid)
    P, C = levels_stack.shape[0], levels_stack.shape[3]
    L = (code_max >> shift) + 1
    log_t = np.log(t)
    gs, cons = [], []
    for c in range(C):
        ch = levels_stack[..., c]
        idx = select_samples(ch, samples=samples, valid=v, seed=seed + c, order=np.argsort(t))
        Z = ch.reshape(P, -1)[:, idx].T
        ok = None if v is None else v.reshape(P, -1)[:, idx].T
        g, k = solve_channel(Z, log_t, L, smoothness, ok)
        # One trimming pass: samples that no single radiance explains (motion,
        # glints, misregistration) are dropped and the curve is solved again.
        keep = _consistent_samples(Z, g, log_t, L, ok)
        if keep.sum() >= max(L // 2, int(0.5 * keep.size)) and not keep.all():
            g, k = solve_channel(Z[keep], log_t, L, smoothness, None if ok is None else ok[keep])
        gs.append(g)
        cons.append(k)
    codes = (np.arange(L) << shift) + ((1 << shift) - 1) / 2.0 if shift else np.arange(L)
    return ResponseCurve(
        np.asarray(codes, dtype=np.float64),
        np.exp(np.stack(gs, 1)),
        code_max,
        "debevec1997",
        np.stack(cons, 1),
        {"smoothness": smoothness, "samples": samples},
    )


__all__ = ["DEFAULT_SAMPLES", "DEFAULT_SMOOTHNESS", "recover", "solve_channel"]
