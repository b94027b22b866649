"""Find the mirror ball in a view: sub-pixel centre and radius from its outline.

Method (edge-based, robust to what the ball reflects):

1. Work on log2 luminance, so an outline against a dark room and one against a bright
   sky weigh alike; NaN/Inf are treated as black.
2. Coarse candidates: the circle Hough transform (Yuen et al. 1990, "Comparative study
   of Hough transform methods for circle finding", as :func:`cv2.HoughCircles`) on a
   reduced, contrast-stretched copy.
3. Refinement at full resolution for each candidate: the log-luminance profile along
   ``n_rays`` rays from the centre, across a band around the radius; on each ray the
   strongest radial edge, located to sub-pixel by a parabola through the gradient peak.
   The edges inside the ball (horizon, sun, windows) land off the circle and are
   rejected by the fit, not averaged in.
4. Circle fit: RANSAC (Fischler & Bolles 1981) over circles through three edge
   candidates of different rays picks one candidate per ray; then geometric
   Gauss-Newton on the point-to-circle distance with Tukey biweight reweighting (scale
   from the median absolute deviation); the band is narrowed and the steps repeated.
5. Sub-pixel outline (:mod:`pipeline.probe.outline`): the best circle is refined by
   fitting a model of the edge profile (backdrop, step, square-root cusp and ramp seen
   through the pixel's box and a fitted lens blur) to the pixels around it. Edge points
   of steps 3-4 sit inside a chrome ball's true outline, by 0.3-0.6 px, where its rim
   reflects the backdrop; the model puts the outline within a few hundredths of a
   pixel on ideal renders. When the model's sectors disagree the circle of step 4 stays.

Quality: RMS of the inlier distances (pixels), inlier fraction of rays, the median
edge strength (stops per pixel) and the outline's prominence over the texture around it.
:func:`find_sphere` raises :class:`NoSphereFound` when no candidate passes.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import replace

import cv2
import numpy as np

from pipeline.panorama.resample import remap
from pipeline.probe.errors import NoSphereFound
from pipeline.probe.models import SphereFit
from pipeline.probe.outline import fit_outline, robust_circle_fit

#: the outer half-maximum of an edge blurred by 0.8 px lies this far outside the edge
OUTER_OFFSET = 1.1
#: a fit needs this fraction of the rays on its circle
MIN_INLIER_FRACTION = 0.5
#: ... and this RMS distance relative to the radius at most
MAX_RMS_FRACTION = 0.02
#: ... and this median edge strength (log2 stops per pixel) at least
MIN_CONTRAST = 0.02
#: ... and an outline this many times stronger than the texture around it
MIN_PROMINENCE = 4.0


def log_luminance(image: np.ndarray) -> np.ndarray:
    """log2 of the channel mean, floored at 1e-6 of the 99th percentile (float32)."""
    img = np.asarray(image)
    lum = img.mean(axis=-1, dtype=np.float32) if img.ndim == 3 else img.astype(np.float32)
    lum = np.where(np.isfinite(lum) & (lum > 0), lum, np.float32(0.0))
    step = max(1, int(np.sqrt(lum.size / 250_000)))  # a subsample is enough for a percentile
    top = float(np.percentile(lum[::step, ::step], 99)) if lum.size else 0.0
    if not top > 0:
        top = float(lum.max()) if lum.size and lum.max() > 0 else 1.0
    return np.log2(np.maximum(lum, top * 1e-6)).astype(np.float32)


def _hough_candidates(logl: np.ndarray, min_r: float, max_r: float) -> list[tuple[float, ...]]:
    h, w = logl.shape
    scale = min(1.0, 640.0 / max(h, w))
    small = cv2.resize(logl, (max(8, round(w * scale)), max(8, round(h * scale))),
                       interpolation=cv2.INTER_AREA)  # fmt: skip
    lo, hi = np.percentile(small, [1, 99.5])
    u8 = np.clip((small - lo) / max(hi - lo, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    u8 = cv2.GaussianBlur(u8, (0, 0), 1.5)
    out: list[tuple[float, ...]] = []
    for acc in (40, 25, 15):
        circles = cv2.HoughCircles(
            u8,
            cv2.HOUGH_GRADIENT,
            dp=1.5,
            minDist=max(4.0, min_r * scale),
            param1=60,
            param2=acc,
            minRadius=max(3, int(min_r * scale)),
            maxRadius=max(4, int(max_r * scale)),
        )
        if circles is not None:
            for cx, cy, r in circles[0][:6]:
                # HoughCircles works in index coordinates of the small image
                out.append(((cx + 0.5) / scale, (cy + 0.5) / scale, r / scale))
        if len(out) >= 3:
            break
    return out


def _edge_points(
    logl: np.ndarray,
    circle: tuple[float, float, float],
    band: float,
    n_rays: int,
    *,
    k: int = 6,
    polarity: int = 0,
    outer: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``k`` strongest radial edges per ray: x, y, strength ``(n_rays, k)``, validity.

    Each edge is a local maximum of the radial gradient (``polarity`` +1: brighter
    outward, -1: darker outward, 0: either), located to sub-pixel by a parabola;
    missing candidates have strength 0. With ``outer`` (pixels) an edge is placed at the
    half-maximum of its *outer* flank minus ``outer`` instead: the outside of a ball is
    the smooth background, while inside, the Fresnel rise toward grazing incidence
    spreads the edge inward over the last percent of the radius and drags the peak in.
    """
    h, w = logl.shape
    cx, cy, r = circle
    step = max(0.25, band / 200.0)
    radii = np.arange(max(1.0, r - band), r + band + step, step)
    ang = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    xs = cx + radii[None, :] * np.cos(ang)[:, None]
    ys = cy + radii[None, :] * np.sin(ang)[:, None]
    inside = (xs >= 1) & (xs <= w - 1) & (ys >= 1) & (ys <= h - 1)
    valid = inside.all(axis=1)
    prof = remap(logl, xs - 0.5, ys - 0.5)
    g = np.gradient(prof, step, axis=1)
    g = np.abs(g) if polarity == 0 else np.maximum(polarity * g, 0.0)
    peak = np.zeros_like(g, bool)
    peak[:, 1:-1] = (g[:, 1:-1] >= g[:, :-2]) & (g[:, 1:-1] > g[:, 2:])
    score = np.where(peak, g, 0.0)
    idx = np.argsort(-score, axis=1)[:, :k]
    idx = np.clip(idx, 1, len(radii) - 2)
    rows = np.arange(n_rays)[:, None]
    g0, g1, g2 = g[rows, idx - 1], g[rows, idx], g[rows, idx + 1]
    den = g0 - 2 * g1 + g2
    off = np.where(np.abs(den) > 1e-12, 0.5 * (g0 - g2) / np.where(den == 0, 1, den), 0.0)
    rad = radii[idx] + np.clip(off, -1, 1) * step
    if outer is not None:
        nwin = int(np.ceil(4.0 / step)) + 1
        j = idx[..., None] + np.arange(1, nwin + 1)
        jc = np.clip(j, 0, len(radii) - 1)
        gw = g[rows[..., None], jc]
        below = (gw < 0.5 * g1[..., None]) & (j < len(radii))
        first = np.argmax(below, axis=-1)
        found = below.any(axis=-1) & (first > 0)
        ga = np.take_along_axis(gw, np.maximum(first - 1, 0)[..., None], -1)[..., 0]
        gb = np.take_along_axis(gw, first[..., None], -1)[..., 0]
        frac = np.clip((ga - 0.5 * g1) / np.maximum(ga - gb, 1e-12), 0.0, 1.0)
        r_half = radii[np.clip(idx + first, 0, len(radii) - 1)] + frac * step
        rad = np.where(found, r_half - outer, rad)
    strength = np.where(score[rows, idx] > 0.25 * score.max(axis=1, keepdims=True), g1, 0.0)
    px = cx + rad * np.cos(ang)[:, None]
    py = cy + rad * np.sin(ang)[:, None]
    return px, py, strength, valid


def _ransac_pick(
    px: np.ndarray, py: np.ndarray, strength: np.ndarray, tol: float, seed: int = 0
) -> tuple[np.ndarray, int, tuple[float, float, float] | None]:
    """Candidate per ray on the circle most rays agree on, that support, and the circle.

    RANSAC (Fischler & Bolles 1981) over circles through three candidates of three
    different rays; support = rays with some candidate within ``tol`` pixels.
    """
    rng = np.random.default_rng(seed)
    ok = strength > 0
    rays = np.nonzero(ok.any(axis=1))[0]
    if rays.size < 3:
        return np.argmax(strength, axis=1), 0, None
    m = 300
    # three distinct usable rays per hypothesis, and one usable candidate on each
    tri = np.argsort(rng.random((m, rays.size)), axis=1)[:, :3]
    tri = rays[tri]
    counts = ok.sum(axis=1).clip(1)
    pick = (rng.random((m, 3)) * counts[tri]).astype(np.int64)
    order = np.argsort(~ok, axis=1, kind="stable")  # usable candidates first
    ci = order[tri, pick]
    X, Y = px[tri, ci], py[tri, ci]
    # circle through three points (solve the 2x2 linear system of perpendicular bisectors)
    ax, ay, bx, by, qx, qy = X[:, 0], Y[:, 0], X[:, 1], Y[:, 1], X[:, 2], Y[:, 2]
    d = 2 * (ax * (by - qy) + bx * (qy - ay) + qx * (ay - by))
    d = np.where(np.abs(d) < 1e-9, np.nan, d)
    a2, b2, q2 = ax * ax + ay * ay, bx * bx + by * by, qx * qx + qy * qy
    ux = (a2 * (by - qy) + b2 * (qy - ay) + q2 * (ay - by)) / d
    uy = (a2 * (qx - bx) + b2 * (ax - qx) + q2 * (bx - ax)) / d
    ur = np.hypot(ax - ux, ay - uy)
    good = np.isfinite(ur)
    ux, uy, ur = ux[good], uy[good], ur[good]
    if ux.size == 0:
        return np.argmax(strength, axis=1), 0, None
    fx = np.where(ok, px, np.inf).astype(np.float32)
    fy = np.where(ok, py, np.inf).astype(np.float32)
    dx = fx[None] - ux[:, None, None].astype(np.float32)
    dy = fy[None] - uy[:, None, None].astype(np.float32)
    with np.errstate(invalid="ignore"):
        dist = np.abs(np.sqrt(dx * dx + dy * dy) - ur[:, None, None].astype(np.float32))
    support = (np.nan_to_num(dist.min(axis=2), nan=np.inf) < tol).sum(axis=1)
    best = int(np.argmax(support))
    circle = (float(ux[best]), float(uy[best]), float(ur[best]))
    return np.argmin(np.nan_to_num(dist[best], nan=np.inf), axis=1), int(support[best]), circle


def edge_prominence(
    logl: np.ndarray, circle: tuple[float, float, float], n_rays: int = 180
) -> float:
    """How much an outline stands out from the texture around it.

    The median over rays of the strongest radial gradient within 1 px of the circle,
    over the median gradient on the same ray between ``0.6 R`` and ``1.4 R``.
    """
    cx, cy, r = circle
    h, w = logl.shape
    step = 0.5
    radii = np.arange(0.6 * r, 1.4 * r, step)
    ang = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    xs = cx + radii[None, :] * np.cos(ang)[:, None]
    ys = cy + radii[None, :] * np.sin(ang)[:, None]
    ok = ((xs >= 0) & (xs <= w) & (ys >= 0) & (ys <= h)).all(axis=1)
    if ok.sum() < 8:
        return 0.0
    g = np.abs(np.gradient(remap(logl, xs[ok] - 0.5, ys[ok] - 0.5), step, axis=1))
    at = np.abs(radii - r) <= 1.0
    away = np.abs(radii - r) > 3.0
    rim = g[:, at].max(axis=1)
    rest = np.median(g[:, away], axis=1)
    return float(np.median(rim / np.maximum(rest, 1e-6)))


def refine_sphere(
    image: np.ndarray,
    cx: float,
    cy: float,
    radius: float,
    *,
    n_rays: int = 360,
    band: float | None = None,
    logl: np.ndarray | None = None,
    smooth: np.ndarray | None = None,
    outline: bool = True,
) -> SphereFit:
    """Refine a rough circle to the ball's outline (steps 3-5 of the module docstring).

    ``logl`` (:func:`log_luminance`) and ``smooth`` (it blurred by 0.8 px) may be passed
    in when several circles are refined on the same image; ``outline=False`` skips the
    edge-profile fit of step 5 (:func:`refine_outline` does it alone).
    """
    if smooth is None:
        logl = log_luminance(image) if logl is None else logl
        smooth = cv2.GaussianBlur(logl, (0, 0), 0.8)
    band = 0.15 * radius if band is None else band
    fit = (cx, cy, radius)
    res = wts = g = valid = None
    for it in range(4):
        tol = max(1.0, 0.005 * fit[2])
        # the outline changes polarity around the ball (darker inside where the ball
        # reflects the same scene at 55-90 %, brighter where it reflects something
        # brighter than the backdrop), so each polarity brings its own candidates: a
        # single |gradient| list would let texture crowd the weaker rim out
        outer = None if it == 0 else OUTER_OFFSET
        parts = [_edge_points(smooth, fit, band, n_rays, polarity=p, outer=outer) for p in (1, -1)]
        cpx, cpy, cg = (np.concatenate([c[i] for c in parts], axis=1) for i in range(3))
        valid = parts[0][3]
        start = fit
        if it == 0:
            sel, _, found = _ransac_pick(cpx, cpy, np.where(valid[:, None], cg, 0.0), tol)
            start = found or fit
        else:
            # the circle is known to a few pixels: on each ray take the outermost strong
            # edge in the band, since outside the ball lies the smooth backdrop while the
            # reflection inside is compressed texture, the Fresnel ramp and rig parts
            rad = np.hypot(cpx - fit[0], cpy - fit[1])
            strong_c = cg >= 0.3 * cg.max(axis=1, keepdims=True)
            sel = np.argmax(np.where(strong_c & (cg > 0), rad, -np.inf), axis=1)
        rows = np.arange(n_rays)
        px, py, g = cpx[rows, sel], cpy[rows, sel], cg[rows, sel]
        near = np.abs(np.hypot(px - start[0], py - start[1]) - start[2]) < max(tol, band / 3)
        strong = g > 0.4 * np.median(g[valid & near]) if np.any(valid & near) else g > 0
        valid = valid & (g > 0) & near & strong
        if valid.sum() < 12:
            raise NoSphereFound(
                f"the circle at ({fit[0]:.0f}, {fit[1]:.0f}) r={fit[2]:.0f} px leaves the "
                "image on most rays; frame the whole ball"
            )
        cx2, cy2, r2, res, wts = robust_circle_fit(px[valid], py[valid], start)
        if not (np.isfinite(r2) and r2 > 0):
            break
        fit = (cx2, cy2, r2)
        inl = wts > 0
        rms = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else band
        band = max(3.0, min(band / 3.0, 6.0 * rms + 2.0))
    assert res is not None and wts is not None and g is not None and valid is not None
    inl = np.abs(res) < max(1.0, 3.0 * 1.4826 * np.median(np.abs(res)))
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float("inf")
    contrast = float(np.median(g[valid][inl])) if inl.any() else 0.0
    found = SphereFit(
        cx=float(fit[0]),
        cy=float(fit[1]),
        radius=float(fit[2]),
        rms_px=rms,
        inlier_fraction=float(inl.sum() / n_rays),
        contrast=contrast,
        prominence=edge_prominence(smooth, fit),
        source="auto",
    )
    return refine_outline(image, found) if outline else found


def refine_outline(image: np.ndarray, fit: SphereFit) -> SphereFit:
    """Step 5 of the module docstring: the outline by the edge-profile model.

    Returns ``fit`` with the model's centre, radius and lens blur, or ``fit`` unchanged
    when the model's sectors disagree (see :func:`pipeline.probe.outline.fit_outline`).
    The quality figures of the edge fit (RMS, inliers, contrast, prominence) are kept:
    they are what :func:`fit_is_good` judges.
    """
    better = fit_outline(image, (fit.cx, fit.cy, fit.radius))
    if better is None:
        return fit
    return replace(fit, cx=better.cx, cy=better.cy, radius=better.radius, blur_px=better.blur_px)


def _concentric_radii(
    smooth: np.ndarray, fit: SphereFit, max_r: float, n_rays: int = 180
) -> list[float]:
    """Radii beyond ``fit`` where a circle about the same centre stands out.

    The median over rays of the radial log-luminance gradient, from ``fit.radius + 3``
    to ``max_r``: its local maxima of at least a quarter of its largest, outermost
    first. A ring reflected inside the ball (a floor edge, a window frame) can outshine
    a faint rim in the Hough search; the rim is then the outermost such circle.
    """
    h, w = smooth.shape
    radii = np.arange(fit.radius + 3.0, max_r, 0.5)
    if radii.size < 3:
        return []
    ang = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    xs = fit.cx + radii[None, :] * np.cos(ang)[:, None]
    ys = fit.cy + radii[None, :] * np.sin(ang)[:, None]
    inside = (xs >= 1) & (xs <= w - 1) & (ys >= 1) & (ys <= h - 1)
    g = np.abs(np.gradient(remap(smooth, xs - 0.5, ys - 0.5), 0.5, axis=1))
    g = np.where(inside, g, np.nan)
    enough = inside.sum(axis=0) >= n_rays // 2
    if enough.sum() < 3:
        return []
    med = np.where(enough, np.nanmedian(np.where(enough[None], g, 0.0), axis=0), 0.0)
    peak = np.zeros_like(med, bool)
    peak[1:-1] = (med[1:-1] >= med[:-2]) & (med[1:-1] > med[2:]) & (med[1:-1] >= 0.25 * med.max())
    return [float(r) for r in radii[peak][::-1]]


def _score(fit: SphereFit) -> float:
    return fit.inlier_fraction * min(1.0, fit.prominence / (2 * MIN_PROMINENCE))


def fit_is_good(fit: SphereFit) -> bool:
    """Whether a fit passes the quality thresholds of this module."""
    return (
        fit.inlier_fraction >= MIN_INLIER_FRACTION
        and fit.rms_px <= MAX_RMS_FRACTION * fit.radius + 0.5
        and fit.contrast >= MIN_CONTRAST
        and fit.prominence >= MIN_PROMINENCE
    )


def find_sphere(
    image: np.ndarray,
    *,
    min_radius_fraction: float = 0.04,
    max_radius_fraction: float = 0.5,
    hint: tuple[float, float, float] | None = None,
) -> SphereFit:
    """Find the mirror ball's centre and radius (continuous pixels) automatically.

    Parameters
    ----------
    image : ndarray, (H, W, C) or (H, W)
        A linear HDR (or LDR) view.
    min_radius_fraction, max_radius_fraction : float
        Radius search range as fractions of the image's smaller side.
    hint : (cx, cy, radius), optional
        A rough circle (e.g. from the previous view); skips the Hough search.

    Returns
    -------
    SphereFit
        With its quality (RMS px, inlier fraction, edge contrast).

    Raises
    ------
    NoSphereFound
        When no candidate circle passes the quality thresholds; the message gives the
        best candidate's figures and how to override by hand.
    """
    img = np.asarray(image)
    if img.ndim not in (2, 3) or min(img.shape[:2]) < 16:
        raise NoSphereFound(f"an image of shape {img.shape} cannot hold a mirror ball")
    logl = log_luminance(img)
    smooth = cv2.GaussianBlur(logl, (0, 0), 0.8)
    if float(logl.max() - logl.min()) < 1e-3:
        raise NoSphereFound("the view is flat (no edges at all): no mirror ball in it")
    side = min(logl.shape)
    cands = [hint] if hint else _hough_candidates(
        logl, min_radius_fraction * side, max_radius_fraction * side
    )  # fmt: skip
    best: SphereFit | None = None
    for cx, cy, r in cands[:8]:
        # the wide band finds the outline when the candidate is a few pixels off; when
        # that slid far from the candidate, a narrow band keeps it from landing on a
        # reflection inside the ball while the rim is faint (a blurred cusp in noise)
        fits = []
        with contextlib.suppress(NoSphereFound):
            fits.append(refine_sphere(img, cx, cy, r, smooth=smooth, outline=False))
        if not fits or abs(fits[0].radius - r) > max(3.0, 0.03 * r):
            with contextlib.suppress(NoSphereFound):
                fits.append(refine_sphere(img, cx, cy, r, band=max(3.0, 0.03 * r),
                                          smooth=smooth, outline=False))  # fmt: skip
        for fit in fits:
            if best is None or _score(fit) > _score(best):
                best = fit
    if best is not None and fit_is_good(best) and not hint:
        # a larger good circle about the same centre is the outline, not a reflection
        for r in _concentric_radii(smooth, best, max_radius_fraction * side * 1.1)[:2]:
            try:
                fit = refine_sphere(img, best.cx, best.cy, r, band=max(3.0, 0.03 * r),
                                    smooth=smooth, outline=False)  # fmt: skip
            except NoSphereFound:
                continue
            near = math.hypot(fit.cx - best.cx, fit.cy - best.cy) < max(2.0, 0.03 * fit.radius)
            if fit_is_good(fit) and near and fit.radius > best.radius + 2.0:
                best = fit
                break
    if best is None or not fit_is_good(best):
        detail = (
            "no circular outline at all"
            if best is None
            else f"best circle ({best.cx:.1f}, {best.cy:.1f}) r={best.radius:.1f} px has "
            f"{best.inlier_fraction:.0%} of rays on it, RMS {best.rms_px:.2f} px, "
            f"edge {best.contrast:.3f} stops/px, {best.prominence:.1f}x the texture around it"
        )
        raise NoSphereFound(
            f"no mirror ball found: {detail}; give the ball by hand (--center X,Y --radius R)"
        )
    return refine_outline(img, best)


__all__ = [
    "MAX_RMS_FRACTION",
    "MIN_CONTRAST",
    "MIN_INLIER_FRACTION",
    "MIN_PROMINENCE",
    "edge_prominence",
    "find_sphere",
    "fit_is_good",
    "log_luminance",
    "refine_outline",
    "refine_sphere",
]
