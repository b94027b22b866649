"""Probe accuracy against the ray-traced simulator: unwrap, two-view fill, refinement.

Views: ProbeStudio (perspective camera 200 mm at 1 m, Fresnel chrome ball, visible
camera, lens and tripod), 320 x 240 with 2 x 2 rays per pixel. Truth: the sky's own
radiance, area-averaged per lat-long pixel. Errors are |log2(estimate / truth)| of
luminance (stops).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.probe import FillOptions, ProbeConfigError, ProbeView, SphereFit, unwrap_probe
from tests.probe.simprobe import render_view, stops_error, truth_latlong, zones

SIZE = (256, 128)


def cone_only(az):
    """Directions within the camera cone, without the ray-traced rig mask."""
    from pipeline.panorama import conventions as cv

    d = cv.latlong_directions(*SIZE).astype(np.float64)
    axis = cv.rotation_y(az) @ np.array([0.0, 0.0, 1.0])
    return np.degrees(np.arccos(np.clip(d @ axis, -1, 1))) < FillOptions().camera_cone_deg[0]


def _views(*azimuths, nominal=None, scale=None):
    out = []
    for k, az in enumerate(azimuths):
        v = render_view(az)
        img = v.image if scale is None or k == 0 else v.image * np.float32(scale)
        out.append(ProbeView(img, az if nominal is None else nominal[k], focal_px=v.focal_px))
    return out


@pytest.fixture(scope="module")
def truth():
    return truth_latlong(SIZE)


@pytest.fixture(scope="module")
def two_view():
    return unwrap_probe(_views(0.0, 90.0), size=SIZE)


def _zone_errors(result, truth):
    e = stops_error(result.radiance, truth)
    a, b = render_view(0.0), render_view(90.0)
    (ca, ra), (cb, rb) = zones(SIZE, a), zones(SIZE, b)
    cam = ca | cb
    return e, cam, ra | rb


def test_single_view_bad_zones_are_bad(truth):
    """One view alone: its camera reflection and rim are several times worse."""
    for az in (0.0, 90.0):
        res = unwrap_probe(_views(az), size=SIZE)
        e = stops_error(res.radiance, truth)
        cam, rim = zones(SIZE, render_view(az))
        rest = e[~(cam | rim)].mean()
        assert e[cam].mean() > 3 * rest
        assert e[rim].mean() > 2 * rest
        # and the stage says so: no confidence over the camera itself (the tripod further
        # out cannot be told from the scene with one view)
        cone, _ = zones(SIZE, render_view(az), cam_deg=FillOptions().camera_cone_deg[0])
        assert res.confidence[cone & (cone_only(az))].max() == 0.0
        assert np.isfinite(res.radiance).all()


def test_two_view_fill_accuracy(two_view, truth):
    e, cam, rim = _zone_errors(two_view, truth)
    rest = e[~cam].mean()
    assert e.mean() < 0.05  # stops, whole sphere
    assert np.median(e) < 0.02
    assert e[cam].mean() <= 2 * rest  # the camera-reflection zone, filled
    assert e[rim].mean() <= 2 * rest
    assert two_view.confidence.min() >= 0.0
    assert two_view.confidence.max() <= 1.0
    assert (two_view.confidence > 0.99).mean() > 0.9
    rep = two_view.report["views"]
    assert [v["model"] for v in rep] == ["perspective", "perspective"]
    assert abs(rep[1]["azimuth_correction_deg"]) < 0.5


def test_second_view_off_by_two_degrees(truth):
    res = unwrap_probe(_views(0.0, 92.0, nominal=[0.0, 90.0]), size=SIZE)
    rep = res.report["views"][1]
    # the ball's radius here is 89 px: 0.5 degree is about a third of a ball pixel
    assert rep["azimuth_deg"] == pytest.approx(92.0, abs=0.5)
    e, cam, _ = _zone_errors(res, truth)
    assert e.mean() < 0.05
    assert e[cam].mean() <= 2 * e[~cam].mean()
    # without refinement the 2 degree error shows
    raw = unwrap_probe(_views(0.0, 92.0, nominal=[0.0, 90.0]), size=SIZE, refine_rotation=False)
    assert stops_error(raw.radiance, truth).mean() > 1.3 * e.mean()


def test_exposure_and_tint_are_matched(truth):
    res = unwrap_probe(_views(0.0, 90.0, scale=(1.6, 1.45, 1.25)), size=SIZE)
    gain = np.array(res.report["views"][1]["gain"])
    np.testing.assert_allclose(gain, 1 / np.array([1.6, 1.45, 1.25]), rtol=0.015)
    assert stops_error(res.radiance, truth).mean() < 0.05


@pytest.mark.slow
def test_four_views(truth):
    res = unwrap_probe(_views(0.0, 90.0, 180.0, 270.0), size=SIZE)
    e = stops_error(res.radiance, truth)
    assert e.mean() < 0.05
    assert len(res.fill.weights) == 4


def test_forced_orthographic_is_worse(two_view, truth):
    ortho = unwrap_probe(_views(0.0, 90.0), size=SIZE, model="orthographic", refine_rotation=False)
    assert ortho.report["views"][0]["model"] == "orthographic"
    assert stops_error(ortho.radiance, truth).mean() > stops_error(two_view.radiance, truth).mean()


def test_manual_ball_nan_pixels_and_errors(truth):
    v = render_view(0.0)
    img = v.image.copy()
    img[5:9, 5:9] = np.nan  # background junk never reaches the output
    cx, cy = v.truth["sphere_centre_px"]
    fit = SphereFit(cx, cy, v.truth["sphere_radius_px"])
    res = unwrap_probe(
        [ProbeView(img, 0.0, fit=fit, focal_px=v.focal_px), _views(90.0)[0]], size=SIZE
    )
    assert res.report["views"][0]["sphere"]["source"] == "manual"
    assert np.isfinite(res.radiance).all()
    assert stops_error(res.radiance, truth).mean() < 0.05
    with pytest.raises(ProbeConfigError):
        unwrap_probe([], size=SIZE)
    with pytest.raises(ProbeConfigError, match="model"):
        unwrap_probe(_views(0.0), size=SIZE, model="fisheye")
    far = SphereFit(5000.0, 5000.0, 10.0)
    with pytest.raises(ProbeConfigError, match="outside"):
        unwrap_probe([ProbeView(img, 0.0, fit=far)], size=SIZE)


@pytest.mark.slow
def test_distance_gives_the_perspective_model(truth):
    """Without a focal length, ball radius and distance give the same geometry."""
    views = [ProbeView(p.image, p.azimuth_deg) for p in _views(0.0, 90.0)]
    res = unwrap_probe(views, size=SIZE, sphere_radius_mm=50.0, distance_mm=1000.0)
    assert res.report["views"][0]["model"] == "perspective"
    assert stops_error(res.radiance, truth).mean() < 0.05
    opts = FillOptions(search_deg=0.0)
    res2 = unwrap_probe(views, size=SIZE, options=opts)  # orthographic: nothing else known
    assert res2.report["views"][0]["model"] == "orthographic"
