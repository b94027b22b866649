"""Camera response recovery for LDR brackets (raw is linear: no calibration).

``recover_response(frames, times, method=...)`` dispatches to one module per method:

* ``"debevec1997"``: Debevec & Malik 1997, sparse least squares (the default choice);
* ``"robertson2003"``: Robertson, Borman & Stevenson 2003, iterative;
* ``"mitsunaga1999"``: Mitsunaga & Nayar 1999 polynomial, 2-4 parameters, for scarce
  data (few frames, small images);
* ``"auto"``: fit every candidate on half of the samples and keep the one with the
  lowest leave-one-frame-out re-exposure error on the other half
  (:func:`heldout_error`).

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
from pipeline.response._stack import as_code_stack
from pipeline.response.curve import (
    ResponseCurve,
    ResponseError,
    linear_response,
    load_response,
    save_response,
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
        as_code_stack(frames, t, valid)  # bad input (sizes, dtype) fails here, clearly
        frames = histogram_frames(list(frames), valid, quantiles=quantiles)
        valid = None
        # every virtual pixel is used; their noise is averaged over a whole frame, so
        # the Debevec curve needs less smoothing (bench/merge.py, Memorial sweep)
        per_method = {
            "debevec1997": {"samples": quantiles, "smoothness": HISTOGRAM_SMOOTHNESS},
            "robertson2003": {"pixels": quantiles},
            "mitsunaga1999": {"samples": quantiles},
        }
    if method != "auto":
        per_method = {method: {**per_method[method], **options}}
    curve = _recover(frames, t, method, valid, per_method)
    curve.info["sampling"] = sampling
    return curve


#: Relative smoothness of Debevec's curve on quantile samples (pixel samples: 10).
HISTOGRAM_SMOOTHNESS = 3.0


def _recover(frames, t, method, valid, per_method: dict[str, dict]) -> ResponseCurve:
    if method != "auto":
        return METHODS[method](frames, t, valid=valid, **per_method[method])
    H, W = np.asarray(frames[0]).shape[:2]
    # Held-out split: alternate 16-pixel column bands.
    cols = (np.arange(W) // 16) % 2
    train = np.broadcast_to(cols == 0, (H, W))
    test_idx = np.flatnonzero(~train)[:: max(1, (H * W) // 400_000)]
    tv = train[None] if valid is None else (np.asarray(valid, bool) & train[None])
    tv = np.broadcast_to(tv, (len(frames), H, W))
    as_code_stack(frames, t, valid)  # bad input (sizes, dtype) fails here, clearly
    candidates = {}
    failures = []
    for name in ("debevec1997", "robertson2003", "mitsunaga1999"):
        try:
            curve = METHODS[name](frames, t, valid=tv, **per_method[name])
        except (ResponseError, np.linalg.LinAlgError) as exc:
            failures.append(f"{name}: {exc}")
            continue
        candidates[name] = heldout_error(curve, frames, t, pixels=test_idx, valid=valid)
    if not candidates:
        raise ResponseError(
            "no response method could fit this bracket (" + "; ".join(failures) + ")"
        )
    best = min(candidates, key=candidates.get)
    curve = METHODS[best](frames, t, valid=valid, **per_method[best])
    curve.info["heldout_error"] = candidates
    return curve


__all__ = [
    "HISTOGRAM_SMOOTHNESS",
    "METHODS",
    "ResponseCurve",
    "ResponseError",
    "heldout_error",
    "linear_response",
    "load_response",
    "recover_response",
    "save_response",
]
