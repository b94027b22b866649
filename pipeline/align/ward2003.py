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
``min_shift`` pixels; a rig-mounted bracket thus comes back as "no shift" and is never
resampled.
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


def mtb(grey: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Median threshold bitmap and exclusion bitmap of a grey image (Sec. 2)."""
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


def _pyramid(grey: np.ndarray, levels: int) -> list[np.ndarray]:
    pyr = [grey]
    for _ in range(levels):
        pyr.append(_downsample(pyr[-1]))
    return pyr


def noise_sigma(grey: np.ndarray) -> float:
    """Robust per-pixel noise estimate: MAD of horizontal neighbour differences / sqrt 2."""
    d = np.diff(grey[:, ::1], axis=1).ravel()
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def _levels(shape: tuple[int, ...], max_shift: int) -> int:
    """Pyramid levels for ``max_shift``: no level under 32 pixels on its short side."""
    levels = max(0, int(np.floor(np.log2(max(max_shift, 1)))))
    while levels and min(shape) >> levels < 32:
        levels -= 1
    return levels


def _level_bitmaps(grey: np.ndarray, tolerance: float, levels: int) -> list[tuple]:
    """:func:`mtb` of every pyramid level, finest first (tolerance halved per level)."""
    pyr = _pyramid(grey, levels)
    return [mtb(pyr[lev], tolerance / 2**lev) for lev in range(levels + 1)]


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
    """
    tol_r, tol_i = (tolerance, tolerance) if np.isscalar(tolerance) else tolerance
    if start is not None:
        tb_r, eb_r = ref_bitmaps[0] if ref_bitmaps else mtb(ref, tol_r)
        tb, eb = mtb(img, tol_i)
        sy, sx = int(start[0]), int(start[1])
        window = range(-radius, radius + 1)
        errors = {(sy + a, sx + b): _error(tb_r, eb_r, tb, eb, (sy + a, sx + b))
                  for a in window for b in window}  # fmt: skip
        dy, dx = min(errors, key=lambda k: (errors[k], abs(k[0]) + abs(k[1])))
        return _subpixel(tb_r, eb_r, tb, eb, dy, dx, errors, min_gain, significance)
    levels = _levels(ref.shape, max_shift)
    bits_r = ref_bitmaps or _level_bitmaps(ref, tol_r, levels)
    bits_i = _level_bitmaps(img, tol_i, levels)
    dy = dx = 0
    errors = {}
    for lev in range(levels, -1, -1):
        tb_r, eb_r = bits_r[lev]
        tb, eb = bits_i[lev]
        dy, dx = dy * 2, dx * 2
        errors = {
            (dy + a, dx + b): _error(tb_r, eb_r, tb, eb, (dy + a, dx + b))
            for a in (-1, 0, 1)
            for b in (-1, 0, 1)
        }
        dy, dx = min(errors, key=lambda k: (errors[k], abs(k[0]) + abs(k[1])))
    # Sub-pixel: parabola through the neighbours at the finest level (the loop ends there).
    return _subpixel(tb_r, eb_r, tb, eb, dy, dx, errors, min_gain, significance)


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


def _central_crop(grey: np.ndarray, max_pixels: int) -> np.ndarray:
    g = np.asarray(grey, np.float32)
    H, W = g.shape
    f = min(1.0, float(np.sqrt(max_pixels / max(H * W, 1))))
    h, w = max(32, int(H * f)), max(32, int(W * f))
    y0, x0 = (H - h) // 2, (W - w) // 2
    return g[max(0, y0) : y0 + h, max(0, x0) : x0 + w]


def estimate_shifts(
    greys: Sequence[np.ndarray],
    reference: int,
    *,
    max_shift: int = 64,
    min_shift: float = 0.5,
    tolerance: float | None = None,
    max_pixels: int = 2_000_000,
    max_clipped: float = 0.5,
) -> Alignment:
    """Shifts of every grey frame to ``greys[reference]``.

    Parameters
    ----------
    greys : sequence of ndarray
        Grey images (any scale; codes or linear), all one shape.
    reference : int
        Index of the reference frame.
    max_shift : int
        Largest shift searched, pixels.
    min_shift : float
        A shift below this magnitude is "not detected" (reported as 0).
    tolerance : float, optional
        Exclusion band around the median; default 1.5% of the grey range.
    max_pixels : int
        The search runs on a 2^k downsampled copy at most this big; shifts are scaled
        back (sub-pixel refinement keeps the precision).
    max_clipped : float
        Frames with more than this fraction of pixels at their darkest or brightest
        value (within the tolerance) are left unshifted: their bitmaps are unreliable.
    """
    ref = np.asarray(greys[reference], np.float32)
    scale = 1
    while ref.size / (scale * scale) > max_pixels:
        scale *= 2

    def prep(g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, np.float32)
        s = scale
        while s > 1:
            g = _downsample(g)
            s //= 2
        return g

    r = prep(ref)
    tol = tolerance if tolerance is not None else 0.015 * float(np.ptp(r) or 1.0)
    # Each bitmap also excludes what its own noise can flip (3 sigma): a dark, noisy
    # frame must not produce a confident but random shift.
    tol_r = max(tol, 3.0 * noise_sigma(r))
    search = max(1, max_shift // scale)
    bits_r = _level_bitmaps(r, tol_r, _levels(r.shape, search))  # once, for every frame
    if scale > 1:  # the reference's full-resolution crop, once for every frame
        fr = _central_crop(ref, max_pixels)
        t_r = max(tol, 3.0 * noise_sigma(fr))
        bits_fr = [mtb(fr, t_r)]
    shifts: list[tuple[float, float]] = []
    for j, g in enumerate(greys):
        if j == reference:
            shifts.append((0.0, 0.0))
            continue
        gi = prep(g)
        lo_v, hi_v = float(gi.min()), float(gi.max())
        clipped = np.mean((gi <= lo_v + tol) | (gi >= hi_v - tol))
        if clipped > max_clipped:  # a mostly clipped frame has no reliable bitmap
            shifts.append((0.0, 0.0))
            continue
        tol_i = max(tol, 3.0 * noise_sigma(gi))
        dy, dx = shift_between(
            r, gi, max_shift=search, tolerance=(tol_r, tol_i), significance=scale == 1,
            ref_bitmaps=bits_r,
        )  # fmt: skip
        if scale > 1:
            # A sub-pixel offset on the downsampled copy is `scale` pixels of guess:
            # refine at full resolution on a central crop of at most max_pixels.
            fi = _central_crop(g, max_pixels)
            t_i = max(tol, 3.0 * noise_sigma(fi))
            start = (round(dy * scale), round(dx * scale))
            dy, dx = shift_between(fr, fi, tolerance=(t_r, t_i), start=start, radius=scale,
                                   ref_bitmaps=bits_fr)  # fmt: skip
        else:
            dy, dx = dy * scale, dx * scale
        if np.hypot(dy, dx) < min_shift:
            dy = dx = 0.0
        shifts.append((float(dy), float(dx)))
    detected = any(s != (0.0, 0.0) for s in shifts)
    return Alignment(shifts=shifts, detected=detected, reference=reference)


__all__ = ["Alignment", "estimate_shifts", "mtb", "noise_sigma", "shift_between"]
