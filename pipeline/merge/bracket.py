"""Merge a bracket of LDR (8/16-bit), linear float or raw frames into radiance."""

from __future__ import annotations

import time as _time
from collections.abc import Sequence

import numpy as np

from pipeline.align.ward2003 import (
    central_window,
    estimate_shifts,
    register,
    search_scale,
)
from pipeline.deghost.consistency import (
    DeghostParams,
    feather,
    find_ghosts,
    noise_scales,
    scales_from_ratios,
)
from pipeline.io.images import REC709_CHROMATICITIES
from pipeline.io.raw import RawFrame
from pipeline.merge import _kernels
from pipeline.merge.colour import apply_matrix, camera_chromaticities, rec709_from_camera
from pipeline.merge.engine import merge_strips, noise_ratio_samples, sample_arrays
from pipeline.merge.result import DARK, GHOST, SATURATED, MergeResult
from pipeline.merge.sources import ArraySource, FrameSource, MosaicSource
from pipeline.merge.weights import WEIGHTS, float_model, ldr_model, raw_model
from pipeline.response.curve import ResponseCurve, ResponseError
from rig.errors import DataError


class BracketError(DataError):
    """The frames of a bracket do not fit together (sizes, times, formats)."""


def _check_times(times: Sequence[float], n: int) -> np.ndarray:
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if t.size != n:
        raise BracketError(f"{t.size} exposure times for {n} frames")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise BracketError(f"exposure times must be finite and positive, got {t.tolist()}")
    return t


def _reference(times: np.ndarray) -> int:
    """The middle exposure (by time; ties broken by input order)."""
    order = np.argsort(times, kind="stable")
    return int(order[(len(order) - 1) // 2])


def _as_sources(frames: Sequence) -> list[FrameSource]:
    if len(frames) == 0:
        raise BracketError("no frames to merge")
    sources = [f if hasattr(f, "channels") and hasattr(f, "shape") and not isinstance(
        f, np.ndarray) else ArraySource(f) for f in frames]  # fmt: skip
    shapes = {s.shape for s in sources}
    if len(shapes) != 1:
        desc = ", ".join(f"{h}x{w}x{c}" for h, w, c in sorted(shapes))
        raise BracketError(
            f"frames differ in size ({desc}); a bracket must be one size: crop or resize them first"
        )
    dtypes = {np.dtype(s.dtype).kind for s in sources}
    if len(dtypes) != 1:
        raise BracketError("frames mix integer and float samples")
    return sources


def _grey(source: FrameSource) -> np.ndarray:
    """Mean of the colour channels (all four raw sites) as float32, for alignment.

    Integer frames go through one compiled pass (no sample can be NaN); float frames
    have NaN and infinities replaced by 0 first.
    """
    H, W, C = source.shape
    chans = source.channels(0, H)
    use = chans[: min(C, 3)] if C != 4 else chans
    if np.dtype(source.dtype).kind in "ui":
        g = np.empty((H, W), np.float32)
        _kernels.grey_mean(tuple(np.asarray(ch) for ch in use), g)
        return g
    g = np.zeros((H, W), np.float32)
    for ch in use:
        g += np.nan_to_num(np.asarray(ch, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    return g / max(1, len(use))


#: The alignment search runs on a copy downsampled to at most this many pixels.
ALIGN_PIXELS = 2_000_000
#: ... and refines at full resolution on a central crop of this many.
REFINE_PIXELS = 500_000


def _align(sources: Sequence[FrameSource], ref: int, t: np.ndarray):
    """Ward 2003 shifts of the frames' grey images (:mod:`pipeline.align.ward2003`).

    Integer frames go through one compiled pass per frame that makes the downsampled
    grey image the search runs on (and the central crop it refines on), to the bit
    what :func:`estimate_shifts` computes from full-size grey images, without them.
    """
    H, W, C = sources[0].shape
    if np.dtype(sources[0].dtype).kind not in "ui":
        return estimate_shifts([_grey(s) for s in sources], ref, times=t)
    scale = search_scale((H, W), ALIGN_PIXELS)
    k = scale.bit_length() - 1
    window = central_window((H, W), REFINE_PIXELS)
    small, crops = [], []
    for src in sources:
        chans = src.channels(0, H)
        use = tuple(np.asarray(ch) for ch in (chans[: min(C, 3)] if C != 4 else chans))
        g = np.empty((H >> k, W >> k), np.float32)
        _kernels.grey_downsampled(use, k, g)
        small.append(g)
        if scale > 1:
            crop = np.empty((window[0].stop - window[0].start, window[1].stop - window[1].start),
                            np.float32)  # fmt: skip
            _kernels.grey_mean(tuple(ch[window] for ch in use), crop)
            crops.append(crop)
    return register(small, crops if scale > 1 else None, scale, ref, times=t)


def _finish(
    parts: dict,
    *,
    deghost: str,
    params: DeghostParams | None,
    shifts: list[tuple[float, float]],
    info: dict,
) -> MergeResult:
    radiance = parts["radiance"]
    flags = parts["flags"]
    ghost_alpha = np.zeros(flags.shape, np.float32)
    blended = False
    if params is not None:
        if parts.get("ghost_skipped"):  # the subgrid test left no chance of motion
            mask = None
            info["deghost_test"] = "subgrid only (no candidates)"
        else:
            mask = find_ghosts(parts["ghost_count"], params, excess=parts.get("ghost_excess"),
                               violation=parts.get("ghost_violation"))  # fmt: skip
        info["motion_found"] = mask is not None
        if mask is not None:
            blended = True
            ghost_alpha = feather(mask, params.feather_px)
            a = ghost_alpha[:, :, None]
            radiance = radiance + a * (parts["consistent"] - radiance)
            flags = flags | np.where(mask, GHOST, 0).astype(np.uint8)
            bound = parts.get("ghost_bound_only")
            if bound is not None:  # only a lower bound survived there
                flags = flags | np.where(mask & bound, SATURATED, 0).astype(np.uint8)
    info["deghost"] = deghost
    variance = parts["variance"]
    if not (parts.get("finite") and not blended):
        # The numpy engine keeps values finite; this guards the contract cheaply
        # (isfinite is one pass, nan_to_num several). The fused kernel guarantees it
        # already (and no deghost blend ran), so its output skips these passes.
        for arr in (radiance, variance):
            if not np.isfinite(arr).all():
                np.nan_to_num(arr, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        np.maximum(variance, 0.0, out=variance)
    return MergeResult(
        radiance=np.ascontiguousarray(radiance, np.float32),
        variance=np.ascontiguousarray(variance, np.float32),
        flags=flags,
        ghost_mask=ghost_alpha,
        shifts=shifts,
        info=info,
    )


def _deghost_params(deghost, sources, models, ref, shifts) -> DeghostParams | None:
    """Consistency-test parameters with per-frame noise scales measured on a subgrid.

    The scales come from the median disagreement over the whole frame, which is robust
    to the few pixels a small (aligned) shift or a moving object changes.
    """
    if deghost != "auto" or len(sources) < 2:
        return None
    del shifts  # a sub-pixel residual does not move the median
    fused = noise_ratio_samples(sources, models, ref)
    if fused is not None:
        return DeghostParams(reference=ref, scales=scales_from_ratios(*fused, ref))
    values, variances, valid = sample_arrays(sources, models)
    return DeghostParams(reference=ref, scales=noise_scales(values, variances, valid, ref))


def _check_mode(name: str, value: str) -> None:
    if value not in ("auto", "off"):
        raise BracketError(f"{name} must be 'auto' or 'off', not {value!r}")


def merge(
    frames: Sequence[np.ndarray | FrameSource],
    times: Sequence[float],
    *,
    response: ResponseCurve | str | None = "auto",
    weights: str = "noise",
    align: str = "auto",
    deghost: str = "auto",
    white: float | None = None,
    sigma_codes: float = 1.0,
    shared_weights: bool = True,
) -> MergeResult:
    """Merge an LDR (8/16-bit) or linear float bracket into relative radiance.

    Parameters
    ----------
    frames : sequence of ndarray (H, W[, C]) or frame sources
        One size, one sample type. Integer frames are code values; float frames are
        linear values (NaN/Inf samples are ignored).
    times : sequence of float
        Exposure time per frame, seconds. Any order; duplicates are fine.
    response : ResponseCurve, "auto", "linear" or None
        The inverse response for integer frames; "auto" recovers it from this
        bracket (:func:`pipeline.response.recover_response`); "linear" (and None)
        treats codes as linear. Ignored for float frames.
    weights : "noise" or "hat"
        Noise-optimal (Granados et al. 2010) or Debevec-Malik hat weights.
    align : "auto" or "off"
        Ward 2003 MTB alignment, applied only when a shift is detected.
    deghost : "auto" or "off"
        Consistency test against the middle exposure, applied only where motion is
        found.
    white : float, optional
        Float frames: the value at which a sample is clipped (default: no clipping
        for float, i.e. the frames are already HDR; use 1.0 for normalised LDR floats).
    sigma_codes : float
        Noise of one code value, in codes (LDR variance scale).
    shared_weights : bool
        RGB integer frames: weigh the three channels of a pixel alike, by the smallest
        channel weight, so a frame clipped or dark in one channel gives that pixel
        nothing and a colour is never mixed from different exposures channel by
        channel (as OpenCV's MergeDebevec shares one weight); where no frame is valid
        in every channel, each channel falls back to its own weights. False weighs
        each channel on its own.

    Returns
    -------
    MergeResult
        Radiance in units of the response's relative exposure per second.

    Raises
    ------
    BracketError
        Frames of different sizes, bad times, unknown options.
    """
    if weights not in WEIGHTS:
        raise BracketError(f"weights must be one of {WEIGHTS}, not {weights!r}")
    _check_mode("align", align)
    _check_mode("deghost", deghost)
    sources = _as_sources(frames)
    t = _check_times(times, len(sources))
    info: dict = {"weights": weights, "frames": len(sources)}
    t0 = _time.perf_counter()
    is_float = np.dtype(sources[0].dtype).kind == "f"
    if is_float:
        models = [
            float_model(tj, white=np.inf if white is None else white, weights=weights) for tj in t
        ]
        info["response"] = "linear (float input)"
    else:
        code_max = int(np.iinfo(sources[0].dtype).max)
        curve = _resolve_response(response, sources, t, code_max)
        if curve.code_max != code_max:
            raise BracketError(
                f"the response covers codes 0..{curve.code_max} but the frames are "
                f"{np.dtype(sources[0].dtype).name} (0..{code_max})"
            )
        if curve.channels not in (1, sources[0].shape[2]):
            raise BracketError(
                f"the response has {curve.channels} channels, the frames {sources[0].shape[2]}"
            )
        models = [ldr_model(curve, tj, weights=weights, sigma_codes=sigma_codes) for tj in t]
        if curve.channels == 1 and sources[0].shape[2] > 1:
            for m in models:
                for name in ("value", "weight", "weighted", "wvar", "var", "high", "low"):
                    setattr(m, name, getattr(m, name) * sources[0].shape[2])
                m.sat_value = np.repeat(m.sat_value, sources[0].shape[2])
        for m in models:
            m.shared = shared_weights
        info["response"] = curve.method + (
            " (one curve for every channel)" if curve.info.get("channels") == "shared" else ""
        )
        if curve.info.get("fallback"):
            info["response_fallback"] = curve.info["fallback"]
        info["curve"] = curve
    ref = _reference(t)
    shifts = [(0.0, 0.0)] * len(sources)
    if align == "auto" and len(sources) > 1:
        alignment = _align(sources, ref, t)
        info["align_detected"] = alignment.detected
        if alignment.detected:
            shifts = alignment.shifts
    params = _deghost_params(deghost, sources, models, ref, shifts)
    parts = merge_strips(
        sources, models, shifts=shifts, deghost=params, want_variance=weights == "hat"
    )
    info["seconds"] = _time.perf_counter() - t0
    return _finish(parts, deghost=deghost, params=params, shifts=list(shifts), info=info)


def _resolve_response(response, sources, t, code_max) -> ResponseCurve:
    if isinstance(response, ResponseCurve):
        return response
    if response in (None, "linear"):
        from pipeline.response.curve import linear_response

        return linear_response(code_max, sources[0].shape[2])
    if response == "auto":
        from pipeline.response import recover_response

        if len(sources) < 2 or len(np.unique(t)) < 2:
            raise BracketError(
                "cannot recover a response from fewer than two distinct exposure times; "
                "pass --response FILE (or 'linear' for linear data)"
            )
        H = sources[0].shape[0]
        frames = [s.array if isinstance(s, ArraySource) else np.stack(s.channels(0, H), axis=-1)
                  for s in sources]  # fmt: skip
        return recover_response(frames, t)
    raise ResponseError(f"response must be a ResponseCurve, 'auto' or 'linear', not {response!r}")


# --------------------------------------------------------------------------- raw


def _raw_noise_pairs(planes, times, black, white):
    """(r, d, x) of each usable pair of consecutive exposures, for :func:`estimate_raw_noise`.

    ``r = t_2 / t_1`` (pairs with r <= 1.0001 or r > 16 are skipped), ``d = s_2 - r s_1``
    and ``x = s_2 + r^2 s_1`` over the samples clipped in neither frame (pairs with fewer
    than 1000 such samples are skipped); s are black-subtracted, white-normalised.
    """
    order = np.argsort(times)
    span = np.maximum(white - black, 1.0)
    for k in range(len(order) - 1):
        i, j = order[k], order[k + 1]
        r = times[j] / times[i]
        if r <= 1.0001 or r > 16:
            continue
        s1 = (planes[i].astype(np.float32) - black) / span
        s2 = (planes[j].astype(np.float32) - black) / span
        ok = (s2 < 0.9) & (s1 < 0.9) & (s2 > -0.05)
        d = (s2 - r * s1)[ok]
        if d.size >= 1000:
            yield r, d, (s2 + r * r * s1)[ok]


def estimate_raw_noise(
    planes: Sequence[np.ndarray], times: np.ndarray, black: np.ndarray, white: np.ndarray
) -> tuple[float, float]:
    """Poisson-Gaussian (a, b) of var(s) = a s + b from pairs of consecutive exposures.

    For two frames with ratio r = t_2 / t_1 of a static scene, d = s_2 - r s_1 has
    var(d) = a (s_2 + r^2 s_1) + b (1 + r^2) (Granados et al. 2010, Sec. 5, applied to
    frame differences). Robust per-bin variances (MAD) of d against that regressor give
    (a, b) by least squares. ``planes`` are (h, w, 4) site planes, subsampled.
    """
    rows, rhs = [], []
    for r, d, x in _raw_noise_pairs(planes, times, black, white):
        edges = np.quantile(x, np.linspace(0, 1, 21))
        idx = np.clip(np.searchsorted(edges, x) - 1, 0, 19).astype(np.int8)
        # Group the samples by bin once: a stable (radix) sort keeps each bin's samples
        # in their original order, so every bin's slice is what d[idx == b] would be.
        by_bin = np.argsort(idx, kind="stable")
        counts = np.bincount(idx, minlength=20)
        ends = np.cumsum(counts)
        d_b, x_b = d[by_bin], x[by_bin]
        for bnum in range(20):
            if counts[bnum] < 50:
                continue
            part = slice(ends[bnum] - counts[bnum], ends[bnum])
            db = d_b[part]
            mad = np.median(np.abs(db - np.median(db))) * 1.4826
            rows.append([float(np.mean(x_b[part])), 1.0 + r * r])
            rhs.append(mad * mad)
    if len(rows) < 2:
        return (1.0 / 4000.0, 1e-6)
    A, y = np.asarray(rows), np.asarray(rhs)
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    return (float(max(a, 1e-7)), float(max(b, 1e-10)))


def merge_raw(
    raws: Sequence[RawFrame],
    times: Sequence[float] | None = None,
    *,
    weights: str = "noise",
    align: str = "auto",
    deghost: str = "auto",
    noise: tuple[float, float] | None = None,
    white_balance: bool = True,
    colour: str | None = None,
) -> MergeResult:
    """Merge raw frames in the mosaic domain, then demosaic once.

    Parameters
    ----------
    raws : sequence of RawFrame
        Same sensor, same size.
    times : sequence of float, optional
        Exposure times in seconds; default: each frame's EXIF time.
    weights : str
        "noise" (Poisson-Gaussian, Granados et al. 2010) or "hat".
    align, deghost : str
        "auto" or "off" (shifts are in whole CFA periods of 2 px plus sub-pixel in the
        half-resolution site planes).
    noise : tuple of float, optional
        (a, b) of var(s) = a s + b for the signal s normalised to white - black;
        default: estimated from the stack (:func:`estimate_raw_noise`).
    white_balance : bool
        Apply the as-shot multipliers of the reference frame after the merge.
    colour : {"rec709", "camera"}, optional
        Output primaries. ``"rec709"``: linear Rec. 709 / sRGB (D65) through the raw
        file's colour matrix (:mod:`pipeline.merge.colour`); ``"camera"``: the
        camera's own RGB. Default: Rec. 709 when white-balancing and the file carries
        a colour matrix, camera RGB otherwise. ``info["colour_space"]`` and
        ``info["chromaticities"]`` say which (the EXR writers record the latter).

    Returns
    -------
    MergeResult
        Radiance in units of white-level fractions per second (white-balanced unless
        ``white_balance=False``). Each CFA channel is clipped, before white balance,
        at the level where the first channel saturates in the shortest frame:
        saturated highlights come out neutral, not magenta. Colours outside the
        Rec. 709 gamut are clipped at zero, as in dcraw.
    """
    if weights not in WEIGHTS:
        raise BracketError(f"weights must be one of {WEIGHTS}, not {weights!r}")
    _check_mode("align", align)
    _check_mode("deghost", deghost)
    if colour not in (None, "rec709", "camera"):
        raise BracketError(f"colour must be 'rec709' or 'camera', not {colour!r}")
    if len(raws) == 0:
        raise BracketError("no frames to merge")
    if times is None:
        missing = [i for i, r in enumerate(raws) if not r.exposure_time]
        if missing:
            raise BracketError(f"raw frames {missing} carry no exposure time; pass times")
        times = [r.exposure_time for r in raws]
    t = _check_times(times, len(raws))
    shapes = {r.shape for r in raws}
    if len(shapes) != 1:
        raise BracketError(f"raw frames differ in size: {sorted(shapes)}")
    cfa = raws[0].cfa
    if any(not np.array_equal(r.cfa, cfa) for r in raws):
        raise BracketError("raw frames have different CFA layouts")
    t0 = _time.perf_counter()
    sources = [MosaicSource(r.mosaic) for r in raws]
    dtype = np.result_type(*[r.mosaic.dtype for r in raws])
    if dtype.kind == "u" and dtype.itemsize <= 2:
        code_max = int(np.iinfo(dtype).max)  # tables over every code: no pass to size them
    else:
        code_max = int(max(int(r.white_level.max()) for r in raws))
        code_max = max(code_max, int(max(int(r.mosaic.max()) for r in raws)))
    info: dict = {"weights": weights, "frames": len(raws), "response": "linear (raw)"}
    blacks = [r.black_level.reshape(4) for r in raws]
    whites = [r.white_level.reshape(4) for r in raws]
    if noise is None:
        sub = [np.stack([c[::4, ::4] for c in s.channels(0, s.shape[0])], -1) for s in sources]
        noise = estimate_raw_noise(sub, t, blacks[0], whites[0])
    info["noise"] = noise
    models = [
        raw_model(tj, b, w, noise=noise, weights=weights, code_max=code_max)
        for tj, b, w in zip(t, blacks, whites, strict=True)
    ]
    ref = _reference(t)
    shifts = [(0.0, 0.0)] * len(raws)
    if align == "auto" and len(raws) > 1:
        greens = [0.5 * (np.asarray(s.channels(0, s.shape[0])[g], np.float32)
                         + np.asarray(s.channels(0, s.shape[0])[g2], np.float32))
                  for s in sources
                  for g, g2 in [_green_sites(cfa)]]  # fmt: skip
        alignment = estimate_shifts(greens, ref, times=t)
        info["align_detected"] = alignment.detected
        if alignment.detected:
            shifts = alignment.shifts
    params = _deghost_params(deghost, sources, models, ref, shifts)
    parts = merge_strips(
        sources, models, shifts=shifts, deghost=params, want_variance=weights == "hat"
    )
    # Dark: below one read-noise sigma even in the longest frame.
    floor = np.sqrt(noise[1]) / t.max()
    _kernels.mark_below(parts["radiance"], parts["flags"], np.float32(floor), np.uint8(DARK))
    result_planes = _finish(parts, deghost=deghost, params=params, shifts=list(shifts), info=info)
    wb = raws[ref].wb_multipliers if white_balance else np.ones(3)
    rgb, var, flags = _develop(result_planes, cfa, wb, t.min())
    rgb, var = _to_output_colour(
        rgb, var, raws[ref].color_matrix, colour, white_balance=white_balance, info=info
    )
    if info.get("motion_found"):
        ghost = np.repeat(np.repeat(result_planes.ghost_mask, 2, axis=0), 2, axis=1)
    else:
        ghost = np.zeros(flags.shape, np.float32)
    info["seconds"] = _time.perf_counter() - t0
    return MergeResult(
        radiance=rgb, variance=var, flags=flags, ghost_mask=ghost,
        shifts=[(2 * dy, 2 * dx) for dy, dx in result_planes.shifts], info=info,
    )  # fmt: skip


def _to_output_colour(rgb, var, color_matrix, colour, *, white_balance, info):
    """Camera RGB to the output primaries (see ``merge_raw``'s ``colour``)."""
    cm = np.asarray(color_matrix, np.float64)
    known = cm.shape == (3, 3) and np.all(np.isfinite(cm)) and not np.allclose(cm, np.eye(3))
    if colour is None:
        colour = "rec709" if white_balance and known else "camera"
    if colour == "rec709":
        if not white_balance:
            raise BracketError("colour='rec709' needs white_balance=True (the matrix assumes it)")
        if not known:
            raise BracketError("the raw files carry no colour matrix: use colour='camera'")
        m = rec709_from_camera(cm)
        rgb = apply_matrix(rgb, m)
        np.maximum(rgb, 0.0, out=rgb)
        var = apply_matrix(var, m * m)  # channels independent: var(sum a x) = sum a^2 var
        info["colour_space"] = "rec709"
        info["chromaticities"] = REC709_CHROMATICITIES
    else:
        info["colour_space"] = "camera"
        info["chromaticities"] = camera_chromaticities(cm) if known else None
    return rgb, var


def _green_sites(cfa: np.ndarray) -> tuple[int, int]:
    g = [i for i, c in enumerate(np.asarray(cfa).reshape(4)) if c == 1]
    return (g[0], g[-1])


def _develop(
    res: MergeResult, cfa: np.ndarray, wb: np.ndarray, t_min: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip each CFA channel before white balance, white-balance, demosaic once.

    Each site is clipped at the level where the first channel saturates in the
    shortest frame (``1 / t_min`` scaled by the white-balance ratio), multiplied by
    its colour's gain, and the mosaic demosaiced once (Malvar-He-Cutler). Variance
    per output channel: that colour's site variance times the gain squared (mean of
    the two green sites), repeated over each 2x2 cell; interpolated values are no
    noisier. Returns (rgb, variance, flags) at full resolution.
    """
    colour = np.asarray(cfa).reshape(4).astype(np.int64)
    wb = np.asarray(wb, np.float64)
    top = 1.0 / t_min  # full scale of the shortest frame
    cap = np.array([top * wb.min() / wb[c] for c in colour], np.float32)
    gain = np.array([wb[c] for c in colour], np.float32)
    gain2 = np.array([wb[c] ** 2 for c in colour], np.float32)
    h, w = res.radiance.shape[:2]
    padded = np.empty((2 * h + 4, 2 * w + 4), np.float32)
    _kernels.balance_to_mosaic(np.ascontiguousarray(res.radiance), cap, gain, padded)
    _kernels.reflect_border(padded)
    rgb = np.empty((2 * h, 2 * w, 3), np.float32)
    _kernels.demosaic_padded(padded, colour, rgb, np.float32(0.0))
    del padded
    var = np.empty((2 * h, 2 * w, 3), np.float32)
    flags = np.empty((2 * h, 2 * w), np.uint8)
    _kernels.expand_sites(np.ascontiguousarray(res.variance), np.ascontiguousarray(res.flags),
                          colour, gain2, var, flags)  # fmt: skip
    return rgb, var, flags


__all__ = ["BracketError", "estimate_raw_noise", "merge", "merge_raw"]
