"""N-view fill: merge unwrapped mirror-ball views into one seamless lat-long.

Each view fails in two places of its own: around its camera direction (the camera,
lens and tripod reflected in the ball) and toward the rim (directions behind the ball
are smeared into a thin ring, and a cone of ``alpha_max`` is not seen at all). Views
90 degrees apart see each other's bad zones well (the probes of Debevec's Light Probe
Image Gallery combine two ball views 90 degrees apart; ``docs/design.md``, "Mirror ball
and angular map"). The merge, with no hand-made masks:

1. **Sampling-quality weights** per view and direction, from ``theta`` (the angle from
   that view's camera direction): the ball's radial resolution ``cos(theta / 2)``
   squared, times smooth ramps that reach 0 inside the camera cone
   (``camera_cone_deg``) and near the rim (``rim_margin_deg`` from ``theta_max``).
2. **Exposure and tint** from the overlaps: per channel, the median log ratio of two
   views where both weigh well; for N views the pairwise medians are solved in the least
   squares sense with view 0 fixed (its exposure is the reference).
3. **Rotation refinement**: a rig azimuth error turns a view's lat-long sideways
   (rotation about +Y shifts ``u`` exactly), so each view ``k >= 1`` is shifted by the
   angle minimising a truncated-quadratic log-radiance misfit against the views before
   it (coarse then fine grid search, then a parabola through the best three). Tilt
   errors (a rig that is not level) are not estimated.
4. **Agreement**: per direction the *trusted* view is the one seeing it farthest from
   both its camera and its rim (largest ``sin(theta)`` with the rim ramp); other views
   whose radiance departs from it by more than ``agreement_stops`` lose their weight there,
   which removes the camera and tripod reflections wherever another view sees past them.
   The rejection masks are dilated and blurred (feathered) so no seam shows.
5. **Blend and confidence**: the weighted mean; confidence is the summed weight over
   0.25 (1 where a view samples at half the ball's best radial resolution or better),
   0 where only a rejected or blind view is left. Directions no view sees are filled by
   push-pull interpolation and keep confidence 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.panorama.resample import remap
from pipeline.probe.unwrap import UnwrappedView


@dataclass(frozen=True)
class FillOptions:
    """Tuning of the fill (degrees and stops); the defaults suit a rig at 0.5-3 m.

    Attributes
    ----------
    camera_cone_deg : (float, float)
        Weight 0 within the first angle of a view's camera direction, 1 beyond the second.
    rim_margin_deg : (float, float)
        Weight 0 within the first angle of the view's ``theta_max``, 1 beyond the second.
    agreement_stops : (float, float)
        A non-trusted view keeps full weight below the first difference (log2 stops)
        from the trusted view and none beyond the second.
    feather_deg : float
        Dilation and blur of the rejection masks, degrees.
    search_deg : float
        Azimuth refinement searches +- this many degrees (0 disables it).
    search_step_deg : float
        Grid step of the azimuth search.
    """

    camera_cone_deg: tuple[float, float] = (10.0, 22.0)
    rim_margin_deg: tuple[float, float] = (6.0, 40.0)
    agreement_stops: tuple[float, float] = (0.1, 0.3)
    feather_deg: float = 1.0
    search_deg: float = 3.0
    search_step_deg: float = 0.1


@dataclass
class FillResult:
    """Merged lat-long and how it was made."""

    radiance: np.ndarray
    confidence: np.ndarray
    weights: list[np.ndarray]
    gains: np.ndarray  # (views, channels)
    report: dict[str, object] = field(default_factory=dict)


def _smoothstep(x: np.ndarray, e0: float, e1: float) -> np.ndarray:
    t = np.clip((x - e0) / max(e1 - e0, 1e-9), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def quality_weight(theta: np.ndarray, theta_max: float, opts: FillOptions) -> np.ndarray:
    """Sampling-quality weight of each direction for one view (step 1), float32."""
    c0, c1 = (math.radians(a) for a in opts.camera_cone_deg)
    m0, m1 = (math.radians(a) for a in opts.rim_margin_deg)
    th = np.asarray(theta, np.float32)
    w = _smoothstep(th, c0, c1) * _smoothstep(theta_max - th, m0, m1) * np.cos(th * 0.5) ** 2
    return w.astype(np.float32)


def trust(theta: np.ndarray, theta_max: float, opts: FillOptions) -> np.ndarray:
    """How far a direction is from both the camera and the rim of one view (step 4)."""
    m0, m1 = (math.radians(a) for a in opts.rim_margin_deg)
    th = np.asarray(theta, np.float32)
    return (np.sin(th) * _smoothstep(theta_max - th, m0, m1) + 1e-3).astype(np.float32)


def _log_lum(rad: np.ndarray, floor: float) -> np.ndarray:
    return np.log2(np.maximum(rad.mean(axis=-1), floor)).astype(np.float32)


def _floor(views: list[UnwrappedView]) -> float:
    vals = np.concatenate([v.radiance[v.visible].mean(axis=-1) for v in views])
    pos = vals[vals > 0]
    return float(np.percentile(pos, 50)) * 1e-5 if pos.size else 1e-12


def match_gains(
    views: list[UnwrappedView], weights: list[np.ndarray], *, min_pixels: int = 50
) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """Per-view, per-channel gains that bring every view to view 0's exposure (step 2)."""
    n = len(views)
    chans = views[0].radiance.shape[2]
    floor = _floor(views)
    rows, rhs, pairs = [], [], []
    for p in range(n):
        for q in range(p + 1, n):
            both = (weights[p] > 0.05) & (weights[q] > 0.05)
            lp, lq = views[p].radiance, views[q].radiance
            ok = both & (lp.min(-1) > floor) & (lq.min(-1) > floor)
            count = int(ok.sum())
            if count < min_pixels:
                continue
            m = np.median(np.log(lp[ok]) - np.log(lq[ok]), axis=0)
            row = np.zeros(n)
            row[p], row[q] = 1.0, -1.0
            rows.append(row * math.sqrt(count))
            rhs.append(m * math.sqrt(count))
            pairs.append((p, q, count))
    x = np.zeros((n, chans))
    if rows:
        A = np.array(rows)[:, 1:]
        b = np.array(rhs)
        if A.shape[1]:
            sol, *_ = np.linalg.lstsq(A, b, rcond=None)
            x[1:] = sol
    return np.exp(-x).astype(np.float32), pairs


def _shift(img: np.ndarray, shift_deg: float) -> np.ndarray:
    """``out(phi) = img(phi + shift)``: undo an azimuth error of ``shift_deg``."""
    h, w = img.shape[:2]
    pad = np.concatenate([img[:, -2:], img, img[:, :2]], axis=1)
    cols = np.arange(w, dtype=np.float32) + 2 + shift_deg * w / 360.0
    rows = np.arange(h, dtype=np.float32)
    cc, rr = np.meshgrid(cols, rows)
    return remap(pad, cc, rr)


def refine_shift(
    ref_log: np.ndarray,
    ref_w: np.ndarray,
    log_v: np.ndarray,
    w_v: np.ndarray,
    opts: FillOptions,
) -> tuple[float, float]:
    """Azimuth correction (degrees) of one view against a reference, and its misfit.

    Minimises ``sum w_ref w_v min((log L_ref - log L_v(phi + s) - m)^2, 1)`` over
    ``s`` (``m`` the weighted mean difference at that ``s``), step 3 of the module.
    """
    stack = np.stack([log_v, w_v], -1)

    def cost(s: float) -> float:
        sh = _shift(stack, s)
        wgt = ref_w * np.maximum(sh[..., 1], 0.0)
        tot = wgt.sum()
        if tot <= 0:
            return np.inf
        diff = ref_log - sh[..., 0]
        m = float((wgt * diff).sum() / tot)
        return float((wgt * np.minimum((diff - m) ** 2, 1.0)).sum() / tot)

    # coarse grid (5 fine steps apart), then the fine grid around its best point
    coarse_step = 5 * opts.search_step_deg
    coarse = np.arange(-opts.search_deg, opts.search_deg + 1e-9, coarse_step)
    cc = np.array([cost(float(s)) for s in coarse])
    if not np.isfinite(cc).any():
        return 0.0, float("nan")
    centre = float(coarse[int(np.nanargmin(cc))])
    steps = centre + np.arange(-5, 6) * opts.search_step_deg
    steps = steps[np.abs(steps) <= opts.search_deg + 1e-9]
    c = np.array([cost(float(s)) for s in steps])
    k = int(np.nanargmin(c))
    best = float(steps[k])
    if 0 < k < len(steps) - 1 and np.all(np.isfinite(c[k - 1 : k + 2])):
        c0, c1, c2 = c[k - 1 : k + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            best += float(np.clip(0.5 * (c0 - c2) / den, -1, 1)) * opts.search_step_deg
    return best, float(c[k])


def _wrap_pad(img: np.ndarray, p: int) -> np.ndarray:
    return np.concatenate([img[:, -p:], img, img[:, :p]], axis=1)


def _feather(reject: np.ndarray, px: float) -> np.ndarray:
    """Feather a rejection mask outward by about ``3 px`` pixels, wrapping in azimuth.

    The mask is dilated by ``3 px`` and then blurred with a Gaussian of ``px``, so it
    stays at 1 (to 0.1 %) over every rejected pixel and fades to 0 beyond them: no part
    of a rejected reflection leaks back in through the feather.
    """
    if px <= 0:
        return reject
    r = max(1, math.ceil(3.0 * px))
    p = 2 * r
    padded = _wrap_pad(reject.astype(np.float32), p)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    dil = cv2.dilate(padded, k, borderType=cv2.BORDER_REPLICATE)
    blur = cv2.GaussianBlur(dil, (0, 0), px, borderType=cv2.BORDER_REPLICATE)
    return np.clip(blur[:, p:-p], 0.0, 1.0)


def push_pull_fill(image: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Fill pixels where ``known`` is False by push-pull interpolation (Gortler et al. 1996)."""
    if known.all() or not known.any():
        return image
    img = image.astype(np.float32)
    m = known.astype(np.float32)
    levels = [(img * m[..., None], m)]
    while min(levels[-1][1].shape) > 2 and levels[-1][1].min() == 0:
        v, w = levels[-1]
        h2, w2 = max(1, w.shape[0] // 2), max(1, w.shape[1] // 2)
        vv = cv2.resize(v, (w2, h2), interpolation=cv2.INTER_AREA).reshape(h2, w2, -1)
        ww = cv2.resize(w, (w2, h2), interpolation=cv2.INTER_AREA)
        levels.append((vv, ww))
    v, w = levels[-1]
    cur = v / np.maximum(w, 1e-12)[..., None]
    for v, w in reversed(levels[:-1]):
        up = cv2.resize(cur, (w.shape[1], w.shape[0]), interpolation=cv2.INTER_LINEAR)
        up = up.reshape(w.shape[0], w.shape[1], -1)
        own = v / np.maximum(w, 1e-12)[..., None]
        a = np.clip(w, 0.0, 1.0)[..., None]
        cur = own * a + up * (1.0 - a)
    return np.where(known[..., None], image, cur).astype(np.float32)


def merge_views(
    views: list[UnwrappedView],
    opts: FillOptions | None = None,
    *,
    gains: np.ndarray | None = None,
) -> FillResult:
    """Merge unwrapped views (already at their refined azimuths) into one lat-long.

    Steps 1, 4 and 5 of the module docstring; ``gains`` (step 2) are estimated here
    when not given.
    """
    opts = opts or FillOptions()
    w = views[0].theta.shape[1]
    q = [quality_weight(v.theta, v.camera.theta_max, opts) * v.visible for v in views]
    if gains is None:
        gains, _ = match_gains(views, q)
    rad = [v.radiance * gains[k] for k, v in enumerate(views)]
    t = np.stack([trust(v.theta, v.camera.theta_max, opts) * v.visible for v in views])
    ref = np.argmax(t, axis=0)
    floor = _floor(views)
    logs = np.stack([_log_lum(r, floor) for r in rad])
    ref_log = np.take_along_axis(logs, ref[None], 0)[0]
    feather_px = opts.feather_deg * w / 360.0
    weights = []
    for k in range(len(views)):
        e = np.abs(logs[k] - ref_log)
        reject = _smoothstep(e, *opts.agreement_stops) * views[k].visible
        reject = np.where(ref == k, 0.0, reject)
        reject = np.maximum(_feather(reject, feather_px), 0.0)
        reject = np.where(ref == k, 0.0, reject)
        weights.append((q[k] * (1.0 - reject)).astype(np.float32))
    W = np.sum(weights, axis=0)
    acc = np.zeros_like(rad[0])
    for k in range(len(views)):
        acc += weights[k][..., None] * rad[k]
    good = W > 1e-4
    out = acc / np.maximum(W, 1e-4)[..., None]
    # fallback where no view has weight: the most trusted view that sees the direction
    seen = np.any(np.stack([v.visible for v in views]), axis=0)
    fb = np.take_along_axis(np.stack(rad), ref[None, ..., None], 0)[0]
    out = np.where(good[..., None], out, fb)
    out = push_pull_fill(out, good | seen)
    conf = np.clip(W / 0.25, 0.0, 1.0).astype(np.float32)
    out = np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
    report = {
        "coverage": float(good.mean()),
        "confident_fraction": float((conf >= 0.99).mean()),
        "unseen_fraction": float((~seen).mean()),
    }
    return FillResult(out.astype(np.float32), conf, weights, gains, report)


__all__ = [
    "FillOptions",
    "FillResult",
    "match_gains",
    "merge_views",
    "push_pull_fill",
    "quality_weight",
    "refine_shift",
    "trust",
]
