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

from pipeline.deghost.consistency import DeghostParams, consistency_test
from pipeline.merge.result import DARK, INVALID, SATURATED
from pipeline.merge.sources import FrameSource, MosaicSource

#: Target bytes of one accumulator strip (fits in L2 with its temporaries).
STRIP_BYTES = 1 << 19


@dataclass
class FrameModel:
    """Per-channel look-up tables of one frame (all float32, indexed by code value).

    ``value`` X_j(z); ``weight`` w_j(z) >= 0; ``weighted`` w_j(z) X_j(z);
    ``wvar`` w_j(z)^2 var_j(z); ``var`` var_j(z). ``high``/``low`` mark codes at or
    beyond the clipping points (saturated / dark), as bool. For float frames the
    tables are None and ``float_noise=(a, b)`` gives var(v) = a v + b of the value
    v, with ``white`` the saturation value. ``shared``: three-channel frames weigh
    every channel of a pixel alike, by the smallest of the channels' weights (see
    :func:`pipeline.merge._kernels.merge_lut_shared`).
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
    shared: bool = False  # one weight per pixel for all channels (see merge_lut_shared)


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


#: per-channel arrays of one frame on a strip: value, weight, var, high, low, finite
_FILL = (0.0, 0.0, 0.0, False, False, False)


def _frame_rows(src: FrameSource, m: FrameModel, r0: int, r1: int) -> list[list[np.ndarray]]:
    """The six per-channel arrays of source rows ``r0:r1``, any range.

    Rows outside the frame hold the fill of :data:`_FILL`: no weight, not finite.
    """
    H, W, C = src.shape
    a, b = max(0, r0), min(H, r1)
    out = [[np.full((r1 - r0, W), f, np.float32 if k < 3 else bool) for k, f in enumerate(_FILL)]
           for _ in range(C)]  # fmt: skip
    if b <= a:
        return out
    for c, z in enumerate(src.channels(a, b)):
        value, weight, var, high, low, finite = _channel_arrays(z, m, c)
        if finite is None:
            finite = True
        for k, arr in enumerate((value, weight, var, high, low, finite)):
            out[c][k][a - r0 : b - r0] = arr
    return out


def _columns(arr: np.ndarray, dx: int, fill) -> np.ndarray:
    """``out[:, x] = arr[:, x - dx]``, ``fill`` where ``x - dx`` is outside."""
    if dx == 0:
        return arr
    out = np.full(arr.shape, fill, arr.dtype)
    W = arr.shape[1]
    if abs(dx) < W:
        if dx > 0:
            out[:, dx:] = arr[:, : W - dx]
        else:
            out[:, : W + dx] = arr[:, -dx:]
    return out


def _shifted_arrays(
    src: FrameSource, m: FrameModel, shift: tuple[float, float], rows: tuple[int, int]
) -> list[tuple[np.ndarray, ...]]:
    """Per-channel (value, weight, var, high, low, finite) of a translated frame.

    On output rows ``rows = (y0, y1)``: out(y, x) = frame(y - dy, x - dx), ``shift =
    (dy, dx)`` in pixels.

    An integer shift moves the frame's own samples (each output sample is one input
    sample, exactly). A fractional shift interpolates bilinearly in the linear domain:
    with b_k the bilinear coefficients of the (up to four) neighbours, the value is
    sum b_k X_k, the variance sum b_k var_k and the weight sum b_k w_k, where every
    neighbour is usable (w_k > 0); a sample with a clipped, dark or out-of-frame
    neighbour gets no weight (one-sided extrapolation next to a clipped area would bias
    it; the other frames cover it). The clipped / dark masks, which only pick fill
    policies, come from the nearest neighbour. Outside the frame a sample has no weight
    and is not finite.
    """
    (dy, dx), (y0, y1) = shift, rows
    iy, ix = int(np.floor(dy)), int(np.floor(dx))
    fy, fx = float(dy) - iy, float(dx) - ix
    if fy == 0.0 and fx == 0.0:
        rows = _frame_rows(src, m, y0 - iy, y1 - iy)
        return [tuple(_columns(a, ix, f) for a, f in zip(ch, _FILL, strict=True)) for ch in rows]
    h = y1 - y0
    # Source rows y - iy - 1 .. y - iy for every output row y: one slab, one read.
    slab = _frame_rows(src, m, y0 - iy - 1, y1 - iy)
    terms = [(ry, rx, (fy if ry else 1.0 - fy) * (fx if rx else 1.0 - fx))
             for ry in (0, 1) for rx in (0, 1)]  # fmt: skip
    terms = [(ry, rx, np.float32(b)) for ry, rx, b in terms if b > 0]
    ny, nx = int(fy > 0.5), int(fx > 0.5)  # the nearest neighbour (ties: row y - iy)
    out = []
    for value, weight, var, high, low, finite in slab:

        def at(arr, ry, rx, fill):
            # out(y, x) = arr at source (y - iy - ry, x - ix - rx); slab row 0 = y0 - iy - 1
            return _columns(arr[1 - ry : 1 - ry + h], ix + rx, fill)

        wsum = np.zeros((h, value.shape[1]), np.float32)
        xsum = np.zeros_like(wsum)
        vsum = np.zeros_like(wsum)
        usable = np.ones(wsum.shape, bool)
        for ry, rx, b in terms:
            w = at(weight, ry, rx, 0.0)
            usable &= w > 0
            wsum += b * w
            xsum += b * at(value, ry, rx, 0.0)
            vsum += b * at(var, ry, rx, 0.0)
        out.append((
            np.where(usable, xsum, at(value, ny, nx, 0.0)),
            np.where(usable, wsum, np.float32(0.0)),
            np.where(usable, vsum, at(var, ny, nx, 0.0)),
            at(high, ny, nx, False),
            at(low, ny, nx, False),
            at(finite, ny, nx, False) | usable,
        ))  # fmt: skip
    return out


def _lut_tables(
    models: Sequence[FrameModel], channels: int, want_variance: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The frames' tables for the kernel: (w X + i w) complex64 and w^2 var float32.

    Both (J, C, K); the second is (J, C, 0) without ``want_variance``.
    """
    K = len(models[0].weight[0])
    wl = np.empty((len(models), channels, K), np.complex64)
    ql = np.empty((len(models), channels, K if want_variance else 0), np.float32)
    parts = wl.view(np.float32).reshape(len(models), channels, K, 2)
    for j, m in enumerate(models):
        for c in range(channels):
            parts[j, c, :, 0] = m.weighted[c]
            parts[j, c, :, 1] = m.weight[c]
            if want_variance:
                ql[j, c] = m.wvar[c]
    return wl, ql


def _kernel_blocks(sources: Sequence[FrameSource], y0: int, y1: int, mosaic: bool) -> tuple:
    """C-contiguous rows ``y0:y1`` of every frame (views where the frame allows)."""
    if mosaic:
        return tuple(np.ascontiguousarray(s.mosaic[2 * y0 : 2 * y1]) for s in sources)
    out = []
    for s in sources:
        b = s.block(y0, y1) if hasattr(s, "block") else np.stack(s.channels(y0, y1), axis=-1)
        out.append(np.ascontiguousarray(b))
    return tuple(out)


def _value_tables(models, channels: int) -> np.ndarray:
    """(X, w, var, sqrt var) of every frame, channel and code: (J, C, K, 4) float32."""
    K = len(models[0].value[0])
    tab = np.empty((len(models), channels, K, 4), np.float32)
    for j, m in enumerate(models):
        for c in range(channels):
            tab[j, c, :, 0] = m.value[c]
            tab[j, c, :, 1] = m.weight[c]
            tab[j, c, :, 2] = m.var[c]
            tab[j, c, :, 3] = np.sqrt(tab[j, c, :, 2])  # float32, as numpy's sqrt(var)
    return tab


def _shared(models, channels: int) -> bool:
    """Whether the merge weighs every channel of a pixel alike (three-channel frames)."""
    return channels == 3 and all(m.shared and m.value is not None for m in models)


def _consistency_tables(models, params: DeghostParams, channels: int) -> tuple:
    """Arguments of ``_kernels.consistency_lut`` after the frames, the merge and outputs.

    (X, w, var, sqrt var) tables (J, C, K, 4), the reference's clipped/dark code bits (C, K), the
    upper bound of a dark reference code per channel (the reference's value at the
    code after its last dark code, as :func:`consistency_test`; inf if none), the
    reference, the frames by |log t_j - log t_r| (stable), k_sigma times each frame's
    noise scale (float32, as numpy rounds the product), and (bound_factor, rel_tol,
    1e-30, tiny, 1 if another frame has a valid negative value, well_exposed) float32.
    """
    J = len(models)
    tab = _value_tables(models, channels)
    K = tab.shape[2]
    r = params.reference
    mr = models[r]
    ref_hl = np.empty((channels, K), np.uint8)
    upper = np.full(channels, np.inf, np.float32)
    for c in range(channels):
        ref_hl[c] = np.asarray(mr.high[c], bool) | (np.asarray(mr.low[c], bool) << 1)
        dark_codes = np.flatnonzero(mr.low[c])
        if dark_codes.size and dark_codes[-1] + 1 < len(mr.value[c]):
            upper[c] = mr.value[c][dark_codes[-1] + 1]
    times = np.array([m.time for m in models])
    order = np.argsort(np.abs(np.log(times) - np.log(times[r])), kind="stable").astype(np.int64)
    scales = params.scales if params.scales is not None else (1.0,) * J
    ksig = np.array([params.k_sigma * scales[j] for j in range(J)], np.float32)
    others = np.arange(J) != r
    negative = bool(((tab[others, ..., 0] < 0) & (tab[others, ..., 1] > 0)).any())
    p = np.array([params.bound_factor, params.rel_tol, 1e-30, np.finfo(np.float32).tiny,
                  float(negative), params.well_exposed], np.float32)  # fmt: skip
    return tab, ref_hl, upper, np.int64(r), order, ksig, p


def _tables_cover_codes(sources, models) -> bool:
    """True for integer frames of one dtype whose models' tables cover every code.

    What the compiled kernels need: they index the tables by code without a check. Float
    frames, mixed dtypes and tables shorter than the dtype's range take the numpy path.
    """
    dtypes = {np.dtype(s.dtype) for s in sources}
    if len(dtypes) != 1 or next(iter(dtypes)).kind not in "ui":
        return False
    if any(m.value is None for m in models):
        return False
    return len(models[0].weight[0]) > int(np.iinfo(next(iter(dtypes))).max)


def _merge_kernel(
    sources, models, want_variance: bool, deghost: DeghostParams | None = None
) -> dict[str, np.ndarray] | None:
    """Integer frames without shifts: the fused kernels of ``_kernels``.

    In-memory frames are merged in one call (no copy); streamed or strided frames in
    strips, so memory still does not grow with the number of frames. Pixels with an
    empty channel get the policies of :func:`_fill_empty`, on those pixels only. With
    ``deghost`` the consistency test (``_kernels.consistency_lut``, the fused
    :func:`consistency_test`) runs on each strip after its merge.
    Returns None when the frames do not qualify (float frames, mixed dtypes).
    """
    from pipeline.merge import _kernels

    H, W, C = sources[0].shape
    if not _tables_cover_codes(sources, models):
        return None
    mosaic = all(isinstance(s, MosaicSource) for s in sources)
    if mosaic and C != 4:
        return None
    shared = not mosaic and _shared(models, C)
    if shared:
        tab = _value_tables(models, C)
    else:
        wl, ql = _lut_tables(models, C, want_variance)
    radiance = np.empty((H, W, C), np.float32)
    variance = np.empty((H, W, C), np.float32)
    flags = np.empty((H, W), np.uint8)
    whole = all(
        (s.mosaic if mosaic else getattr(s, "array", None)) is not None
        and (s.mosaic if mosaic else s.array).flags.c_contiguous
        for s in sources
    )
    rows = H if whole else max(64, _strip_rows(W, C))
    if mosaic:
        kernel = _kernels.merge_lut_mosaic
    else:
        kernel = _kernels.merge_lut_rgb if C == 3 else _kernels.merge_lut
    tiny = np.float32(np.finfo(np.float32).tiny)
    times = np.array([m.time for m in models])
    ends = (int(np.argmin(times)), int(np.argmax(times)))
    result = {"radiance": radiance, "variance": variance, "flags": flags, "finite": True}
    if deghost is not None:
        if mosaic:
            test = _kernels.consistency_lut_mosaic
        else:
            test = _kernels.consistency_lut_rgb if C == 3 else _kernels.consistency_lut
        tables = _consistency_tables(models, deghost, C)
    prefilter = deghost is not None and whole and not mosaic and H * W >= PREFILTER_PIXELS
    if deghost is not None and not prefilter:
        ghost = _ghost_outputs(H, W, C)
        result.update(ghost)
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        blocks = _kernel_blocks(sources, y0, y1, mosaic)
        out, var, f = radiance[y0:y1], variance[y0:y1], flags[y0:y1]
        flagged = (_kernels.merge_lut_shared(blocks, tab, out, var, f, tiny) if shared
                   else kernel(blocks, wl, ql, out, var, f, tiny))  # fmt: skip
        if flagged:
            _fill_flagged(out, var, f, blocks, models, ends=ends, mosaic=mosaic)
        if deghost is not None and not prefilter:
            test(blocks, *tables, out, *(g[y0:y1] for g in ghost.values()))
    if prefilter:
        if not _motion_candidates(test, blocks, tables, radiance, deghost):
            result["ghost_skipped"] = True  # nothing on the subgrid: no motion
            return result
        ghost = _ghost_outputs(H, W, C)
        result.update(ghost)
        test(blocks, *tables, radiance, *ghost.values())
    return result


#: In-memory brackets of at least this many pixels are first tested on a subgrid.
PREFILTER_PIXELS = 1 << 20
#: The subgrid's step, pixels, on each axis.
PREFILTER_STEP = 4


def _motion_candidates(test, blocks, tables, out, params: DeghostParams) -> bool:
    """Whether the consistency test on a ``PREFILTER_STEP`` subgrid leaves a chance of motion.

    That is, of :func:`pipeline.deghost.consistency.find_ghosts` finding a mask, whose
    rules are applied here to the subgrid, each one weaker than at full resolution:
    regions of tolerance rejections (8-connected on the subgrid, no opening, no least
    area) kept when at least half their samples reach ``min_excess``; bound violations
    kept when a neighbouring sample violates too (a violation must survive an opening
    ``bound_open_px`` wide, which an isolated sample 4 px from the next cannot). What
    is kept, were it a mask, must reach a quarter of ``min_fraction`` (the mask needs
    all of it at full resolution); else there is no motion and the full-resolution
    test, the ghost masks and their morphology are skipped.
    """
    import cv2

    k = PREFILTER_STEP
    sub = tuple(b[::k, ::k] for b in blocks)
    o = np.ascontiguousarray(out[::k, ::k])
    h, w, c = o.shape
    ghost = _ghost_outputs(h, w, c)
    test(sub, *tables, o, *ghost.values())
    rejected = (ghost["ghost_count"] > 0).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(rejected, connectivity=8)
    high = np.bincount(labels[ghost["ghost_excess"] >= params.min_excess], minlength=n)
    keep = 2 * high >= stats[:, cv2.CC_STAT_AREA]
    keep[0] = False
    kept = int(stats[keep, cv2.CC_STAT_AREA].sum())
    viol = ghost["ghost_violation"].astype(np.uint8)
    if viol.any():
        around = cv2.filter2D(viol, -1, np.ones((3, 3), np.float32),
                              borderType=cv2.BORDER_CONSTANT)  # fmt: skip
        kept += int(np.count_nonzero(viol & (around >= 2)))
    return kept >= 0.25 * params.min_fraction * h * w


#: :func:`consistency_test` output -> merge_strips result key (also the kernel's order)
_GHOST_KEYS = {
    "consistent": "consistent",
    "count": "ghost_count",
    "excess": "ghost_excess",
    "violation": "ghost_violation",
    "bound_only": "ghost_bound_only",
}


def _ghost_outputs(H: int, W: int, C: int) -> dict[str, np.ndarray]:
    """Full-size deghost outputs, in the order the consistency kernels write them."""
    dtypes = {"consistent": np.float32, "ghost_count": np.uint8, "ghost_excess": np.float32,
              "ghost_violation": bool, "ghost_bound_only": bool}  # fmt: skip
    return {name: np.zeros((H, W, C) if name == "consistent" else (H, W), dtypes[name])
            for name in _GHOST_KEYS.values()}  # fmt: skip


def _fill_flagged(out, var, flags, blocks, models, *, ends, mosaic: bool) -> None:
    """Apply :func:`_fill_empty` to the pixels the kernel flagged, in place."""
    from pipeline.merge._kernels import EMPTY_BIT

    W, C = out.shape[1:]
    idx = np.flatnonzero(flags)
    iy, ix = np.divmod(idx, W)
    empty = np.stack([(flags.ravel()[idx] & (EMPTY_BIT << c)) != 0 for c in range(C)])
    edge = {}
    for j in set(ends):
        b = blocks[j]
        if mosaic:
            edge[j] = [b[2 * iy + (c >> 1), 2 * ix + (c & 1)][None] for c in range(C)]
        else:
            edge[j] = [b[iy, ix, c][None] for c in range(C)]
    o = np.ascontiguousarray(out[iy, ix].T)[:, None, :]
    v = np.ascontiguousarray(var[iy, ix].T)[:, None, :]
    f = np.zeros((1, idx.size), np.uint8)
    _fill_empty(o, v, f, empty[:, None, :], np.ones_like(empty[:, None, :]), models, edge,
                None, ends)  # fmt: skip
    np.nan_to_num(o, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    np.nan_to_num(v, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    np.maximum(v, 0.0, out=v)
    out[iy, ix] = o[:, 0, :].T
    var[iy, ix] = v[:, 0, :].T
    flags[iy, ix] = f[0]


def merge_strips(
    sources: Sequence[FrameSource],
    models: Sequence[FrameModel],
    *,
    shifts: Sequence[tuple[float, float]] | None = None,
    deghost: DeghostParams | None = None,
    want_variance: bool = True,
    kernel: bool = True,
    strip_rows: int | None = None,
) -> dict[str, np.ndarray]:
    """Merge frames strip by strip.

    Parameters
    ----------
    sources : sequence of FrameSource
        Frame sources, all of one shape (H, W, C).
    models : sequence of FrameModel
        The per-frame look-up tables, same order.
    shifts : sequence of (dy, dx), optional
        Per-frame translations to apply, pixels: frame j contributes
        frame_j(y - dy, x - dx) at (y, x) (:class:`pipeline.align.ward2003.Alignment`),
        nothing where that falls outside it; fractional shifts interpolate in the
        linear domain (see :func:`_shifted_arrays`).
    deghost : DeghostParams, optional
        Consistency-test parameters; None skips the test.
    want_variance : bool
        Accumulate sum w^2 var (hat weights); noise weights give var = 1 / sum w.
    kernel : bool
        Integer frames without shifts go through the fused kernels of
        :mod:`pipeline.merge._kernels` (the merge in one pass, and with ``deghost``
        the consistency test in a second); False forces the general numpy strip path,
        which gives the same values to float32 rounding (the same ghost counts,
        violations and bound-only pixels exactly).
    strip_rows : int, optional
        Rows per strip of the numpy path (default: what fits in cache). Results do
        not depend on it.

    Returns
    -------
    dict
        ``radiance`` (H, W, C) float32, ``variance`` (H, W, C) float32, ``flags``
        (H, W) uint8, and with ``deghost``: ``consistent`` (H, W, C) float32 (the
        merge of the frames consistent with the reference), ``ghost_count`` (H, W)
        uint8 (frames rejected per pixel), ``ghost_excess`` (H, W) float32,
        ``ghost_violation`` and ``ghost_bound_only`` (H, W) bool (see
        :func:`pipeline.deghost.consistency.consistency_test`). ``finite`` True when the values
        are already known finite with variance >= 0 (the kernel guarantees it).
    """
    H, W, C = sources[0].shape
    moved = shifts is not None and any(dy != 0 or dx != 0 for dy, dx in shifts)
    # The consistency kernel keeps each pixel's bound violations as bits of an int64.
    if not moved and kernel and (deghost is None or len(models) <= 63):
        fused = _merge_kernel(sources, models, want_variance, deghost)
        if fused is not None:
            return fused
    times = np.array([m.time for m in models])
    j_short = int(np.argmin(times))
    j_long = int(np.argmax(times))
    radiance = np.empty((H, W, C), np.float32)
    variance = np.empty((H, W, C), np.float32)
    flags = np.zeros((H, W), np.uint8)
    ghost = _ghost_outputs(H, W, C) if deghost is not None else {}
    rows = strip_rows or _strip_rows(W, C)
    tiny = np.float32(np.finfo(np.float32).tiny)
    shared = _shared(models, C)
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        h = y1 - y0
        num = np.zeros((C, h, W), np.float32)
        den = np.zeros((C, h, W), np.float32)
        q = np.zeros((C, h, W), np.float32) if (want_variance or shared) else None
        if shared:  # sums with one weight per frame and pixel (merge_lut_shared)
            s_num = np.zeros((C, h, W), np.float32)
            s_q = np.zeros((C, h, W), np.float32)
            s_den = np.zeros((h, W), np.float32)
        any_finite = np.zeros((C, h, W), bool)
        edge: dict[int, list[np.ndarray]] = {}
        per_frame = []
        for j, (src, m) in enumerate(zip(sources, models, strict=True)):
            dy, dx = shifts[j] if shifts is not None else (0.0, 0.0)
            if dy or dx:
                arrays = _shifted_arrays(src, m, (dy, dx), (y0, y1))
            else:
                arrays = []
                for c, z in enumerate(src.channels(y0, y1)):
                    value, weight, var, high, low, finite = _channel_arrays(z, m, c)
                    if finite is None:
                        finite = np.ones(z.shape, bool)
                    arrays.append((value, weight, var, high, low, finite))
            per_frame.append(arrays)
            for c, (value, weight, var, _, _, finite) in enumerate(arrays):
                num[c] += weight * value
                den[c] += weight
                if q is not None:
                    q[c] += weight * weight * var
                any_finite[c] |= finite
            if shared:
                w = np.minimum(np.minimum(arrays[0][1], arrays[1][1]), arrays[2][1])
                ww = w * w
                s_den += w
                for c, (value, _, var, *_rest) in enumerate(arrays):
                    s_num[c] += w * value
                    s_q[c] += ww * var
        out = num / np.maximum(den, tiny)
        var_out = q / np.maximum(den * den, tiny) if q is not None else 1.0 / np.maximum(den, tiny)
        if shared:
            some = s_den > 0
            out = np.where(some, s_num / np.maximum(s_den, tiny), out)
            var_out = np.where(some, s_q / np.maximum(s_den * s_den, tiny), var_out)
        f = np.zeros((h, W), np.uint8)
        empty = den <= 0
        if empty.any():
            _fill_empty(out, var_out, f, empty, any_finite, models, edge, per_frame,
                        (j_short, j_long))  # fmt: skip
        if deghost is not None:
            test = consistency_test(per_frame, deghost, models, out)
            test["consistent"] = np.moveaxis(test["consistent"], 0, -1)
            for key, name in _GHOST_KEYS.items():
                ghost[name][y0:y1] = test[key]
        radiance[y0:y1] = np.moveaxis(out, 0, -1)
        variance[y0:y1] = np.moveaxis(var_out, 0, -1)
        flags[y0:y1] = f
    result = {"radiance": radiance, "variance": variance, "flags": flags}
    result.update(ghost)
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


def noise_ratio_samples(
    sources: Sequence[FrameSource], models: Sequence[FrameModel], reference: int, step: int = 4
) -> tuple[np.ndarray, np.ndarray] | None:
    """Disagreements that ``noise_scales`` takes the median of, in one compiled pass.

    Returns ``(ratios (J, N C), valid counts (J,))`` for
    :func:`pipeline.deghost.consistency.scales_from_ratios`: the subgrid and float32
    arithmetic of :func:`sample_arrays` followed by ``noise_scales``' ratio. None when
    the frames do not qualify (mosaics, float or streamed frames, tables shorter than
    the sample type's range): use those two then.
    """
    from pipeline.merge import _kernels

    arrays = [getattr(s, "array", None) for s in sources]
    if any(a is None or not a.flags.c_contiguous for a in arrays):
        return None
    if not _tables_cover_codes(sources, models):
        return None
    C = arrays[0].shape[2]
    if any(len(m.value) != C for m in models):
        return None
    value, var, weight = (np.stack([np.stack(getattr(m, name)) for m in models])
                          for name in ("value", "var", "weight"))  # fmt: skip
    H, W, _ = arrays[0].shape
    n = (-(-H // step)) * (-(-W // step)) * C
    ratios = np.empty((len(arrays), n), np.float32)
    counts = _kernels.noise_ratios(tuple(arrays), value, var, weight, reference, step, ratios)
    return ratios, counts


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
            zz = np.ascontiguousarray(np.asarray(z)[::step, ::step])
            if m.value is None:
                value, weight, var, *_ = _float_arrays(zz, m)
            else:  # the three tables the noise scales use, not all five
                value, weight, var = (np.take(t[c], zz) for t in (m.value, m.weight, m.var))
            vs.append(value.ravel())
            vv.append(var.ravel())
            ok.append(weight.ravel() > 0)
        values.append(np.stack(vs, 1))
        variances.append(np.stack(vv, 1))
        valid.append(np.stack(ok, 1))
    return values, variances, valid


__all__ = ["FrameModel", "merge_strips", "noise_ratio_samples", "sample_arrays"]
