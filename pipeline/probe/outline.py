r"""The ball's outline to a hundredth of a pixel: circle fits and an edge-profile model.

Why a model: the rim of a chrome ball reflects what lies just behind it. At grazing
incidence the reflected ray leaves along the camera ray and a metal's Fresnel
reflectance tends to 1, so where the ball shows its own backdrop the outline is not a
step but a cusp: the image is continuous across it and bends inward as the square root
of the depth (a pixel at depth ``t`` inside a ball of radius ``R`` px sees the world at
``cos i = sqrt(2 t / R)``, and both the reflectance and the reflected direction move
with ``cos i``). Gradient peaks and half-maxima of such an edge land inside the ball,
by 0.3 to 0.6 px on ideal balls of 200 to 1000 px.

Model (per angular sector of the outline, about 10 px of arc; ``t = R - |p - c|`` is a
pixel centre's depth in pixels, positive inside):

.. math::

    v(t) = b_0 + b_1 t + b_2 t^2 + \sum_{k \in \{0, 1/2, 1, 3/2\}} c_k\,(K * t_+^k)(t)

a smooth backdrop across the edge plus terms that start at the outline (a step, and a
smooth function of ``sqrt(t)`` to third order: the cusp), each seen through the pixel's
box (the unit square projected on the outline normal: a trapezoid of widths
``|cos phi|`` and ``|sin phi|``, integrated in closed form from the second antiderivative of
``t_+^k``) and a Gaussian lens blur ``sigma``. The linear coefficients are eliminated by
least squares and each sector's edge offset found by a 1-D search of the residual with a
parabola through the minimum (variable projection, Golub & Pereyra 1973, "The
differentiation of pseudo-inverses and nonlinear least squares problems whose variables
separate"); the circle then comes from the sector edges by a robust geometric fit
(:func:`robust_circle_fit`), and the blur ``sigma`` is the one with the least residual
over the smooth sectors (a ladder, then a golden-section search). Each sector fits
``WINDOW_OUT`` px outside and ``WINDOW_IN`` px inside the outline.

Limits: the model needs the backdrop smooth over a few pixels outside the ball and the
reflection smooth over the first pixels inside. A finely textured backdrop shows up
inside as a chirp finer than a pixel, which no smooth model follows; sectors where the
model fails are rejected by the circle fit, and :func:`fit_outline` keeps the edge fit
when too few sectors agree.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import fftconvolve

#: powers k of the terms ``t_+^k`` that start at the outline: a step, then the cusp
EDGE_POWERS = (0.0, 0.5, 1.0, 1.5)
#: Gaussian lens blurs tried (pixels, beyond the pixel's own box)
BLUR_LADDER = (0.0, 0.35, 0.6, 0.9, 1.3, 1.8)
#: pixels outside and inside the outline that each sector fits
WINDOW_OUT = 4.0
WINDOW_IN = 3.0
#: arc length of one sector, pixels
SECTOR_PX = 10.0
#: sectors fitted at most (spread evenly: more add nothing to the circle but time)
MAX_SECTORS = 256
#: ... and of those, the smooth ones the blur is judged on
MAX_BLUR_SECTORS = 96

_T_STEP = 0.01
_T_HALF = 10.0
_N_PSI = 17


def robust_circle_fit(
    x: np.ndarray, y: np.ndarray, start: tuple[float, float, float]
) -> tuple[float, float, float, np.ndarray, np.ndarray]:
    """Circle through points by geometric Gauss-Newton with Tukey biweights.

    Minimises ``sum w_i (|p_i - c| - r)^2`` with the biweight scale from the median
    absolute deviation (at least 0.15 px), 20 iterations at most.

    Returns
    -------
    cx, cy, r : float
        The circle, pixels.
    res, w : ndarray
        Each point's signed distance from it and its final weight.
    """
    cx, cy, r = start
    wts = np.ones_like(x)
    res = np.zeros_like(x)
    for _ in range(20):
        dx, dy = x - cx, y - cy
        dist = np.hypot(dx, dy)
        res = dist - r
        mad = np.median(np.abs(res - np.median(res)))
        sigma = max(1.4826 * mad, 0.15)
        u = res / (4.685 * sigma)
        wts = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        if wts.sum() < 3:
            break
        safe = np.maximum(dist, 1e-9)
        jac = np.stack([-dx / safe, -dy / safe, -np.ones_like(x)], -1)
        sw = np.sqrt(wts)
        step, *_ = np.linalg.lstsq(jac * sw[:, None], -res * sw, rcond=None)
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
        if np.max(np.abs(step)) < 1e-4:
            break
    res = np.hypot(x - cx, y - cy) - r
    return cx, cy, r, res, wts


def _second_antiderivative(x: np.ndarray, k: float) -> np.ndarray:
    xp = np.maximum(x, 0.0)
    return xp ** (k + 2.0) / ((k + 1.0) * (k + 2.0))


@functools.lru_cache(maxsize=4)
def _box_tables(n_ext: int) -> np.ndarray:
    """``(P, _N_PSI, G + 2 n_ext)``: the terms through the pixel's box alone."""
    n_half = round(_T_HALF / _T_STEP)
    t = np.arange(-n_half - n_ext, n_half + n_ext + 1) * _T_STEP
    psi = np.linspace(0.0, math.pi / 4, _N_PSI)
    a = np.cos(psi)[:, None]
    b = np.maximum(np.sin(psi), 1e-3)[:, None]
    ha, hb = a / 2.0, b / 2.0
    out = np.empty((len(EDGE_POWERS), _N_PSI, t.size))
    for i, k in enumerate(EDGE_POWERS):
        out[i] = (
            _second_antiderivative(t + ha + hb, k)
            - _second_antiderivative(t + ha - hb, k)
            - _second_antiderivative(t - ha + hb, k)
            + _second_antiderivative(t - ha - hb, k)
        ) / (a * b)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=32)
def _edge_tables(sigma: float) -> np.ndarray:
    """``(_N_PSI, G, P)``: the terms ``K * t_+^k`` on the grid ``t = -_T_HALF .. _T_HALF``.

    One table per normal angle ``psi`` in ``[0, pi/4]`` (the trapezoid is symmetric in
    the two axes and in sign); ``sigma`` the Gaussian blur in pixels.
    """
    n_half = round(_T_HALF / _T_STEP)
    # the box tables reach far enough for every blur of the ladder and beyond
    n_ext = math.ceil((6.0 * max(BLUR_LADDER[-1], sigma) + 0.1) / _T_STEP)
    box = _box_tables(n_ext)
    if sigma > 0:
        m = math.ceil(6.0 * sigma / _T_STEP)
        kern = np.exp(-0.5 * (np.arange(-m, m + 1) * _T_STEP / sigma) ** 2)
        kern /= kern.sum()
        full = fftconvolve(box.reshape(-1, box.shape[-1]), kern[None, :], mode="same", axes=1)
        out = full.reshape(box.shape)[..., n_ext : n_ext + 2 * n_half + 1]
    else:
        out = box[..., n_ext : n_ext + 2 * n_half + 1]
    out = np.ascontiguousarray(out.transpose(1, 2, 0))
    out.flags.writeable = False
    return out


def _annulus(
    shape: tuple[int, int], cx: float, cy: float, r_in: float, r_out: float
) -> tuple[np.ndarray, np.ndarray]:
    """Integer (row, col) of the pixels whose centres lie in ``r_in <= |p - c| < r_out``."""
    h, w = shape
    rows = np.arange(max(0, math.floor(cy - r_out)), min(h, math.ceil(cy + r_out) + 1))
    dy = rows + 0.5 - cy
    xo = np.sqrt(np.maximum(r_out * r_out - dy * dy, 0.0))
    xi = np.sqrt(np.maximum(r_in * r_in - dy * dy, 0.0))
    spans = []
    for lo, hi in ((cx - xo, cx - xi), (cx + xi, cx + xo)):
        c0 = np.clip(np.ceil(lo - 0.5), 0, w).astype(np.int64)
        c1 = np.clip(np.floor(hi - 0.5) + 1, 0, w).astype(np.int64)
        spans.append((c0, np.maximum(c1, c0)))
    # the two spans of a row may meet at the centre column: keep the right one's
    spans[0] = (spans[0][0], np.minimum(spans[0][1], spans[1][0]))
    rr, cc = [], []
    for c0, c1 in spans:
        n = c1 - c0
        rr.append(np.repeat(rows, n))
        cc.append(np.repeat(c0 - np.cumsum(n) + n, n) + np.arange(n.sum()))
    row, col = np.concatenate(rr), np.concatenate(cc)
    d = np.hypot(col + 0.5 - cx, row + 0.5 - cy)
    keep = (d >= r_in) & (d < r_out)
    return row[keep], col[keep]


@dataclass
class _Band:
    """The pixels a circle's sectors fit: depth, sector, table index, values."""

    t0: np.ndarray  # depth below the circle, px
    psi_idx: np.ndarray
    sector: np.ndarray  # sorted
    starts: np.ndarray  # first pixel of each non-empty sector
    angle: np.ndarray  # centre angle of each non-empty sector
    y: np.ndarray  # value over its sector's median
    yy: np.ndarray  # sum of y^2 per sector
    count: np.ndarray  # pixels per sector

    def subset(self, keep: np.ndarray) -> _Band:
        """The band of the sectors where ``keep`` (one flag per sector) is set."""
        idx = np.repeat(np.arange(self.count.size), self.count)
        px = keep[idx]
        count = self.count[keep]
        starts = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        return _Band(self.t0[px], self.psi_idx[px], self.sector[px], starts,
                     self.angle[keep], self.y[px], self.yy[keep], count)  # fmt: skip


def _band(lum: np.ndarray, circle: tuple[float, float, float]) -> _Band | None:
    """The pixels within the fitting window of a circle, sorted by sector."""
    cx, cy, r = circle
    rows, cols = _annulus(lum.shape, cx, cy, r - WINDOW_IN, r + WINDOW_OUT)
    if rows.size < 64:
        return None
    dx, dy = cols + 0.5 - cx, rows + 0.5 - cy
    d = np.hypot(dx, dy)
    t0 = r - d
    phi = np.arctan2(dy, dx)
    n_sec = int(np.clip(round(2 * math.pi * r / SECTOR_PX), 24, 2048))
    sector = np.floor((phi + math.pi) / (2 * math.pi) * n_sec).astype(np.int64) % n_sec
    order = np.argsort(sector, kind="stable")
    sector, t0, dx, dy = sector[order], t0[order], dx[order], dy[order]
    val = lum[rows[order], cols[order]].astype(np.float64)
    ax, ay = np.abs(dx), np.abs(dy)
    psi = np.arctan2(np.minimum(ax, ay), np.maximum(np.maximum(ax, ay), 1e-12))
    psi_idx = np.rint(psi / (math.pi / 4) * (_N_PSI - 1)).astype(np.int64)
    counts = np.bincount(sector, minlength=n_sec)
    nonempty = np.nonzero(counts)[0]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[nonempty]
    # a per-sector scale: the median by sorting values within each sector
    key = np.lexsort((val, sector))
    mid = starts + counts[nonempty] // 2
    med = np.empty(n_sec)
    med[nonempty] = val[key][mid]
    scale = np.where(med > 0, med, 1.0)
    y = val / scale[sector]
    angle = (nonempty + 0.5) / n_sec * 2 * math.pi - math.pi
    yy = np.add.reduceat(y * y, starts)
    return _Band(t0, psi_idx, sector, starts, angle, y, yy, counts[nonempty])


def _sector_residuals(
    band: _Band, offsets: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Residual sums of squares per sector, with the edge at each offset and without one.

    Returns ``(len(offsets), n_sectors)`` with the edge moved out by each offset and
    ``(n_sectors,)`` for the backdrop polynomial alone. For each offset and sector: least
    squares of the sector's values on the backdrop polynomial and the edge terms, by
    normal equations (float64, a tiny ridge). One offset at a time: the sums are
    memory-bound, and small arrays stay in cache.
    """
    tab = _edge_tables(sigma)
    n_half = (tab.shape[1] - 1) // 2
    t0, y, st = band.t0, band.y, band.starts  # the same pixels for every offset
    poly = np.stack([np.ones_like(t0), t0, t0 * t0], -1)
    n_b, n_p = poly.shape[1], tab.shape[2]
    n = n_b + n_p
    iu = np.triu_indices(n_p)
    n_tri = len(iu[0])
    fixed = np.add.reduceat(
        np.concatenate([(poly[:, :, None] * poly[:, None, :]).reshape(-1, n_b * n_b),
                        poly * y[:, None]], 1), st, axis=0,
    )  # fmt: skip
    ata = np.empty((st.size, n, n))
    ata[:, :n_b, :n_b] = fixed[:, : n_b * n_b].reshape(-1, n_b, n_b)
    aty = np.empty((st.size, n))
    aty[:, :n_b] = fixed[:, n_b * n_b :]
    eye = np.eye(n)
    pp, py = ata[:, :n_b, :n_b], aty[:, :n_b]
    ridge = 1e-10 * np.trace(pp, axis1=1, axis2=2)[:, None, None] + 1e-300
    coef = np.linalg.solve(pp + ridge * np.eye(n_b), py[..., None])[..., 0]
    backdrop = np.maximum(band.yy - np.sum(coef * py, -1), 0.0)
    out = np.empty((len(offsets), st.size))
    for i, e in enumerate(offsets):
        g = (t0 + e) / _T_STEP + n_half
        g0 = np.clip(np.floor(g).astype(np.int64), 0, 2 * n_half - 1)
        fr = np.clip(g - g0, 0.0, 1.0)[:, None]
        cols = tab[band.psi_idx, g0] * (1.0 - fr) + tab[band.psi_idx, g0 + 1] * fr
        feat = np.concatenate(
            [(poly[:, :, None] * cols[:, None, :]).reshape(-1, n_b * n_p),
             cols[:, iu[0]] * cols[:, iu[1]], cols * y[:, None]], 1,
        )  # fmt: skip
        sums = np.add.reduceat(feat, st, axis=0)
        cross = sums[:, : n_b * n_p].reshape(-1, n_b, n_p)
        ata[:, :n_b, n_b:] = cross
        ata[:, n_b:, :n_b] = cross.transpose(0, 2, 1)
        tri = sums[:, n_b * n_p : n_b * n_p + n_tri]
        ata[:, n_b + iu[0], n_b + iu[1]] = tri
        ata[:, n_b + iu[1], n_b + iu[0]] = tri
        aty[:, n_b:] = sums[:, n_b * n_p + n_tri :]
        ridge = 1e-10 * np.trace(ata, axis1=1, axis2=2)[:, None, None] + 1e-300
        coef = np.linalg.solve(ata + ridge * eye, aty[..., None])[..., 0]
        out[i] = np.maximum(band.yy - np.sum(coef * aty, -1), 0.0)
    return out, backdrop


def _sector_edges(
    band: _Band, circle: tuple[float, float, float], sigma: float, search: float, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Edge point per sector (x, y), its least residual, and whether it is an edge.

    The residual is searched over offsets ``-search .. search`` by ``step`` pixels; a
    parabola through the least and its neighbours gives the sub-step edge and residual.
    A sector has an edge when the least lies inside the range and the edge terms take
    away at least three quarters of what the backdrop alone leaves (on noise or flat
    texture they take away a few percent).
    """
    offsets = np.arange(-search, search + 0.5 * step, step)
    rss, backdrop = _sector_residuals(band, offsets, sigma)
    j = np.argmin(rss, axis=0)
    jj = np.clip(j, 1, len(offsets) - 2)
    cols = np.arange(rss.shape[1])
    r0, r1, r2 = rss[jj - 1, cols], rss[jj, cols], rss[jj + 1, cols]
    den = r0 - 2.0 * r1 + r2
    sub = np.where(den > 0, 0.5 * (r0 - r2) / np.where(den > 0, den, 1.0), 0.0)
    off = offsets[jj] + np.clip(sub, -1.0, 1.0) * step
    least = np.where(den > 0, r1 - 0.125 * (r0 - r2) ** 2 / np.where(den > 0, den, 1.0), r1)
    interior = (j > 0) & (j < len(offsets) - 1)
    least = np.where(interior, np.maximum(least, 0.0), rss[j, cols])
    interior &= least <= 0.25 * backdrop
    cx, cy, r = circle
    rad = r + off
    return cx + rad * np.cos(band.angle), cy + rad * np.sin(band.angle), least, interior


def _spread(flags: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` of the set ``flags``, spread evenly over their order."""
    on = np.nonzero(flags)[0]
    if on.size <= most:
        return flags
    out = np.zeros_like(flags)
    out[on[np.linspace(0, on.size - 1, most).round().astype(np.int64)]] = True
    return out


def _smooth_sectors(rss: np.ndarray, band: _Band, ok: np.ndarray) -> np.ndarray:
    """The sectors the model explains: mean squared residual within 8x the lower quartile.

    Texture finer than a pixel reflected at the rim (a lawn, foliage, gravel behind the
    ball) leaves residuals tens of times those of a smooth backdrop, and edges biased
    inward; when at least a quarter of the sectors are smooth only they are used.
    """
    msr = rss / np.maximum(band.count, 1)
    if not ok.any():
        return ok
    q25 = np.percentile(msr[ok], 25)
    smooth = ok & (msr <= 8.0 * q25)
    return smooth if smooth.sum() >= max(12, 0.25 * ok.size) else ok


def _blur_cost(band: _Band, circle: tuple[float, float, float], sigma: float) -> float:
    """Mean squared residual of the sectors' best edges at blur ``sigma``, summed."""
    _, _, rss, _ = _sector_edges(band, circle, sigma, 1.0, 0.1)
    return float(np.sum(rss / np.maximum(band.count, 1)))


def _estimate_blur(band: _Band, circle: tuple[float, float, float]) -> float:
    """The lens blur (pixels) whose edge model leaves the least residual.

    The least of :data:`BLUR_LADDER`, then a golden-section search between its
    neighbours to 0.01 px: the edge position moves by up to 2 px per pixel of blur
    where the outline is a cusp, so the blur must be found finely.
    """
    costs = [_blur_cost(band, circle, s) for s in BLUR_LADDER]
    i = int(np.argmin(costs))
    lo = BLUR_LADDER[max(i - 1, 0)]
    hi = BLUR_LADDER[min(i + 1, len(BLUR_LADDER) - 1)]
    if i == 0:
        hi = BLUR_LADDER[1]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo + (1 - g) * (hi - lo), lo + g * (hi - lo)
    fa, fb = _blur_cost(band, circle, a), _blur_cost(band, circle, b)
    while hi - lo > 0.02:
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = lo + (1 - g) * (hi - lo)
            fa = _blur_cost(band, circle, a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = _blur_cost(band, circle, b)
    best = min((costs[i], BLUR_LADDER[i]), (fa, a), (fb, b))[1]
    return round(float(best), 3)


@dataclass(frozen=True)
class OutlineFit:
    """Result of :func:`fit_outline`.

    Attributes
    ----------
    cx, cy, radius : float
        The circle, continuous pixels.
    blur_px : float
        Gaussian blur of the outline beyond the pixel's box, pixels.
    rms_px : float
        RMS distance of the inlier sector edges from the circle, pixels.
    inlier_fraction : float
        Fraction of the sectors whose edge agrees with the circle.
    """

    cx: float
    cy: float
    radius: float
    blur_px: float
    rms_px: float
    inlier_fraction: float


def fit_outline(
    image: np.ndarray, circle: tuple[float, float, float], *, min_inliers: float = 0.5
) -> OutlineFit | None:
    """Refine a circle (within about a pixel of the outline) by the edge-profile model.

    Parameters
    ----------
    image : ndarray, (H, W, C) or (H, W)
        Linear radiance (NaN, Inf and negative values count as 0).
    circle : (cx, cy, radius)
        Starting circle, continuous pixels.
    min_inliers : float
        Fraction of the sectors that must have an edge in the search range, and of those
        the circle is fitted to that must agree with it; below it, None.

    Returns
    -------
    OutlineFit or None
        None when the band around the circle leaves the image, the sectors disagree or
        the circle moves by more than 2 px (then the start was not near an outline).
    """
    img = np.asarray(image)
    start = tuple(float(v) for v in circle)
    cx, cy, r = start
    # only the box around the outline is read
    pad = WINDOW_OUT + 4.0
    x0, y0 = max(0, math.floor(cx - r - pad)), max(0, math.floor(cy - r - pad))
    x1 = min(img.shape[1], math.ceil(cx + r + pad) + 1)
    y1 = min(img.shape[0], math.ceil(cy + r + pad) + 1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    crop = img[y0:y1, x0:x1]
    lum = crop.mean(axis=-1, dtype=np.float64) if crop.ndim == 3 else crop.astype(np.float64)
    lum = np.where(np.isfinite(lum) & (lum > 0), lum, 0.0)
    if not np.any(lum > 0):
        return None
    fit = (cx - x0, cy - y0, r)
    res = wts = use = None
    n_sec = 0
    sigma = 0.0
    # a first pass without blur brings the circle within a few tenths of a pixel and
    # says which sectors are smooth; the blur is judged there, then two finer passes
    for k, (search, step) in enumerate(((2.0, 0.2), (1.0, 0.1), (0.3, 0.05))):
        band = _band(lum, fit)
        if band is None:
            return None
        band = band.subset(_spread(np.ones(band.count.size, bool), MAX_SECTORS))
        x, y, rss, ok = _sector_edges(band, fit, sigma, search, step)
        n_sec = ok.size
        if ok.sum() < max(12, (min_inliers if k == 2 else 0.1) * n_sec):
            return None
        use = _smooth_sectors(rss, band, ok)
        if k == 0:
            # the blur, judged on the smooth sectors of the first pass
            sigma = _estimate_blur(band.subset(_spread(use, MAX_BLUR_SECTORS)), fit)
        fx, fy, fr, res, wts = robust_circle_fit(x[use], y[use], fit)
        if not (np.isfinite(fr) and fr > 0):
            return None
        fit = (fx, fy, fr)
    fit = (fit[0] + x0, fit[1] + y0, fit[2])
    assert res is not None and wts is not None and use is not None
    inl = wts > 0
    moved = max(math.dist(fit[:2], start[:2]), abs(fit[2] - start[2]))
    if inl.sum() < max(12, min_inliers * use.sum()) or moved > 2.0:
        return None
    return OutlineFit(
        cx=float(fit[0]),
        cy=float(fit[1]),
        radius=float(fit[2]),
        blur_px=float(sigma),
        rms_px=float(np.sqrt(np.mean(res[inl] ** 2))),
        inlier_fraction=float(inl.sum() / n_sec),
    )


__all__ = ["BLUR_LADDER", "EDGE_POWERS", "OutlineFit", "fit_outline", "robust_circle_fit"]
