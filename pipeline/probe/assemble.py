"""From mirror-ball views to one HDR lat-long: find, unwrap, match, refine, fill.

:func:`unwrap_probe` is the whole probe stage on arrays. It knows nothing of session
directories: the caller (``rig probe unwrap``) reads the views and their azimuths from
files or, later, from a capture session's journal and hands them over as
:class:`ProbeView` objects.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.probe.errors import NoSphereFound, ProbeConfigError
from pipeline.probe.fill import (
    FillOptions,
    FillResult,
    _floor,
    _log_lum,
    match_gains,
    merge_views,
    quality_weight,
    refine_shift,
)
from pipeline.probe.models import METHODS, BallCamera, SphereFit, choose_model
from pipeline.probe.reflectance import Reflectance
from pipeline.probe.sphere import find_sphere
from pipeline.probe.unwrap import UnwrappedView, _BallImage, unwrap_view


@dataclass
class ProbeView:
    """One photographed view of the ball.

    Attributes
    ----------
    image : ndarray, (H, W, C) float32
        Linear HDR radiance of the whole frame.
    azimuth_deg : float
        Rig azimuth when it was shot.
    fit : SphereFit, optional
        The ball's outline given by hand (skips the automatic search).
    focal_px : float, optional
        Focal length in pixels (``focal_mm * width / sensor_width_mm``).
    """

    image: np.ndarray
    azimuth_deg: float
    fit: SphereFit | None = None
    focal_px: float | None = None


@dataclass
class ProbeResult:
    """The probe and how it was made (``report`` is JSON-ready)."""

    radiance: np.ndarray
    confidence: np.ndarray
    cameras: list[BallCamera]
    fill: FillResult
    report: dict[str, object] = field(default_factory=dict)


def focal_from_distance(radius_px: float, sphere_radius_mm: float, distance_mm: float) -> float:
    """Focal length in pixels from the ball's size: ``f = R_px / tan(asin(a / D))``."""
    if not 0 < sphere_radius_mm < distance_mm:
        raise ProbeConfigError(
            f"the ball radius ({sphere_radius_mm} mm) must be positive and smaller than "
            f"the camera distance ({distance_mm} mm)"
        )
    return radius_px / math.tan(math.asin(sphere_radius_mm / distance_mm))


def _preview_weights(views: list[UnwrappedView], opts: FillOptions) -> list[np.ndarray]:
    return [quality_weight(v.theta, v.camera.theta_max, opts) * v.visible for v in views]


def unwrap_probe(
    views: Sequence[ProbeView],
    *,
    size: tuple[int, int] = (2048, 1024),
    model: str = "auto",
    reflectance: Reflectance | None = None,
    options: FillOptions | None = None,
    refine_rotation: bool = True,
    match_exposure: bool = True,
    sphere_radius_mm: float | None = None,
    distance_mm: float | None = None,
    preview_width: int = 720,
) -> ProbeResult:
    """Build an HDR lat-long light probe from one or more mirror-ball views.

    Parameters
    ----------
    views : sequence of ProbeView
        The views with their rig azimuths (two at 90 degrees is the classic rig).
    size : (int, int)
        Output lat-long width and height.
    model : {"auto", "orthographic", "perspective"}
        Ball model; ``auto`` keeps the orthographic one when it is within half an
        output pixel of the perspective one over the used part of the ball.
    reflectance : Reflectance, optional
        Ball reflectance to divide out (default: chrome Fresnel curve).
    options : FillOptions, optional
        Weights, agreement and search tuning.
    refine_rotation : bool
        Correct each view's azimuth (after the first) from the overlap.
    match_exposure : bool
        Match exposure and tint of every view to the first from the overlap.
    sphere_radius_mm, distance_mm : float, optional
        Ball radius and camera distance; with both, a view without a focal length gets
        one from the ball's size in the frame (perspective model without EXIF).
    preview_width : int
        Lat-long width of the previews used for matching and refinement.

    Returns
    -------
    ProbeResult

    Raises
    ------
    NoSphereFound
        A view has no ball (the message names the view).
    ProbeConfigError
        Inconsistent options.
    """
    if not views:
        raise ProbeConfigError("no views given: a probe needs at least one mirror-ball view")
    if model != "auto" and model not in METHODS:
        raise ProbeConfigError(f"unknown ball model {model!r}; expected auto or one of {METHODS}")
    opts = options or FillOptions()
    refl = reflectance if reflectance is not None else Reflectance.fresnel()
    w_out, h_out = size
    tol_deg = 0.5 * 180.0 / h_out
    cameras: list[BallCamera] = []
    balls: list[_BallImage] = []
    view_reports: list[dict[str, object]] = []
    for k, v in enumerate(views):
        img = np.asarray(v.image)
        if img.ndim not in (2, 3):
            raise ProbeConfigError(f"view {k}: expected an (H, W, C) image, got {img.shape}")
        try:
            fit = v.fit or find_sphere(img)
        except NoSphereFound as exc:
            raise NoSphereFound(f"view {k} (azimuth {v.azimuth_deg:g}): {exc}") from exc
        focal = v.focal_px
        if focal is None and sphere_radius_mm and distance_mm:
            focal = focal_from_distance(fit.radius, sphere_radius_mm, distance_mm)
        h, w = img.shape[:2]
        cam = BallCamera(
            fit, w, h, focal_px=focal, model="perspective" if focal else "orthographic",
            azimuth_deg=float(v.azimuth_deg),
        )  # fmt: skip
        if model == "auto":
            cam, disc = choose_model(cam, tolerance_deg=tol_deg)
        else:
            cam, disc = cam.with_model(model), float("nan")
        cameras.append(cam)
        balls.append(_BallImage(img, cam))
        view_reports.append(
            {
                **cam.describe(),
                "nominal_azimuth_deg": float(v.azimuth_deg),
                "model_discrepancy_deg": disc,
                "model_tolerance_deg": tol_deg,
            }
        )

    # previews: exposure and rotation from the overlaps
    pw = max(64, int(preview_width))
    psize = (pw, pw // 2)

    def preview(k: int) -> UnwrappedView:
        return unwrap_view(None, cameras[k], psize, reflectance=refl, ball=balls[k])

    prev = [preview(k) for k in range(len(views))]
    gains = np.ones((len(views), prev[0].radiance.shape[2]), np.float32)
    if match_exposure and len(views) > 1:
        gains, _ = match_gains(prev, _preview_weights(prev, opts))
    shifts = [0.0] * len(views)
    misfits: list[float | None] = [None] * len(views)
    if refine_rotation and len(views) > 1 and opts.search_deg > 0:
        floor = _floor(prev)
        for k in range(1, len(views)):
            wts = _preview_weights(prev, opts)
            ref_w = np.sum(wts[:k], axis=0)
            acc = sum(wts[j][..., None] * prev[j].radiance * gains[j] for j in range(k))
            ref_rad = acc / np.maximum(ref_w, 1e-6)[..., None]
            ref_log = _log_lum(ref_rad, floor)
            log_v = _log_lum(prev[k].radiance * gains[k], floor)
            s, cost = refine_shift(ref_log, np.minimum(ref_w, 1.0), log_v, wts[k], opts)
            if abs(s) >= opts.search_deg - 1e-6:
                s = 0.0  # the optimum sits on the search edge: do not trust it
            shifts[k] = s
            misfits[k] = cost
            cameras[k] = cameras[k].with_azimuth(cameras[k].azimuth_deg + s)
            prev[k] = preview(k)
        # a fine pass where the balls resolve finer than the preview's pixels
        ball_deg = min(math.degrees(2.0 / c.fit.radius) for c in cameras)
        fine_w = min(2048, max(pw, 2 * round(180.0 / ball_deg)))
        if fine_w >= 1.5 * pw:
            fine_opts = replace(opts, search_deg=1.0, search_step_deg=0.02)
            fsize = (fine_w, fine_w // 2)
            fine = [
                unwrap_view(None, cameras[k], fsize, reflectance=refl, ball=balls[k])
                for k in range(len(views))
            ]
            floor = _floor(fine)
            for k in range(1, len(views)):
                wts = _preview_weights(fine, opts)
                ref_w = np.sum(wts[:k], axis=0)
                acc = sum(wts[j][..., None] * fine[j].radiance * gains[j] for j in range(k))
                ref_log = _log_lum(acc / np.maximum(ref_w, 1e-6)[..., None], floor)
                log_v = _log_lum(fine[k].radiance * gains[k], floor)
                s, cost = refine_shift(ref_log, np.minimum(ref_w, 1.0), log_v, wts[k], fine_opts)
                if abs(s) >= fine_opts.search_deg - 1e-6:
                    continue
                shifts[k] += s
                misfits[k] = cost
                cameras[k] = cameras[k].with_azimuth(cameras[k].azimuth_deg + s)
                fine[k] = unwrap_view(None, cameras[k], fsize, reflectance=refl, ball=balls[k])
            prev = [preview(k) for k in range(len(views))]
        if match_exposure:
            gains, _ = match_gains(prev, _preview_weights(prev, opts))

    full = [
        unwrap_view(None, cameras[k], size, reflectance=refl, ball=balls[k])
        for k in range(len(views))
    ]
    fill = merge_views(full, opts, gains=gains)
    for k, rep in enumerate(view_reports):
        rep["azimuth_deg"] = cameras[k].azimuth_deg
        rep["azimuth_correction_deg"] = shifts[k]
        rep["alignment_misfit"] = misfits[k]
        rep["gain"] = gains[k].tolist()
        rep["weight_coverage"] = float((fill.weights[k] > 0.01).mean())
    report = {
        "size": [w_out, h_out],
        "reflectance": refl.describe(),
        "views": view_reports,
        "fill": fill.report,
    }
    return ProbeResult(fill.radiance, fill.confidence, cameras, fill, report)


__all__ = ["ProbeResult", "ProbeView", "focal_from_distance", "unwrap_probe"]
