"""Ghost detection by noise-aware consistency with a reference exposure.

Each frame's radiance estimate X_j = f^-1(z_j) / t_j is compared, per pixel, with
the reference frame's X_r (the middle exposure, or where it is clipped or poorly exposed
the well-exposed frame nearest to it in exposure time). Frame j is rejected at a pixel when

    |X_j - X_r| > k sqrt(var_j + var_r) + rel X_r        (any channel),

with the variances from the response slope and noise model (as in the noise-optimal
weights) and ``rel`` absorbing response error. This is the variance-based test of
Granados, Kim, Tompkin, Kautz and Theobalt, "Automatic noise modeling for ghost-free
HDR reconstruction", SIGGRAPH Asia 2013 (Sec. 4), reduced to a single reference.

A clipped (or dark) reference sample is a censored observation, not a missing one: it
says the radiance at the reference's instant was at least (at most) the value of the
clipping code; a dark sample counts as a bound only where every channel of the
reference is dark (a dim channel beside lit ones is noise pushed to zero). A frame
whose estimate lies below ``bound_factor`` times that lower bound (above
``1 / bound_factor`` times the upper one), beyond its noise, saw something else
there: a bright object that moved in front of the background is found even though
the reference itself cannot measure it. Where every valid frame contradicts the
bound, the consistent value is the bound itself (flagged saturated).

The per-strip test (:func:`consistency_test`) runs inside the merge
(:mod:`pipeline.merge.engine`), which has every frame at hand; :func:`find_ghosts`
decides on whole regions whether motion was found: bound violations must survive an
opening by a disc ``bound_open_px`` wide (film halation and blooming leave thin
violating lines inside clipped areas, a moving object leaves a blob), and regions of
tolerance rejections must disagree by a median of ``min_excess`` times the tolerance
(grain, residual misregistration and response error exceed it marginally, motion by
far: 4 keeps the hand-registered Memorial frames under 0.5% flagged with the recall
of the simulator's moving disc unchanged, bench/merge.py).

Where the reference is poorly exposed (its weight below ``well_exposed`` times the
best frame's: codes in the toe or shoulder of the response), the stand-in is the
frame nearest it in exposure that is well exposed there, so a dark reference region
of few code values is neither the yardstick nor the fill.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class DeghostParams:
    """Consistency test parameters (see the module docstring)."""

    reference: int
    k_sigma: float = 4.0
    rel_tol: float = 0.1
    min_fraction: float = 2e-4  # motion found when this fraction of pixels is ghosted
    min_area: int = 16  # connected ghost regions smaller than this (pixels) are noise
    feather_px: float = 4.0
    scales: tuple[float, ...] | None = None  # per-frame noise scale (see noise_scales)
    bound_factor: float = 0.5  # a frame below this x a clipped reference's bound is a ghost
    bound_open_px: int = 7  # bound violations must survive an opening this wide
    min_excess: float = 4.0  # median disagreement / tolerance a rejected region needs
    well_exposed: float = 1 / 16  # a stand-in reference's weight / the best frame's, at least


def noise_scales(
    values: list[np.ndarray], variances: list[np.ndarray], valid: list[np.ndarray], reference: int
) -> tuple[float, ...]:
    """Per-frame factor on the modelled sigma, from the data (Granados et al. 2013).

    For a mostly static scene the normalised disagreement r = |X_j - X_r| / sigma
    with the reference is half-normal, median 0.6745; a larger median means the noise
    model (or the response) is off for that frame. The factor is that median over
    0.6745, at least 1. Inputs are subsampled per-frame arrays (N, C).
    """
    out = []
    xr, vr, ok_r = values[reference], variances[reference], valid[reference]
    for j in range(len(values)):
        if j == reference:
            out.append(1.0)
            continue
        ok = valid[j] & ok_r
        if ok.sum() < 100:
            out.append(1.0)
            continue
        r = np.abs(values[j] - xr)[ok] / np.sqrt(variances[j][ok] + vr[ok])
        out.append(max(1.0, float(np.median(r)) / 0.6745))
    return tuple(out)


def scales_from_ratios(ratios: np.ndarray, counts: np.ndarray, reference: int) -> tuple[float, ...]:
    """:func:`noise_scales` from the disagreements already computed, to the bit.

    ``ratios[j]`` holds frame j's r = |X_j - X_r| / sigma on the subgrid, +inf where
    either sample is invalid, and ``counts[j]`` how many are valid (from
    ``pipeline.merge._kernels.noise_ratios``). The invalid +inf sort after every valid
    value, so the median is taken from the first ``counts[j]`` order statistics, with
    numpy's arithmetic (the mean of the middle one or two).
    """
    out = []
    for j in range(ratios.shape[0]):
        n = int(counts[j])
        if j == reference or n < 100:
            out.append(1.0)
            continue
        row = ratios[j]
        if np.isnan(row).any():  # numpy's median would be NaN, and max(1.0, NaN) is 1.0
            out.append(1.0)
            continue
        kth = [n // 2 - 1, n // 2] if n % 2 == 0 else [n // 2]
        middle = np.partition(row, kth)[kth]
        out.append(max(1.0, float(np.mean(middle)) / 0.6745))
    return tuple(out)


def consistency_test(
    per_frame: list[list[tuple[np.ndarray, ...]]],
    params: DeghostParams,
    models: list,
    out: np.ndarray,
) -> dict[str, np.ndarray]:
    """Merge of the frames consistent with the reference, for one strip.

    Parameters
    ----------
    per_frame : list over frames of list over channels of arrays
        ``(value, weight, var, high, low, finite)`` per channel, each (h, W): the
        frame's radiance estimate, merge weight (0 = unusable), variance, and its
        clipped / dark / finite masks.
    params : DeghostParams
        The test's parameters.
    models : list of FrameModel
        The frames' models (exposure ``time``; ``value`` and ``low`` tables of LDR
        and raw frames give the upper bound of a dark reference code).
    out : ndarray, float32, shape (C, h, W)
        The merge of all frames (the fallback where no frame is consistent).

    Returns
    -------
    dict
        ``consistent`` (C, h, W) float32; ``count`` (h, W) uint8 frames rejected by
        the tolerance test; ``excess`` (h, W) float32 their largest disagreement over
        the tolerance; ``violation`` (h, W) bool some frame contradicts a censored
        reference; ``bound_only`` (h, W) bool the consistent value is that bound.
    """
    C, h, W = out.shape
    times = np.array([m.time for m in models])
    r = params.reference
    lower = np.zeros((C, h, W), np.float32)
    upper = np.full((C, h, W), np.inf, np.float32)
    mr = models[r]
    # A dark sample bounds the radiance from above only where the reference is dark in
    # every channel: one channel at its floor beside lit ones is a dim colour that
    # noise pushed to zero, not a bound.
    all_dark = np.ones((h, W), bool)
    for c in range(C):
        all_dark &= per_frame[r][c][4]
    for c in range(C):
        value, _w, _v, high, _low, _f = per_frame[r][c]
        lower[c] = np.where(high, value, 0.0)
        if mr.low is not None and mr.value is not None:
            dark_codes = np.flatnonzero(mr.low[c])
            if dark_codes.size and dark_codes[-1] + 1 < len(mr.value[c]):
                upper[c] = np.where(all_dark, mr.value[c][dark_codes[-1] + 1], np.inf)

    def scale(j: int) -> float:
        return params.scales[j] if params.scales is not None else 1.0

    violates = []
    for j in range(len(per_frame)):
        bad = np.zeros((h, W), bool)
        if j != r:
            for c in range(C):
                value, weight, var, *_ = per_frame[j][c]
                k = params.k_sigma * scale(j) * np.sqrt(var)
                ok = weight > 0
                bad |= ok & (value < lower[c] * params.bound_factor - k)
                bad |= ok & (value > upper[c] / params.bound_factor + k)
        violates.append(bad)
    # The reference, or where it is clipped, dark or poorly exposed the frame nearest to
    # it in exposure time that is well exposed there (its weight, in every channel, at
    # least ``well_exposed`` times the best weight any frame not contradicting the
    # bounds has) and does not contradict the bounds itself.
    order = np.argsort(np.abs(np.log(times) - np.log(times[r])), kind="stable")
    best = np.zeros((C, h, W), np.float32)
    for j in range(len(per_frame)):
        for c in range(C):
            np.maximum(best[c], np.where(violates[j], np.float32(0.0), per_frame[j][c][1]),
                       out=best[c])  # fmt: skip
    enough = best * np.float32(params.well_exposed)
    ref_v = np.zeros((C, h, W), np.float32)
    ref_var = np.zeros((C, h, W), np.float32)
    have = np.zeros((h, W), bool)
    for j in order:
        valid_all = np.ones((h, W), bool)
        for c in range(C):
            w = per_frame[j][c][1]
            valid_all &= (w > 0) & (w >= enough[c])
        take = valid_all & ~have & ~violates[j]
        if take.any():
            for c in range(C):
                ref_v[c][take] = per_frame[j][c][0][take]
                ref_var[c][take] = per_frame[j][c][2][take]
            have |= take
    num = np.zeros((C, h, W), np.float32)
    den = np.zeros((C, h, W), np.float32)
    count = np.zeros((h, W), np.uint8)
    excess = np.zeros((h, W), np.float32)
    violation = np.zeros((h, W), bool)
    for j in range(len(per_frame)):
        bad = np.zeros((h, W), bool)
        valid = np.ones((h, W), bool)
        usable = np.zeros((h, W), bool)
        for c in range(C):
            value, weight, var, *_ = per_frame[j][c]
            valid &= weight > 0
            usable |= weight > 0
            tol = params.k_sigma * scale(j) * np.sqrt(var + ref_var[c])
            tol += params.rel_tol * ref_v[c]
            ratio = np.abs(value - ref_v[c]) / np.maximum(tol, np.float32(1e-30))
            bad |= ratio > 1.0
            np.maximum(excess, np.where((weight > 0) & have, ratio, 0.0), out=excess)
        bad &= valid & have
        count += bad.astype(np.uint8)
        viol = violates[j] & usable
        violation |= viol
        keep = ~(bad | viol)
        for c in range(C):
            value, weight, *_ = per_frame[j][c]
            w = np.where(keep, weight, 0.0)
            num[c] += w * value
            den[c] += w
    none = den <= 0
    bound_only = none.any(0) & violation & (lower > 0).any(0)
    fallback = np.where(bound_only[None] & (lower > 0), np.maximum(out, lower), out)
    cons = np.where(none, fallback, num / np.maximum(den, np.finfo(np.float32).tiny))
    return {
        "consistent": cons.astype(np.float32),
        "count": count,
        "excess": np.where(count > 0, excess, 0.0).astype(np.float32),
        "violation": violation,
        "bound_only": bound_only,
    }


def find_ghosts(
    ghost_count: np.ndarray,
    params: DeghostParams,
    *,
    excess: np.ndarray | None = None,
    violation: np.ndarray | None = None,
) -> np.ndarray | None:
    """Cleaned binary ghost mask, or None when no motion is found.

    Tolerance rejections (``ghost_count > 0``): a 3x3 opening, then components
    smaller than ``min_area`` or with a median ``excess`` below ``min_excess`` are
    dropped (noise, grain and misregistration). Bound violations (``violation``):
    kept where they survive an opening by a disc ``bound_open_px`` wide. A dilation
    by ``feather_px`` then covers the motion's soft edges.
    """
    import cv2

    raw = (ghost_count > 0).astype(np.uint8)
    viol = np.zeros_like(raw) if violation is None else violation.astype(np.uint8)
    if np.count_nonzero(raw | viol) < params.min_fraction * raw.size:
        return None
    k = np.ones((3, 3), np.uint8)
    m = cv2.morphologyEx(raw, cv2.MORPH_OPEN, k)
    opened_viol = None
    if viol.any():
        d = max(1, int(params.bound_open_px))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))
        opened_viol = cv2.morphologyEx(viol, cv2.MORPH_OPEN, disc)
    # What survives is a subset of both openings: when even they are too few, no motion
    # (the usual answer for a static scene, without labelling its noise specks).
    left = np.count_nonzero(m) + (0 if opened_viol is None else np.count_nonzero(opened_viol))
    if left < params.min_fraction * m.size:
        return None
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= params.min_area
    if excess is not None and params.min_excess > 0 and keep.any():
        # median excess >= min_excess  <=>  at least half the region's pixels reach it
        high = np.bincount(labels[excess >= params.min_excess], minlength=n)
        keep &= 2 * high >= stats[:, cv2.CC_STAT_AREA]
    m = keep[labels].astype(np.uint8)
    if opened_viol is not None:
        m |= opened_viol
    if np.count_nonzero(m) < params.min_fraction * m.size:
        return None
    r = max(1, round(params.feather_px))
    m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return m.astype(bool)


def feather(mask: np.ndarray, radius_px: float) -> np.ndarray:
    """Soft blend weight in [0, 1] from a binary mask.

    The mask is blurred by a Gaussian of sigma ``radius_px / 2`` and doubled, so the
    interior stays at 1 and the weight falls to 0 over about ``radius_px`` outside.
    """
    import cv2

    m = mask.astype(np.float32)
    sigma = max(radius_px / 2.0, 0.5)
    soft = cv2.GaussianBlur(m, (0, 0), sigma)
    return np.clip(np.maximum(soft * 2.0, m), 0.0, 1.0).astype(np.float32)


__all__ = [
    "DeghostParams",
    "consistency_test",
    "feather",
    "find_ghosts",
    "noise_scales",
    "scales_from_ratios",
]
