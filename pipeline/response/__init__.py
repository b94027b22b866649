"""Camera response recovery for LDR brackets (raw is linear: no calibration).

``recover_response(frames, times, method=...)`` dispatches to one module per method:

* ``"debevec1997"``: Debevec & Malik 1997, sparse least squares (the default choice);
* ``"robertson2003"``: Robertson, Borman & Stevenson 2003, iterative;
* ``"mitsunaga1999"``: Mitsunaga & Nayar 1999 polynomial, 2-4 parameters, for scarce
  data (few frames, small images);
* ``"auto"``: fit every candidate (and the fixed sRGB curve) on half of the samples
  and keep the one with the lowest leave-one-frame-out re-exposure error on the other
  half (:func:`heldout_error`).

A bracket that shows few distinct unclipped code levels in some channel (dark or
flat frames, two exposures close together) cannot constrain a 256-level curve: the
solvers then extrapolate, and each channel's scale is fixed only by extrapolation
(red 13x low on a dark two-frame bracket). Such brackets are detected by counting
levels (:func:`level_counts`): below :data:`MIN_LEVELS_FULL` only the low-parameter
polynomial and sRGB compete, below :data:`MIN_LEVELS_ANY` the sRGB curve is used;
``curve.info["fallback"]`` says why. Whatever ran, the channels' relative scale is then
set where the data is (:func:`anchor_channels`). Camera JPEGs apply one tone curve to
every channel: candidates include one curve shared by all channels, preferred unless
per-channel curves predict held-out frames :data:`SHARED_MARGIN` times better, so a
neutral (equal codes) merges to equal radiance in every channel.

Samples are, by default, quantile-matched virtual pixels (``sampling="histogram"``,
Grossberg & Nayar 2003, :func:`pipeline.response.samples.histogram_frames`): they need
no pixel correspondence, so camera shake and moving objects do not bend the curve, and
on Debevec's Memorial frames they predict held-out frames better than pixel samples
(bench/merge.py). ``sampling="pixels"`` picks real pixel locations
(:func:`pipeline.response.samples.select_samples`) instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.response import debevec1997, mitsunaga1999, robertson2003
from pipeline.response._stack import as_code_stack, check_frames
from pipeline.response.curve import (
    ResponseCurve,
    ResponseError,
    linear_response,
    load_response,
    save_response,
    srgb_response,
)
from pipeline.response.samples import DEFAULT_QUANTILES, histogram_frames

#: Response recovery methods by name.
METHODS = {
    "debevec1997": debevec1997.recover,
    "robertson2003": robertson2003.recover,
    "mitsunaga1999": mitsunaga1999.recover,
}


def heldout_error(
    curve: ResponseCurve,
    frames: Sequence[np.ndarray],
    times: Sequence[float],
    *,
    pixels: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    band: tuple[float, float] = (8 / 255, 247 / 255),
) -> float:
    """Mean leave-one-frame-out re-exposure error, in code values.

    For each frame k, the radiance of each pixel is merged from the other frames
    (noise weights through ``curve``), re-exposed through the curve at t_k, and
    compared with the frame's actual code, on pixels whose actual code lies inside
    ``band`` (fractions of the code range; Memorial protocol: 8..247 of 255).

    Parameters
    ----------
    curve : ResponseCurve
        The response under test.
    frames : sequence of ndarray
        uint8/uint16 frames (H, W, C).
    times : sequence of float
        Exposure times, seconds.
    pixels : ndarray of int, optional
        Flat pixel indices to evaluate (default: all).
    valid : ndarray of bool, optional
        (P, H, W), False for pixels to ignore in a frame.
    band : tuple of float
        Evaluated code band, fractions of the code range.
    """
    from pipeline.merge.weights import ldr_model

    levels, t, code_max, _, v = as_code_stack(frames, times, valid)
    P, H, W, C = levels.shape
    codes = np.stack([np.asarray(f).reshape(H * W, -1) for f in frames])  # (P, HW, C)
    if pixels is not None:
        codes = codes[:, pixels]
        v = None if v is None else v.reshape(P, -1)[:, pixels]
    elif v is not None:
        v = v.reshape(P, -1)
    models = [ldr_model(curve, tj) for tj in t]
    errs, counts = 0.0, 0
    lo, hi = band[0] * code_max, band[1] * code_max
    for c in range(C):
        z = codes[:, :, min(c, codes.shape[2] - 1)].astype(np.int64)
        w = np.stack([models[j].weight[c][z[j]] for j in range(P)]).astype(np.float64)
        x = np.stack([models[j].value[c][z[j]] for j in range(P)]).astype(np.float64)
        if v is not None:
            w = w * v
        sw, swx = w.sum(0), (w * x).sum(0)
        for k in range(P):
            den = sw - w[k]
            ok = (den > 0) & (z[k] >= lo) & (z[k] <= hi)
            if v is not None:
                ok &= v[k]
            if not ok.any():
                continue
            e = (swx - w[k] * x[k])[ok] / den[ok]
            pred = curve.to_codes(e * t[k], c)
            errs += float(np.abs(pred - z[k][ok]).sum())
            counts += int(ok.sum())
    return errs / counts if counts else float("inf")


def recover_response(
    frames: Sequence[np.ndarray],
    times: Sequence[float],
    *,
    method: str = "auto",
    valid: np.ndarray | None = None,
    sampling: str = "histogram",
    quantiles: int = DEFAULT_QUANTILES,
    **options,
) -> ResponseCurve:
    """Recover the inverse response of an LDR bracket.

    Parameters
    ----------
    frames : sequence of ndarray
        uint8/uint16 frames (H, W, C), one size.
    times : sequence of float
        Exposure times, seconds (at least two distinct).
    method : str
        A key of :data:`METHODS` or ``"auto"``.
    valid : ndarray of bool, optional
        (P, H, W), False for pixels to ignore in a frame (markers, borders).
    sampling : {"histogram", "pixels"}
        Quantile-matched virtual pixels (robust to shake and motion; the default), or
        real pixel locations.
    quantiles : int
        Virtual pixels per channel for ``sampling="histogram"``.
    **options
        Passed to the chosen method.

    Raises
    ------
    ResponseError
        Unknown method or sampling, fewer than two distinct times, or unusable frames.
    """
    t = np.asarray(times, dtype=np.float64)
    if np.unique(t).size < 2:
        raise ResponseError("response recovery needs at least two distinct exposure times")
    if sampling not in ("histogram", "pixels"):
        raise ResponseError(f"sampling must be 'histogram' or 'pixels', not {sampling!r}")
    if method != "auto" and method not in METHODS:
        raise ResponseError(f"unknown response method {method!r}; one of {sorted(METHODS)}")
    per_method: dict[str, dict] = {name: {} for name in METHODS}
    if sampling == "histogram":
        check_frames(frames, t, valid)  # bad input (sizes, dtype) fails here, clearly
        frames = histogram_frames(list(frames), valid, quantiles=quantiles)
        valid = None
        # every virtual pixel is used; their noise is averaged over a whole frame, so
        # the Debevec curve needs less smoothing (bench/merge.py, Memorial sweep)
        per_method = {
            "debevec1997": {"samples": quantiles, "smoothness": HISTOGRAM_SMOOTHNESS},
            "robertson2003": {"pixels": quantiles},
            "mitsunaga1999": {"samples": quantiles},
        }
    counts = level_counts(frames, valid)
    seen = _seen(counts)
    levels = seen.sum(axis=0)
    allowed = ("debevec1997", "robertson2003", "mitsunaga1999", "srgb")
    fallback = ""
    worst = int(np.argmin(levels))
    name = "RGBA"[worst] if counts.shape[1] <= 4 else str(worst)
    if levels.min() < MIN_LEVELS_ANY:
        allowed = ("srgb",)
        fallback = (f"only {int(levels.min())} unclipped code levels in channel {name}: too "
                    "few to fit a response; the sRGB curve was used")  # fmt: skip
    elif levels.min() < MIN_LEVELS_FULL:
        allowed = ("mitsunaga1999", "srgb")
        fallback = (f"only {int(levels.min())} unclipped code levels in channel {name}: a "
                    "full curve would be extrapolated; low-parameter models only")  # fmt: skip
    if method != "auto":
        per_method = {method: {**per_method[method], **options}}
        if method not in allowed:
            fallback += f" (asked for {method})"
            method = "auto"
    curve = _recover(frames, t, method, valid, per_method, allowed=allowed)
    if curve.method != "srgb":
        curve = anchor_channels(curve, counts * seen)
    if fallback:
        curve.info["fallback"] = fallback.strip()
    curve.info["levels"] = [int(n) for n in levels]
    curve.info["sampling"] = sampling
    return curve


#: A channel showing fewer unclipped code levels than this gets low-parameter models.
MIN_LEVELS_FULL = 48

#: Fewer than this and the bracket says too little: the sRGB curve is used.
MIN_LEVELS_ANY = 8


def level_counts(frames: Sequence[np.ndarray], valid: np.ndarray | None = None) -> np.ndarray:
    """How often each code level occurs in each channel over the bracket: (L, C) int64.

    Levels are the solvers' (codes of 16-bit frames binned to at most 1024 levels).
    """
    from pipeline.response._kernels import channel_histograms
    from pipeline.response._stack import MAX_LEVELS

    check_frames(frames, np.ones(len(frames)), valid)
    arrs = [np.asarray(f) if np.ndim(f) == 3 else np.asarray(f)[:, :, None] for f in frames]
    H, W, C = arrs[0].shape
    code_max = int(np.iinfo(arrs[0].dtype).max)
    shift = 0
    while (code_max + 1) >> shift > MAX_LEVELS:
        shift += 1
    masks = None if valid is None else np.asarray(valid, bool).reshape(len(arrs), H, W)
    total = np.zeros((C, code_max + 1), np.int64)
    hist = np.empty_like(total)
    for j, f in enumerate(arrs):
        mask = np.zeros((0, 0), np.uint8) if masks is None else masks[j].astype(np.uint8)
        channel_histograms(np.ascontiguousarray(f), mask, hist)
        total += hist
    L = (code_max >> shift) + 1
    return total.reshape(C, L, 1 << shift).sum(axis=2).T.copy()


def _seen(counts: np.ndarray) -> np.ndarray:
    """Levels observed, unclipped, often enough to constrain a curve: (L, C) bool."""
    from pipeline.merge.weights import DARK_FRACTION, SATURATED_FRACTION

    L = counts.shape[0]
    z = np.arange(L)
    unclipped = (z > DARK_FRACTION * (L - 1)) & (z < SATURATED_FRACTION * (L - 1))
    floor = np.maximum(2, 1e-4 * counts.sum(axis=0))
    return (counts >= floor) & unclipped[:, None]


def anchor_channels(curve: ResponseCurve, weight: np.ndarray) -> ResponseCurve:
    """Set the channels' relative scale where the data is.

    Debevec & Malik 1997 (Sec. 2.3) fix each channel's scale at the middle code Z_mid,
    so a pixel at Z_mid in every channel is neutral; the solvers here do the same. When
    no data reaches Z_mid (a dark bracket) that scale is extrapolated and colour is
    lost. Here the anchor is the level nearest Z_mid that every channel observed
    (``weight`` > 0 in every channel), and the channels are scaled to agree on average
    over the levels within :data:`ANCHOR_BAND` of it (weighted by the smallest count),
    keeping the geometric mean over channels. For curves that agree (a camera JPEG,
    one tone curve after white balance) a pixel with equal codes in every channel then
    merges to equal radiance in every channel. ``weight`` is (L, C), the curve's
    levels by channel; with no level common to all channels the curve is returned as
    it was.
    """
    if curve.channels < 2:
        return curve
    common = np.min(weight, axis=1).astype(np.float64)
    if curve.constrained is not None:
        common = np.where(curve.constrained.all(axis=1), common, 0.0)
    if common.sum() <= 0:
        curve.info["anchor"] = "none (no code level seen in every channel)"
        return curve
    L = common.size
    levels = np.flatnonzero(common > 0)
    centre = levels[np.argmin(np.abs(levels - L // 2))]
    near = np.abs(np.arange(L) - centre) <= max(1, round(ANCHOR_BAND * (L - 1)))
    w = np.where(near, common, 0.0)
    log_e = np.log(np.maximum(curve.exposure, 1e-300))
    offsets = (w[:, None] * log_e).sum(axis=0) / w.sum()
    scale = np.exp(offsets.mean() - offsets)
    out = ResponseCurve(curve.codes, curve.exposure * scale[None, :], curve.code_max,
                        curve.method, curve.constrained, dict(curve.info))  # fmt: skip
    out.info["anchor"] = float(curve.codes[centre])
    return out


#: Half-width of the band of levels the channels are anchored over (fraction of range).
ANCHOR_BAND = 1 / 32

#: Relative smoothness of Debevec's curve on quantile samples (pixel samples: 10).
HISTOGRAM_SMOOTHNESS = 3.0


def _fit(name: str, frames, t, valid, per_method: dict[str, dict]) -> ResponseCurve:
    """Fit candidate ``name``.

    A method, ``"srgb"``, or ``"<method> shared"``: one curve for every channel,
    fitted to all channels' samples together.
    """
    first = np.asarray(frames[0])
    channels = first.shape[2] if first.ndim == 3 else 1
    if name == "srgb":
        return srgb_response(255 if first.dtype == np.uint8 else 65535, channels)
    method, _, shared = name.partition(" ")
    if not shared or channels == 1:
        return METHODS[method](frames, t, valid=valid, **per_method.get(method, {}))
    h, w = first.shape[:2]
    flat = [np.asarray(f).reshape(h, w * channels, 1) for f in frames]
    v = None if valid is None else np.repeat(np.asarray(valid, bool), channels, axis=2)
    one = METHODS[method](flat, t, valid=v, **per_method.get(method, {}))
    info = {**one.info, "channels": "shared"}
    cons = None if one.constrained is None else np.repeat(one.constrained, channels, 1)
    return ResponseCurve(one.codes, np.repeat(one.exposure, channels, 1), one.code_max,
                         one.method, cons, info)  # fmt: skip


#: Factor by which a per-channel curve's held-out error must beat the shared curve of its
#: method: three curves where one explains the data lose colour for nothing. Camera
#: JPEGs (one tone curve after white balance) come out within 1.45x of the shared
#: curve, from a per-channel fit that memorises each channel's noise; channels that
#: truly differ (film scans: Memorial 5-6x, per-channel gammas 2.05-2.4: 2.6-17x) win
#: by far more (bench/merge.py).
SHARED_MARGIN = 1.5


def _recover(frames, t, method, valid, per_method, *, allowed) -> ResponseCurve:
    if method != "auto":
        return _fit(method, frames, t, valid, per_method)
    if allowed == ("srgb",):
        return _fit("srgb", frames, t, valid, per_method)
    H, W = np.asarray(frames[0]).shape[:2]
    # Held-out split: alternate 16-pixel column bands.
    cols = (np.arange(W) // 16) % 2
    train = np.broadcast_to(cols == 0, (H, W))
    test_idx = np.flatnonzero(~train)[:: max(1, (H * W) // 400_000)]
    tv = train[None] if valid is None else (np.asarray(valid, bool) & train[None])
    tv = np.broadcast_to(tv, (len(frames), H, W))
    check_frames(frames, t, valid)  # bad input (sizes, dtype) fails here, clearly
    candidates = {}
    failures = []
    names = [n for a in allowed for n in ((a,) if a == "srgb" else (a, f"{a} shared"))]
    for name in names:
        try:
            curve = _fit(name, frames, t, tv, per_method)
        except (ResponseError, np.linalg.LinAlgError) as exc:
            failures.append(f"{name}: {exc}")
            continue
        candidates[name] = heldout_error(curve, frames, t, pixels=test_idx, valid=valid)
    if not candidates:
        raise ResponseError(
            "no response method could fit this bracket (" + "; ".join(failures) + ")"
        )

    def score(name: str) -> float:
        err = candidates[name]
        return err if name.endswith(" shared") or name == "srgb" else err * SHARED_MARGIN

    best = min(candidates, key=score)
    curve = _fit(best, frames, t, valid, per_method)
    curve.info["heldout_error"] = candidates
    return curve


__all__ = [
    "HISTOGRAM_SMOOTHNESS",
    "METHODS",
    "MIN_LEVELS_ANY",
    "MIN_LEVELS_FULL",
    "ResponseCurve",
    "ResponseError",
    "anchor_channels",
    "heldout_error",
    "level_counts",
    "linear_response",
    "load_response",
    "recover_response",
    "save_response",
    "srgb_response",
]
