"""Pick pixel samples for response recovery.

Debevec & Malik 1997 (Sec. 2.1) solve for ``g`` from N pixel locations over P frames
and need ``N (P - 1) > Z_max - Z_min`` so the system is overdetermined. Picking
samples on a coarse grid (OpenCV's default) or at random leaves parts of the scene's
radiance range unsampled, which is why its curve moves with the sample count.

Here samples are stratified by a brightness key, the sum of a pixel's codes over all
frames: it grows with scene radiance and averages the noise of P frames, so choosing
on it does not pick pixels *because* their noise put them at some code (choosing on
one frame's code does, and biases the toe and shoulder of the curve: regression to
the mean). Within each stratum the flattest pixels are preferred (a sample on an edge
mixes two radiances when registration is imperfect). A final pass adds pixels for any
observed level the strata missed, so every level that occurs in the stack is covered.

:func:`histogram_frames` replaces pixel correspondence altogether: M. D. Grossberg and
S. K. Nayar, "Determining the camera response from images: what is knowable?", IEEE
PAMI 25(11), 2003, show that the brightness transfer function between two exposures
of one scene follows from their histograms alone, ``T = H_B^-1 o H_A`` (H the
cumulative histograms), whenever the scene's distribution of radiance is the same in
both, which holds under camera shake and small moving objects where pixel
correspondence fails. The p-th quantile of every frame is one "virtual pixel" seen at
P exposures; any of the solvers takes these as its samples.
"""

from __future__ import annotations

import numpy as np


def _roughness(stack: np.ndarray) -> np.ndarray:
    """Local contrast of the code sum (H, W); lower = flatter."""
    key = stack.sum(axis=0, dtype=np.float32)
    r = np.zeros_like(key)
    r[1:-1] += np.abs(key[2:] - key[:-2])
    r[:, 1:-1] += np.abs(key[:, 2:] - key[:, :-2])
    return r / stack.shape[0]


def select_samples(
    stack: np.ndarray,
    *,
    samples: int = 0,
    valid: np.ndarray | None = None,
    seed: int = 0,
    max_candidates: int = 250_000,
    order: np.ndarray | None = None,
) -> np.ndarray:
    """Choose flat indices into ``H x W`` for one channel's stack.

    Parameters
    ----------
    stack : ndarray, integer, shape (P, H, W)
        Levels (0..L-1) of one channel in every frame.
    samples : int
        Number of samples wanted; raised to at least ``4 L / (P - 1)`` so that
        ``N (P - 1) > L`` holds with margin, and to 2 L.
    valid : ndarray of bool, shape (P, H, W), optional
        False where a frame's pixel must not be used (marker pixels, NaN).
    seed : int
        Seed of the random tie-breaks, for reproducible curves.
    max_candidates : int
        Candidates are a regular subgrid of at most this many pixels.
    order : ndarray of int, optional
        Frame indices sorted by exposure time. Any response is monotonic, so a pixel
        whose code falls (by more than 2% of the range) as the exposure grows saw
        motion or a glint, not the response: such pixels are never sampled.

    Returns
    -------
    ndarray of int64
        Distinct flat pixel indices (row-major in H x W).
    """
    P, H, W = stack.shape
    levels = int(stack.max()) + 1
    step = max(1, int(np.ceil(np.sqrt(H * W / max_candidates))))
    sub = stack[:, ::step, ::step]
    ys, xs = np.mgrid[0:H:step, 0:W:step]
    cand = (ys * W + xs).ravel()
    ok = np.ones(cand.size, bool) if valid is None else valid[:, ::step, ::step].all(0).ravel()
    rng = np.random.default_rng(seed)
    flat = sub.reshape(P, -1)
    if order is not None and P > 1:
        seq = flat[np.asarray(order)].astype(np.int32)
        ok &= (np.diff(seq, axis=0) >= -max(1, int(0.02 * levels))).all(0)
    key = flat.sum(0, dtype=np.int64)
    rough = _roughness(sub).ravel() + rng.random(cand.size) * 1e-3
    n = max(int(samples), int(np.ceil(4.0 * levels / max(P - 1, 1))), 2 * levels)
    pool = np.flatnonzero(ok)
    if pool.size == 0:
        return np.empty(0, np.int64)
    # Strata of equal width in the brightness key; in each, the flattest pixels.
    kmin, kmax = key[pool].min(), key[pool].max()
    strata = max(1, n // 4)
    bins = np.minimum(((key[pool] - kmin) * strata) // max(kmax - kmin + 1, 1), strata - 1)
    order = np.lexsort((rough[pool], bins))
    b_sorted = bins[order]
    start = np.searchsorted(b_sorted, b_sorted, side="left")
    rank = np.arange(order.size) - start
    per = max(1, int(np.ceil(n / max(np.unique(bins).size, 1))))
    chosen = pool[order[rank < per]]
    # Cover any observed level the strata missed (in any frame).
    seen = np.zeros(levels, bool)
    seen[flat[:, chosen].ravel()] = True
    present = np.zeros(levels, bool)
    present[flat[:, pool].ravel()] = True
    missing = present & ~seen
    if missing.any():
        extra = []
        for j in range(P):
            hit = pool[missing[flat[j, pool]]]
            if hit.size:
                z = flat[j, hit]
                first = np.unique(z, return_index=True)[1]
                extra.append(hit[first])
                missing[z] = False
        if extra:
            chosen = np.union1d(chosen, np.concatenate(extra))
    return cand[np.unique(chosen)].astype(np.int64)


#: Virtual pixels (quantiles) per channel that :func:`histogram_frames` makes by default.
DEFAULT_QUANTILES = 2048


def histogram_frames(
    frames: list[np.ndarray],
    valid: np.ndarray | None = None,
    *,
    quantiles: int = DEFAULT_QUANTILES,
) -> list[np.ndarray]:
    """Quantile-matched virtual pixels of a bracket (Grossberg & Nayar 2003).

    Parameters
    ----------
    frames : list of ndarray, uint8/uint16, shape (H, W, C)
        The bracket.
    valid : ndarray of bool, shape (P, H, W), optional
        False where a frame's pixel must be ignored; the histograms count only pixels
        valid in every frame, so all frames describe the same part of the scene.
    quantiles : int
        Number of virtual pixels Q (quantile levels ``(i + 1/2) / Q``).

    Returns
    -------
    list of ndarray, shape (1, Q, C), the frames' dtype
        Frame j's code at each quantile, per channel: pixel i of every returned frame
        is one scene radiance (the i-th quantile's) seen at every exposure.
    """
    if quantiles < 2:
        raise ValueError(f"quantiles must be at least 2, got {quantiles}")
    arrs = [np.asarray(f) if np.ndim(f) == 3 else np.asarray(f)[:, :, None] for f in frames]
    H, W, C = arrs[0].shape
    common = None if valid is None else np.asarray(valid, bool).reshape(-1, H, W).all(0)
    code_max = int(np.iinfo(arrs[0].dtype).max)
    q = (np.arange(quantiles, dtype=np.float64) + 0.5) / quantiles
    from pipeline.response._kernels import channel_histograms

    mask = np.zeros((0, 0), np.uint8) if common is None else common.astype(np.uint8)
    out = []
    for f in arrs:
        virtual = np.zeros((1, quantiles, C), f.dtype)
        hists = np.empty((C, code_max + 1), np.int64)
        channel_histograms(np.ascontiguousarray(f), mask, hists)
        for c in range(C):
            cdf = np.cumsum(hists[c], dtype=np.int64)
            if cdf[-1] == 0:
                continue
            virtual[0, :, c] = np.searchsorted(cdf, q * cdf[-1], side="left")
        out.append(virtual)
    return out


__all__ = ["DEFAULT_QUANTILES", "histogram_frames", "select_samples"]
