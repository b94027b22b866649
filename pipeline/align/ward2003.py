"""Ward 2003: median threshold bitmaps for exposure-invariant translation.

G. Ward, "Fast, Robust Image Registration for Compositing High Dynamic Range
Photographs from Hand-Held Exposures", Journal of Graphics Tools 8(2), 2003:
threshold each grey frame at its median (the MTB is nearly invariant to exposure),
exclude pixels within ``tolerance`` of the median (noise), and find the shift that
minimises XOR(MTB_ref, shifted MTB) & both exclusion bitmaps, coarse to fine on an
image pyramid, testing the 9 neighbours of the doubled shift at each level (Sec. 2-3).

Sub-pixel refinement (not in the paper): at the finest level, an equiangular (V) fit
through the error at the best shift and its two neighbours on each axis gives the
fractional offset. A shift is reported as *detected* only when its magnitude reaches
``min_shift`` pixels on an axis; a rig-mounted bracket thus comes back as "no shift" and is never
resampled.

Beyond the paper, for brackets whose ends are mostly clipped (see
:func:`estimate_shifts`): each pair is thresholded at a common quantile of both
histograms where both frames are unclipped (the median when it is), and a frame that
shares little with the reference is registered to the registered frame it shares most
with, the shifts adding up; the coarsest level is searched over the whole reach, so a
small image whose pyramid stops early still finds large shifts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.align import _kernels


@dataclass
class Alignment:
    """Per-frame translations to the reference.

    ``shifts[j] = (dy, dx)`` in pixels: aligned_j(y, x) = frame_j(y - dy, x - dx).
    ``detected`` is False when every shift is below ``min_shift`` (nothing applied).
    """

    shifts: list[tuple[float, float]]
    detected: bool
    reference: int


def mtb(
    grey: np.ndarray, tolerance: float, threshold: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Median threshold bitmap and exclusion bitmap of a grey image (Sec. 2).

    ``threshold`` replaces the median (a value in ``grey``'s units): two frames of one
    scene thresholded at the same quantile of their histograms see the same contour.
    """
    med = threshold
    if med is None:
        lo, med, hi = (float(v) for v in np.percentile(grey, [2, 50, 98]))  # one partition
        if med <= lo or med >= hi:  # mostly clipped frame: threshold mid-way instead
            med = 0.5 * (lo + hi)
    return grey > med, np.abs(grey - med) > tolerance


def _downsample(img: np.ndarray) -> np.ndarray:
    """2x2 means (``0.25 * (a + b + c + d)``, float32), odd last row / column dropped."""
    h, w = img.shape[0] // 2, img.shape[1] // 2
    if img.dtype != np.float32:  # other dtypes keep numpy's arithmetic in their own type
        i = img[: 2 * h, : 2 * w]
        return 0.25 * (i[0::2, 0::2] + i[1::2, 0::2] + i[0::2, 1::2] + i[1::2, 1::2])
    out = np.empty((h, w), np.float32)
    _kernels.halve(img, out)
    return out


def _error(tb_r, eb_r, tb, eb, shift: tuple[int, int]) -> int:
    """XOR count of ``ref`` against ``img`` moved by ``shift``, both exclusions applied.

    Where the moved image has no pixel its exclusion bitmap is 0, so only the overlap
    can count: it is the only part visited (no shifted copies).
    """
    bits = (np.asarray(b, bool).view(np.uint8) for b in (tb_r, eb_r, tb, eb))
    return int(_kernels.xor_count(*bits, int(shift[0]), int(shift[1])))


def _errors(tb_r, eb_r, tb, eb, shifts: list[tuple[int, int]]) -> dict[tuple[int, int], int]:
    """:func:`_error` of several shifts in one compiled call: {shift: count}."""
    bits = (np.asarray(b, bool).view(np.uint8) for b in (tb_r, eb_r, tb, eb))
    counts = _kernels.xor_counts(*bits, np.asarray(shifts, np.int64).reshape(-1, 2))
    return {s: int(c) for s, c in zip(shifts, counts, strict=True)}


def _pyramid(grey: np.ndarray, levels: int) -> list[np.ndarray]:
    pyr = [grey]
    for _ in range(levels):
        pyr.append(_downsample(pyr[-1]))
    return pyr


def noise_sigma(grey: np.ndarray) -> float:
    """Robust per-pixel noise estimate: MAD of horizontal neighbour differences / sqrt 2.

    From at most :data:`STAT_SAMPLES` differences (whole rows, evenly spaced).
    """
    step = max(1, grey.size // STAT_SAMPLES)
    d = np.diff(grey[::step], axis=1).ravel()
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


#: Samples the robust statistics (noise, percentiles, thresholds) of a frame use.
STAT_SAMPLES = 1 << 16


def _sample(g: np.ndarray) -> np.ndarray:
    """At most about :data:`STAT_SAMPLES` pixels of ``g``, evenly spread, for statistics."""
    flat = g.reshape(-1)
    return flat[:: max(1, flat.size // STAT_SAMPLES)]


def _levels(shape: tuple[int, ...], max_shift: int) -> int:
    """Pyramid levels for ``max_shift``: no level under 32 pixels on its short side."""
    levels = max(0, int(np.floor(np.log2(max(max_shift, 1)))))
    while levels and min(shape) >> levels < 32:
        levels -= 1
    return levels


def _level_bitmaps(
    grey: np.ndarray, tolerance: float, levels: int, threshold: float | None = None
) -> list[tuple]:
    """:func:`mtb` of every pyramid level, finest first (tolerance halved per level)."""
    pyr = _pyramid(grey, levels)
    return [mtb(pyr[lev], tolerance / 2**lev, threshold) for lev in range(levels + 1)]


def shift_between(
    ref: np.ndarray,
    img: np.ndarray,
    *,
    max_shift: int = 64,
    tolerance: float | tuple[float, float] = 4.0,
    min_gain: float = 0.15,
    start: tuple[int, int] | None = None,
    radius: int = 1,
    significance: bool = True,
    ref_bitmaps: list[tuple] | None = None,
    thresholds: tuple[float, float] | None = None,
) -> tuple[float, float]:
    """Translation (dy, dx) that registers grey ``img`` to grey ``ref`` (Sec. 3).

    ``tolerance`` is the exclusion band (one value, or one for ``ref`` and one for
    ``img``). The integer shift is kept only when it lowers the XOR error by at least
    ``min_gain`` (a fraction) against no shift. With ``start`` the pyramid is skipped:
    integer shifts within ``radius`` of ``start`` are searched at full resolution (the
    refinement of a search done on a downsampled copy). ``significance=False`` keeps
    the best shift without the significance tests (a coarse guess to be refined).
    ``ref_bitmaps`` are ``ref``'s own bitmaps, from :func:`_level_bitmaps` with the same
    tolerance (one level with ``start``), when several images are registered to it.
    ``thresholds`` (for ``ref``, for ``img``) replace the two medians (see :func:`mtb`).
    """
    tol_r, tol_i = (tolerance, tolerance) if np.isscalar(tolerance) else tolerance
    thr_r, thr_i = thresholds if thresholds is not None else (None, None)
    if start is not None:
        tb_r, eb_r = ref_bitmaps[0] if ref_bitmaps else mtb(ref, tol_r, thr_r)
        tb, eb = mtb(img, tol_i, thr_i)
        sy, sx = int(start[0]), int(start[1])
        window = range(-radius, radius + 1)
        errors = _errors(tb_r, eb_r, tb, eb, [(sy + a, sx + b) for a in window for b in window])
        dy, dx = min(errors, key=lambda k: (errors[k], abs(k[0]) + abs(k[1])))
        return _subpixel(tb_r, eb_r, tb, eb, dy, dx, errors, min_gain, significance)
    levels = _levels(ref.shape, max_shift)
    bits_r = ref_bitmaps or _level_bitmaps(ref, tol_r, levels, thr_r)
    bits_i = _level_bitmaps(img, tol_i, levels, thr_i)
    dy, dx, _ = _search(bits_r, bits_i, levels, reach=max_shift, min_gain=min_gain,
                        significance=significance)  # fmt: skip
    return dy, dx


def _subpixel(  # noqa: PLR0917
    tb_r, eb_r, tb, eb, dy, dx, errors, min_gain, significance=True
) -> tuple[float, float]:
    """Significance test of the integer shift, then the V-apex sub-pixel offset."""

    def err(a: int, b: int) -> float:
        if (a, b) not in errors:
            errors[(a, b)] = _error(tb_r, eb_r, tb, eb, (a, b))
        return float(errors[(a, b)])

    # An integer shift must earn its place: against no shift it lowers the XOR count
    # by ``min_gain`` and by three standard deviations of a count (sqrt e0): noisy or
    # nearly flat bitmaps otherwise "find" a pixel or two from a handful of pixels.
    e0, e_best = err(0, 0), err(dy, dx)
    gain = e0 - e_best
    if significance and (dy, dx) != (0, 0) and (gain < min_gain * e0 or gain < 3.0 * np.sqrt(e0)):
        dy = dx = 0

    def vertex(em: float, e0: float, ep: float) -> float:
        # The XOR count grows like |shift - s0| near its minimum (a V, not a parabola):
        # the equiangular line fit gives the offset of the V's apex.
        rise = max(em, ep) - e0
        if rise <= 0 or (significance and (dy, dx) == (0, 0) and rise < 3.0 * np.sqrt(e0)):
            return 0.0  # no V, or one a count's own noise could draw
        v = 0.5 * (em - ep) / rise
        # v = +-0.5 is a tie with a neighbour: trusted only next to a real (non-zero)
        # integer shift; around zero a tie is what noise does to the bitmaps.
        if abs(v) < 0.5 or (abs(v) == 0.5 and (dy, dx) != (0, 0)):
            return float(v)
        return 0.0

    fy = vertex(err(dy - 1, dx), err(dy, dx), err(dy + 1, dx))
    fx = vertex(err(dy, dx - 1), err(dy, dx), err(dy, dx + 1))
    return dy + fy, dx + fx


def central_window(shape: tuple[int, int], max_pixels: int) -> tuple[slice, slice]:
    """Rows and columns of the central crop of at most ``max_pixels`` (at least 32 a side)."""
    H, W = shape[:2]
    f = min(1.0, float(np.sqrt(max_pixels / max(H * W, 1))))
    h, w = max(32, int(H * f)), max(32, int(W * f))
    y0, x0 = (H - h) // 2, (W - w) // 2
    return slice(max(0, y0), y0 + h), slice(max(0, x0), x0 + w)


def _central_crop(grey: np.ndarray, max_pixels: int) -> np.ndarray:
    g = np.asarray(grey, np.float32)
    return g[central_window(g.shape, max_pixels)]


def _common_quantile(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """The histogram quantile at which to threshold two frames, and the usable band.

    ``a`` and ``b`` are each frame's (dark, bright) fractions: pixels within the
    exclusion band of its floor or its top. Quantiles between the larger dark fraction
    and one minus the larger bright fraction are unclipped in both frames (the band);
    the median is used when it lies well inside the band, else the nearest quantile
    that does (a short exposure's few unclipped highlights are then its contours).
    """
    lo, hi = max(a[0], b[0]), 1.0 - max(a[1], b[1])
    width = hi - lo
    return float(np.clip(0.5, lo + 0.25 * width, hi - 0.25 * width)), float(width)


#: Smallest fraction of pixels two frames must both see unclipped to be registered.
MIN_COMMON = 0.05

#: A frame is registered to the reference directly when they share this band (else to
#: the registered frame it shares the widest band with).
DIRECT_COMMON = 0.1


def estimate_shifts(
    greys: Sequence[np.ndarray],
    reference: int,
    *,
    times: Sequence[float] | None = None,
    max_shift: int = 64,
    min_shift: float = 0.5,
    tolerance: float | None = None,
    max_pixels: int = 2_000_000,
    refine_pixels: int = 500_000,
) -> Alignment:
    """Shifts of every grey frame to ``greys[reference]``.

    Each frame is registered to the reference (Ward 2003 Sec. 4) when the two share a
    wide band of unclipped pixels (:data:`DIRECT_COMMON`), else to the frame already
    registered that it shares the widest band with, and the shifts add up: frames are
    taken in order of exposure distance from the reference, so a short exposure that
    sees only the highlights is registered to its neighbour, which sees them too. Each
    pair is thresholded at one common quantile of both histograms, the median unless
    a frame is clipped there (:func:`_common_quantile`). A frame that shares fewer than
    :data:`MIN_COMMON` unclipped pixels with every registered frame cannot be measured:
    it takes the shift of the registered frame nearest in exposure.

    Parameters
    ----------
    greys : sequence of ndarray
        Grey images (any scale; codes or linear), all one shape.
    reference : int
        Index of the reference frame.
    times : sequence of float, optional
        Exposure times, seconds (the chain order); default: order by mean grey.
    max_shift : int
        Largest shift searched per link of the chain, pixels.
    min_shift : float
        A shift below this on both axes is "not detected" (reported as 0), for each
        link of the chain and for the total.
    tolerance : float, optional
        Exclusion band around the threshold; default 1.5% of the reference's grey range
        (each frame's band also covers 3 sigma of its own noise).
    max_pixels : int
        The search runs on a 2^k downsampled copy at most this big; shifts are scaled
        back and refined at full resolution on a central crop of ``refine_pixels``.
    refine_pixels : int
        Size of that crop.
    """
    ref = np.asarray(greys[reference], np.float32)
    scale = search_scale(ref.shape, max_pixels)

    def prep(g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, np.float32)
        s = scale
        while s > 1:
            g = _downsample(g)
            s //= 2
        return g

    window = central_window(ref.shape, refine_pixels)
    return register(
        [prep(g) for g in greys],
        [np.asarray(g, np.float32)[window] for g in greys] if scale > 1 else None,
        scale,
        reference,
        times=times,
        max_shift=max_shift,
        min_shift=min_shift,
        tolerance=tolerance,
    )


def search_scale(shape: tuple[int, ...], max_pixels: int) -> int:
    """The power of two a frame of ``shape`` is downsampled by for the search."""
    scale = 1
    while shape[0] * shape[1] / (scale * scale) > max_pixels:
        scale *= 2
    return scale


def register(
    small: Sequence[np.ndarray],
    crops: Sequence[np.ndarray] | None,
    scale: int,
    reference: int,
    *,
    times: Sequence[float] | None = None,
    max_shift: int = 64,
    min_shift: float = 0.5,
    tolerance: float | None = None,
) -> Alignment:
    """:func:`estimate_shifts` from the frames already downsampled by ``scale``.

    ``small`` are the greys halved ``log2(scale)`` times (as :func:`_downsample`
    does), ``crops`` the full-resolution greys of one central window (None when
    ``scale`` is 1): callers that can produce both in one pass over the frames skip
    the full-size grey images.
    """
    stats = [_sample(g) for g in small]
    tol = tolerance if tolerance is not None else 0.015 * float(np.ptp(small[reference]) or 1.0)
    # Each bitmap also excludes what its own noise can flip (3 sigma): a dark, noisy
    # frame must not produce a confident but random shift.
    tols = [max(tol, 3.0 * noise_sigma(g)) for g in small]
    clipped = []
    for g in stats:
        # The floor and top from percentiles, not min / max: film fog and grain, or a
        # few hot pixels, put the extremes far outside where the clipped pixels sit.
        # Within two bands of either counts as clipped: a threshold closer would put
        # one side of its exclusion band in the floor's noise (film fog ranks pixels
        # at random). The band here is the range-based one only: a noise estimate from
        # neighbour differences also counts texture and would call a flat image clipped.
        lo_v, hi_v = (float(v) for v in np.percentile(g, [0.1, 99.9]))
        clipped.append((float(np.mean(g <= lo_v + 2 * tol)), float(np.mean(g >= hi_v - 2 * tol))))
    search = max(1, max_shift // scale)
    levels = _levels(small[reference].shape, search)
    pyramids: dict[int, list[np.ndarray]] = {}

    def pyramid(j: int) -> list[np.ndarray]:
        if j not in pyramids:
            pyramids[j] = _pyramid(small[j], levels)
        return pyramids[j]

    key = np.log(np.asarray(times, np.float64)) if times is not None else \
        np.log(np.maximum([float(g.mean()) for g in stats], 1e-30))  # fmt: skip
    by_distance = np.argsort(np.abs(key - key[reference]), kind="stable")
    total: dict[int, tuple[float, float]] = {reference: (0.0, 0.0)}
    for j in (int(i) for i in by_distance if i != reference):
        bands = {k: _common_quantile(clipped[k], clipped[j]) for k in total}
        k = reference
        if bands[k][1] < DIRECT_COMMON:
            k = max(bands, key=lambda i: (bands[i][1], -abs(key[i] - key[j])))
        q, width = bands[k]
        if width < MIN_COMMON:  # nothing both frames see: the nearest frame's shift
            nearest = min(total, key=lambda i: abs(key[i] - key[j]))
            total[j] = total[nearest]
            continue
        thr = (float(np.quantile(stats[k], q)), float(np.quantile(stats[j], q)))
        bits_k = [mtb(p, tols[k] / 2**lev, thr[0]) for lev, p in enumerate(pyramid(k))]
        bits_j = [mtb(p, tols[j] / 2**lev, thr[1]) for lev, p in enumerate(pyramid(j))]
        dy, dx, cost = _search(bits_k, bits_j, levels, reach=search, significance=scale == 1)
        if k != reference:
            # Registered to another frame: also search around "j where the reference
            # is" (hand-held frames scatter about one position, so two frames can be
            # further apart than either is from the reference); keep the better fit.
            centre = (-total[k][0] / scale, -total[k][1] / scale)
            other = _search(bits_k, bits_j, levels, reach=search, significance=scale == 1,
                            centre=centre)  # fmt: skip
            if other[2] < cost:
                dy, dx, cost = other
        if scale > 1:
            # The downsampled search's sub-pixel offset is good to about half a coarse
            # pixel: refine within scale / 2 + 1 pixels at full resolution, on the crop.
            fk, fj = crops[k], crops[j]
            t_k = max(tol, 3.0 * noise_sigma(fk))
            t_j = max(tol, 3.0 * noise_sigma(fj))
            start = (round(dy * scale), round(dx * scale))
            dy, dx = shift_between(fk, fj, tolerance=(t_k, t_j), start=start,
                                   radius=max(1, scale // 2), thresholds=thr)  # fmt: skip
        if max(abs(dy), abs(dx)) < min_shift:  # each link a shift of its own: a chain
            dy = dx = 0.0  # of sub-pixel noise must not add up to a "detected" shift
        total[j] = (total[k][0] + dy, total[k][1] + dx)
    shifts: list[tuple[float, float]] = []
    for j in range(len(small)):
        dy, dx = total[j]
        if max(abs(dy), abs(dx)) < min_shift:
            dy = dx = 0.0
        shifts.append((float(dy), float(dx)))
    detected = any(s != (0.0, 0.0) for s in shifts)
    return Alignment(shifts=shifts, detected=detected, reference=reference)


def _search(
    bits_r: list[tuple],
    bits_i: list[tuple],
    levels: int,
    *,
    reach: int,
    significance: bool,
    min_gain: float = 0.15,
    centre: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float, int]:
    """Coarse to fine on level bitmaps (finest first), around ``centre`` (Sec. 3).

    The coarsest level is searched over every shift within ``reach`` pixels (of the
    finest level; at least the 3x3 neighbourhood), each finer level over the 3x3
    neighbours of the doubled shift: a small image, whose pyramid must stop early,
    still reaches ``reach``. Returns the shift (after the significance and sub-pixel
    steps of :func:`_subpixel`) and the XOR count at its integer part.
    """
    top = max(1, min(-(-int(reach) // 2**levels), 8))
    ry = rx = 0  # the search's offset from the centre, at the current level's scale
    errors: dict = {}
    dy = dx = 0
    for lev in range(levels, -1, -1):
        tb_r, eb_r = bits_r[lev]
        tb, eb = bits_i[lev]
        cy, cx = round(centre[0] / 2**lev), round(centre[1] / 2**lev)
        ry, rx = ry * 2, rx * 2
        window = range(-top, top + 1) if lev == levels else (-1, 0, 1)
        errors = _errors(tb_r, eb_r, tb, eb,
                         [(cy + ry + a, cx + rx + b) for a in window for b in window])  # fmt: skip
        dy, dx = min(errors, key=lambda k: (errors[k], abs(k[0]) + abs(k[1])))
        ry, rx = dy - cy, dx - cx
    tb_r, eb_r = bits_r[0]
    tb, eb = bits_i[0]
    fy, fx = _subpixel(tb_r, eb_r, tb, eb, dy, dx, errors, min_gain, significance)
    cost = errors.get((int(np.floor(fy + 0.5)), int(np.floor(fx + 0.5))))
    if cost is None:
        cost = _error(tb_r, eb_r, tb, eb, (int(np.floor(fy + 0.5)), int(np.floor(fx + 0.5))))
    return fy, fx, int(cost)


__all__ = [
    "Alignment",
    "central_window",
    "estimate_shifts",
    "mtb",
    "noise_sigma",
    "register",
    "search_scale",
    "shift_between",
]
