"""The strip-wise weighted merge shared by the LDR, float and raw paths.

For every frame j and channel c the caller supplies a :class:`FrameModel`: look-up
tables over code values giving the frame's radiance estimate ``X_j(z) = E(z) / t_j``,
its weight ``w_j(z)`` (zero where the code is clipped or untrusted) and its variance.
The merge is then, per pixel and channel (Debevec & Malik 1997 eq. 6 in the linear
domain; Granados et al. 2010 eq. 3 with w = 1 / var):

    X = sum_j w_j X_j / sum_j w_j,     var(X) = sum_j w_j^2 var_j / (sum_j w_j)^2.

The image is processed in strips of rows; inside a strip every frame is visited, so
accumulators stay in cache and each input byte is read once. Frames are read through
:mod:`pipeline.merge.sources`, so memory does not grow with the number of frames.

Per strip, optional stages run with all frames at hand: translation of each frame's
contribution (alignment), and the consistency test against a reference exposure
(deghosting). Pixels no frame can estimate follow explicit policies (see
:mod:`pipeline.merge.result`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.deghost.consistency import DeghostParams
from pipeline.merge.result import DARK, INVALID, SATURATED
from pipeline.merge.sources import FrameSource

#: Target bytes of one accumulator strip (fits in L2 with its temporaries).
STRIP_BYTES = 1 << 19


@dataclass
class FrameModel:
    """Per-channel look-up tables of one frame (all float32, indexed by code value).

    ``value`` X_j(z); ``weight`` w_j(z) >= 0; ``weighted`` w_j(z) X_j(z);
    ``wvar`` w_j(z)^2 var_j(z); ``var`` var_j(z). ``high``/``low`` mark codes at or
    beyond the clipping points (saturated / dark), as bool. For float frames the
    tables are None and ``float_noise=(a, b)`` gives var(v) = a v + b of the value
    v, with ``white`` the saturation value.
    """

    time: float
    value: list[np.ndarray] | None = None
    weight: list[np.ndarray] | None = None
    weighted: list[np.ndarray] | None = None
    wvar: list[np.ndarray] | None = None
    var: list[np.ndarray] | None = None
    high: list[np.ndarray] | None = None
    low: list[np.ndarray] | None = None
    sat_value: np.ndarray | None = None  # per channel: lower bound when clipped here
    float_noise: tuple[float, float] = (0.0, 1.0)
    white: float = np.inf
    noise_weights: bool = True


def _strip_rows(width: int, channels: int) -> int:
    return max(8, STRIP_BYTES // max(1, width * channels * 4))


def _float_arrays(v: np.ndarray, m: FrameModel) -> tuple[np.ndarray, ...]:
    """Value, weight, var, high, low, finite for a float channel strip."""
    v = v.astype(np.float32, copy=False)
    finite = np.isfinite(v)
    vv = np.where(finite, v, 0.0).astype(np.float32)
    a, b = m.float_noise
    high = finite & (vv >= m.white)
    low = finite & (vv <= 0)
    var_v = np.maximum(a * np.maximum(vv, 0) + b, 1e-30).astype(np.float32)
    t = np.float32(m.time)
    value = vv / t
    var = var_v / (t * t)
    ok = finite & ~high & ~low
    weight = np.where(ok, (1.0 / var) if m.noise_weights else 1.0, 0.0).astype(np.float32)
    return value, weight, var, high | ~finite & (v > 0), low, finite


def _channel_arrays(z: np.ndarray, m: FrameModel, c: int) -> tuple[np.ndarray, ...]:
    """Value, weight, var, high, low, finite of one channel strip of one frame."""
    if m.value is None:
        return _float_arrays(z, m)
    value = np.take(m.value[c], z)
    weight = np.take(m.weight[c], z)
    var = np.take(m.var[c], z)
    high = np.take(m.high[c], z)
    low = np.take(m.low[c], z)
    return value, weight, var, high, low, None


def _shift(arr: np.ndarray, dy: float, dx: float, y_off: int, out_rows: int) -> np.ndarray:
    """Translate a slab: out(y, x) = arr(y + y_off - dy, x - dx), zero outside."""
    import cv2

    if arr.dtype == bool:
        arr = arr.astype(np.uint8)
    integer = float(dy).is_integer() and float(dx).is_integer()
    M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy - y_off]], dtype=np.float64)
    flags = cv2.INTER_NEAREST if integer else cv2.INTER_LINEAR
    src = arr if arr.dtype != np.float64 else arr.astype(np.float32)
    return cv2.warpAffine(
        src, M, (arr.shape[1], out_rows), flags=flags, borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )  # fmt: skip


def _merge_u8_lut(sources, models, want_variance: bool) -> dict[str, np.ndarray] | None:
    """Fast path for 8-bit frames without shifts or deghosting: OpenCV's SIMD LUT.

    Per strip and frame, ``cv2.LUT`` maps all channels of the codes to the weighted
    value, the weight and (hat weights) w^2 var in one pass each; numpy accumulates
    in place. Returns None when the frames do not qualify.
    """
    import cv2

    H, W, C = sources[0].shape
    if C > 4 or not all(hasattr(s, "block") and np.dtype(s.dtype) == np.uint8 for s in sources):
        return None
    if any(m.value is None or len(m.weight[0]) != 256 for m in models):
        return None

    def table(arrs):
        return np.ascontiguousarray(np.stack(arrs, -1).reshape(1, 256, C), np.float32)

    luts = [(table(m.weighted), table(m.weight), table(m.wvar) if want_variance else None)
            for m in models]  # fmt: skip
    radiance = np.empty((H, W, C), np.float32)
    variance = np.empty((H, W, C), np.float32)
    flags = np.zeros((H, W), np.uint8)
    rows = _strip_rows(W, C)
    times = np.array([m.time for m in models])
    ends = (int(np.argmin(times)), int(np.argmax(times)))
    tiny = np.float32(np.finfo(np.float32).tiny)
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        h = y1 - y0
        num = np.zeros((h, W, C), np.float32)
        den = np.zeros((h, W, C), np.float32)
        q = np.zeros((h, W, C), np.float32) if want_variance else None
        edge = {}
        for j, (src, (la, lw, lq)) in enumerate(zip(sources, luts, strict=True)):
            z = np.ascontiguousarray(src.block(y0, y1))
            if j in ends:  # views: only read again if some pixel has no valid frame
                edge[j] = [z[:, :, c] for c in range(C)]
            zz = z if C in (1, 3, 4) else z[:, :, :1]
            num += cv2.LUT(zz, la).reshape(h, W, C)
            den += cv2.LUT(zz, lw).reshape(h, W, C)
            if q is not None:
                q += cv2.LUT(zz, lq).reshape(h, W, C)
        out = np.divide(num, np.maximum(den, tiny))
        var = q / np.maximum(den * den, tiny) if q is not None else 1.0 / np.maximum(den, tiny)
        empty = den <= 0
        f = np.zeros((h, W), np.uint8)
        if empty.any():
            o, v, e = (np.moveaxis(a, -1, 0) for a in (out, var, empty))
            o, v = o.copy(), v.copy()
            _fill_empty(o, v, f, e, np.ones_like(e), models, edge, None, ends)
            out, var = np.moveaxis(o, 0, -1), np.moveaxis(v, 0, -1)
        radiance[y0:y1] = out
        variance[y0:y1] = var
        flags[y0:y1] = f
    return {"radiance": radiance, "variance": variance, "flags": flags}


def merge_strips(
    sources: Sequence[FrameSource],
    models: Sequence[FrameModel],
    *,
    shifts: Sequence[tuple[float, float]] | None = None,
    deghost: DeghostParams | None = None,
    want_variance: bool = True,
) -> dict[str, np.ndarray]:
    """Merge frames strip by strip.

    Parameters
    ----------
    sources : sequence of FrameSource
        Frame sources, all of one shape (H, W, C).
    models : sequence of FrameModel
        The per-frame look-up tables, same order.
    shifts : sequence of (dy, dx), optional
        Per-frame translations to apply, pixels.
    deghost : DeghostParams, optional
        Consistency-test parameters; None skips the test.
    want_variance : bool
        Accumulate sum w^2 var (hat weights); noise weights give var = 1 / sum w.

    Returns
    -------
    dict
        ``radiance`` (H, W, C) float32, ``variance`` (H, W, C) float32, ``flags``
        (H, W) uint8, and with ``deghost``: ``consistent`` (H, W, C) float32 (the
        merge of the frames consistent with the reference) and ``ghost_count``
        (H, W) uint8 (frames rejected per pixel).
    """
    H, W, C = sources[0].shape
    moved0 = shifts is not None and any(dy != 0 or dx != 0 for dy, dx in shifts)
    if not moved0 and deghost is None:
        fast_u8 = _merge_u8_lut(sources, models, want_variance)
        if fast_u8 is not None:
            return fast_u8
    times = np.array([m.time for m in models])
    j_short = int(np.argmin(times))
    j_long = int(np.argmax(times))
    moved = shifts is not None and any(dy != 0 or dx != 0 for dy, dx in shifts)
    fast = not moved and deghost is None and all(m.value is not None for m in models)
    radiance = np.empty((H, W, C), np.float32)
    variance = np.empty((H, W, C), np.float32)
    flags = np.zeros((H, W), np.uint8)
    consistent = np.empty((H, W, C), np.float32) if deghost is not None else None
    ghost_count = np.zeros((H, W), np.uint8) if deghost is not None else None
    rows = _strip_rows(W, C)
    tiny = np.float32(np.finfo(np.float32).tiny)
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        h = y1 - y0
        num = np.zeros((C, h, W), np.float32)
        den = np.zeros((C, h, W), np.float32)
        q = np.zeros((C, h, W), np.float32) if want_variance else None
        any_finite = np.zeros((C, h, W), bool)
        tmp = np.empty((h, W), np.float32)
        edge: dict[int, list[np.ndarray]] = {}
        if fast:
            for j, (src, m) in enumerate(zip(sources, models, strict=True)):
                chans = src.channels(y0, y1)
                if j in (j_short, j_long):
                    edge[j] = [np.array(ch) for ch in chans]
                for c, z in enumerate(chans):
                    np.take(m.weighted[c], z, out=tmp)
                    num[c] += tmp
                    np.take(m.weight[c], z, out=tmp)
                    den[c] += tmp
                    if q is not None:
                        np.take(m.wvar[c], z, out=tmp)
                        q[c] += tmp
            any_finite[:] = True
            per_frame = None
        else:
            per_frame = []
            for j, (src, m) in enumerate(zip(sources, models, strict=True)):
                dy, dx = shifts[j] if shifts is not None else (0.0, 0.0)
                if dy or dx:
                    a = int(max(0, np.floor(y0 - dy) - 1))
                    b = int(min(H, np.ceil(y1 - dy) + 2))
                    if b <= a:  # the shift moved this frame entirely off the strip
                        a, b = 0, 1
                    chans = src.channels(a, b)
                else:
                    a = y0
                    chans = src.channels(y0, y1)
                arrays = []
                for c, z in enumerate(chans):
                    value, weight, var, high, low, finite = _channel_arrays(z, m, c)
                    if finite is None:
                        finite = np.ones(z.shape, bool)
                    if dy or dx:
                        value = _shift(value, dy, dx, a - y0, h)
                        weight = _shift(weight, dy, dx, a - y0, h)
                        var = _shift(var, dy, dx, a - y0, h)
                        high = _shift(high, dy, dx, a - y0, h).astype(bool)
                        low = _shift(low, dy, dx, a - y0, h).astype(bool)
                        finite = _shift(finite, dy, dx, a - y0, h).astype(bool)
                    arrays.append((value, weight, var, high, low, finite))
                per_frame.append(arrays)
                for c, (value, weight, var, _, _, finite) in enumerate(arrays):
                    num[c] += weight * value
                    den[c] += weight
                    if q is not None:
                        q[c] += weight * weight * var
                    any_finite[c] |= finite
        out = num / np.maximum(den, tiny)
        var_out = q / np.maximum(den * den, tiny) if q is not None else 1.0 / np.maximum(den, tiny)
        f = np.zeros((h, W), np.uint8)
        empty = den <= 0
        if empty.any():
            _fill_empty(out, var_out, f, empty, any_finite, models, edge, per_frame,
                        (j_short, j_long))  # fmt: skip
        if deghost is not None and per_frame is not None:
            cons, gc = _consistency(per_frame, deghost, models, out)
            consistent[y0:y1] = np.moveaxis(cons, 0, -1)
            ghost_count[y0:y1] = gc
        radiance[y0:y1] = np.moveaxis(out, 0, -1)
        variance[y0:y1] = np.moveaxis(var_out, 0, -1)
        flags[y0:y1] = f
    result = {"radiance": radiance, "variance": variance, "flags": flags}
    if deghost is not None:
        result["consistent"] = consistent
        result["ghost_count"] = ghost_count
    return result


def _fill_empty(out, var_out, f, empty, any_finite, models, edge, per_frame, ends) -> None:  # noqa: PLR0917
    """Policies for pixels no frame could estimate (see :mod:`pipeline.merge.result`)."""
    j_short, j_long = ends
    C = out.shape[0]
    for c in range(C):
        e = empty[c]
        if not e.any():
            continue
        if per_frame is not None:
            _, _, _, high_s, _, _ = per_frame[j_short][c]
            value_l, _, var_l, _, low_l, _ = per_frame[j_long][c]
            value_s = per_frame[j_short][c][0]
        else:
            zs = edge[j_short][c]
            zl = edge[j_long][c]
            ms, ml = models[j_short], models[j_long]
            high_s = np.take(ms.high[c], zs)
            value_s = np.take(ms.value[c], zs)
            value_l = np.take(ml.value[c], zl)
            var_l = np.take(ml.var[c], zl)
            low_l = np.take(ml.low[c], zl)
        ms = models[j_short]
        lower = ms.sat_value[c] if ms.sat_value is not None else value_s
        sat = e & high_s
        dark = e & ~sat & low_l
        gap = e & ~sat & ~dark
        invalid = e & ~any_finite[c]
        out[c][sat] = np.broadcast_to(lower, out[c].shape)[sat]
        var_out[c][sat] = np.square(out[c][sat])  # a bound, not an estimate
        out[c][dark] = np.maximum(value_l[dark], 0.0)
        var_out[c][dark] = var_l[dark]
        # Dark in the shortest, clipped in the longest, nothing valid between: the
        # value lies between the two bounds; take their geometric mean.
        hi_b = np.maximum(value_s[gap], 0.0)
        lo_b = np.maximum(value_l[gap], 0.0)
        out[c][gap] = np.sqrt(hi_b * lo_b)
        var_out[c][gap] = np.square(hi_b - lo_b)
        out[c][invalid] = 0.0
        var_out[c][invalid] = 0.0
        f[sat] |= SATURATED
        f[dark] |= DARK
        f[gap & ~invalid] |= SATURATED | DARK
        f[invalid] |= INVALID


def _consistency(per_frame, params, models, out):
    """Merge of the frames consistent with the (local) reference exposure.

    The reference is ``params.reference``; where it is clipped or dark, the valid frame
    nearest to it in exposure time stands in. Frame j is inconsistent at a pixel when
    any channel differs from the reference by more than k sigma (from both frames'
    variances) plus ``rel_tol`` of the reference value.
    """
    C, h, W = out.shape
    times = np.array([m.time for m in models])
    r = params.reference
    order = np.argsort(np.abs(np.log(times) - np.log(times[r])), kind="stable")
    ref_v = np.zeros((C, h, W), np.float32)
    ref_var = np.zeros((C, h, W), np.float32)
    have = np.zeros((h, W), bool)
    for j in order:
        valid_all = np.ones((h, W), bool)
        for c in range(C):
            valid_all &= per_frame[j][c][1] > 0
        take = valid_all & ~have
        if take.any():
            for c in range(C):
                ref_v[c][take] = per_frame[j][c][0][take]
                ref_var[c][take] = per_frame[j][c][2][take]
            have |= take
    num = np.zeros((C, h, W), np.float32)
    den = np.zeros((C, h, W), np.float32)
    ghost = np.zeros((h, W), np.uint8)
    for j in range(len(per_frame)):
        bad = np.zeros((h, W), bool)
        valid = np.ones((h, W), bool)
        for c in range(C):
            value, weight, var, *_ = per_frame[j][c]
            valid &= weight > 0
            scale = params.scales[j] if params.scales is not None else 1.0
            tol = params.k_sigma * scale * np.sqrt(var + ref_var[c]) + params.rel_tol * ref_v[c]
            bad |= np.abs(value - ref_v[c]) > tol
        bad &= valid & have
        ghost += bad.astype(np.uint8)
        keep = ~bad
        for c in range(C):
            value, weight, *_ = per_frame[j][c]
            w = np.where(keep, weight, 0.0)
            num[c] += w * value
            den[c] += w
    cons = np.where(den > 0, num / np.maximum(den, np.finfo(np.float32).tiny), out)
    return cons.astype(np.float32), ghost


def sample_arrays(
    sources: Sequence[FrameSource], models: Sequence[FrameModel], step: int = 4
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Value, variance and validity (N, C) of every frame on a ``step`` subgrid."""
    H = sources[0].shape[0]
    values, variances, valid = [], [], []
    for src, m in zip(sources, models, strict=True):
        chans = src.channels(0, H)
        vs, vv, ok = [], [], []
        for c, z in enumerate(chans):
            value, weight, var, *_ = _channel_arrays(np.asarray(z)[::step, ::step], m, c)
            vs.append(value.ravel())
            vv.append(var.ravel())
            ok.append(weight.ravel() > 0)
        values.append(np.stack(vs, 1))
        variances.append(np.stack(vv, 1))
        valid.append(np.stack(ok, 1))
    return values, variances, valid


__all__ = ["FrameModel", "merge_strips", "sample_arrays"]
