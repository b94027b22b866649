"""Ball finding and ball camera models, against the ray-traced simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.probe import BallCamera, NoSphereFound, SphereFit, choose_model, find_sphere
from pipeline.probe.reflectance import CHROME_ETA, Reflectance, calibrate_scale
from tests.probe.simprobe import render_view, sky


@pytest.mark.parametrize("azimuth", [0.0, 90.0])
def test_find_sphere_on_ray_traced_views(azimuth):
    v = render_view(azimuth)
    fit = find_sphere(v.image)
    cx, cy = v.truth["sphere_centre_px"]
    assert math.hypot(fit.cx - cx, fit.cy - cy) < 0.4
    assert abs(fit.radius - v.truth["sphere_radius_px"]) < 0.6
    assert fit.source == "auto"
    assert fit.inlier_fraction > 0.6
    assert fit.rms_px < 0.5


def _ortho_ball_scene(w, h, cx, cy, r, rng):
    """A perfect mirror ball (orthographic formula) on a textured background."""
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    cam = BallCamera(SphereFit(cx, cy, r), w, h, model="orthographic")
    d, on = cam.pixel_to_world(xs, ys)
    env = sky()
    ray = np.stack([xs - w / 2, h / 2 - ys, -np.full_like(xs, 2.0 * w)], -1)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    img = np.where(on[..., None], 0.6 * env.radiance(d), env.radiance(ray))
    return img * rng.lognormal(0.0, 0.02, img.shape).astype(np.float32)


def test_find_sphere_off_centre_with_noise():
    rng = np.random.default_rng(1)
    img = _ortho_ball_scene(400, 300, 161.3, 171.8, 97.4, rng)
    fit = find_sphere(img)
    assert math.hypot(fit.cx - 161.3, fit.cy - 171.8) < 0.5
    assert abs(fit.radius - 97.4) < 0.6
    # a hint skips the search and lands on the same circle
    again = find_sphere(img, hint=(165.0, 168.0, 92.0))
    assert math.hypot(again.cx - fit.cx, again.cy - fit.cy) < 0.2


def test_refuses_when_there_is_no_ball():
    from simulators.optics import PinholeCamera

    rng = np.random.default_rng(2)
    with pytest.raises(NoSphereFound, match="flat"):
        find_sphere(np.ones((120, 160, 3), np.float32))
    with pytest.raises(NoSphereFound):
        find_sphere(rng.random((120, 160, 3)).astype(np.float32))
    sky_only = sky().render(PinholeCamera(160, 120, focal_length_mm=35.0)).radiance
    with pytest.raises(NoSphereFound, match="by hand"):
        find_sphere(sky_only)
    with pytest.raises(NoSphereFound):
        find_sphere(np.zeros((8, 8, 3), np.float32))
    # a NoSphereFound is a DataError (a RigError and a ValueError)
    with pytest.raises(ValueError):
        find_sphere(np.full((64, 64), np.nan, np.float32))


def _angle_deg(a, b):
    """Angle between unit vectors, accurate for small angles (atan2 of cross and dot)."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(a * b, -1)))


def test_perspective_model_matches_the_ray_tracer():
    from simulators.optics import PinholeCamera
    from simulators.scenes import ProbeStudio
    from simulators.world import RigPose

    cam = PinholeCamera(240, 180, focal_length_mm=200.0, distance_mm=1000.0)
    r = ProbeStudio(sky()).render(cam, RigPose(azimuth_deg=30.0))
    truth_dir = r.layers["reflected_dir"].astype(np.float64)
    fit = SphereFit(*r.truth["sphere_centre_px"], r.truth["sphere_radius_px"])
    ball = BallCamera(fit, 240, 180, focal_px=cam.focal_px, azimuth_deg=30.0)
    ys, xs = np.mgrid[0:180, 0:240] + 0.5
    inner = np.hypot(xs - fit.cx, ys - fit.cy) < fit.radius - 1.0
    d, on = ball.pixel_to_world(xs[inner], ys[inner])
    assert on.all()
    ang = _angle_deg(d, truth_dir[inner])
    assert np.percentile(ang, 99) < 0.005
    assert ang.max() < 0.05  # float32 directions in the simulator's layer, near the rim
    # the orthographic model is degrees off at this distance (why perspective exists)
    d_o, _ = ball.with_model("orthographic").pixel_to_world(xs[inner], ys[inner])
    ang_o = _angle_deg(d_o, truth_dir[inner])
    assert ang_o.max() > 1.0
    # inverse mapping returns the pixels, and the blind cone is asin(a / D)
    x, y, _theta, _ = ball.world_to_pixel(d)
    assert np.abs(x - xs[inner]).max() < 1e-3
    assert np.abs(y - ys[inner]).max() < 1e-3
    assert 180 - math.degrees(ball.theta_max) == pytest.approx(
        r.truth["blind_cone_half_angle_deg"], abs=0.01
    )


def test_choose_model_says_which():
    w, h = 600, 400
    near = BallCamera(SphereFit(300, 200, 150), w, h, focal_px=3000.0)
    chosen, err = choose_model(near, tolerance_deg=0.1)
    assert chosen.model == "perspective"
    assert err > 1.0
    far = BallCamera(SphereFit(300, 200, 150), w, h, focal_px=300000.0)
    chosen, err = choose_model(far, tolerance_deg=0.1)
    assert chosen.model == "orthographic"
    assert err < 0.1
    unknown = BallCamera(SphereFit(300, 200, 150), w, h, model="orthographic")
    chosen, err = choose_model(unknown, tolerance_deg=0.1)
    assert chosen.model == "orthographic"
    assert math.isnan(err)
    with pytest.raises(ValueError, match="focal length"):
        BallCamera(SphereFit(300, 200, 150), w, h, model="perspective")


def test_orthographic_golden_directions():
    cam = BallCamera(SphereFit(100.0, 100.0, 50.0), 200, 200, model="orthographic")
    d, _ = cam.pixel_to_world(np.array([100.0, 150.0, 100.0]), np.array([100.0, 100.0, 50.0]))
    np.testing.assert_allclose(d[0], [0, 0, 1], atol=1e-12)  # centre: back to the camera
    np.testing.assert_allclose(d[1], [0, 0, -1], atol=1e-12)  # right rim: behind the ball
    np.testing.assert_allclose(d[2], [0, 0, -1], atol=1e-12)  # top rim
    half = np.sqrt(0.5)
    d, _ = cam.pixel_to_world(np.array([100.0 + 50 * half]), np.array([100.0]))
    np.testing.assert_allclose(d[0], [1, 0, 0], atol=1e-12)  # r = sin(45 deg): +X
    turned = cam.with_azimuth(90.0)
    d, _ = turned.pixel_to_world(np.array([100.0]), np.array([100.0]))
    np.testing.assert_allclose(d[0], [1, 0, 0], atol=1e-12)  # camera on +X sees +X


def test_fresnel_reflectance_and_calibration():
    refl = Reflectance.fresnel()
    r0 = refl(np.array(1.0))
    n, k = CHROME_ETA[1].real, CHROME_ETA[1].imag
    assert r0[1] == pytest.approx(((n - 1) ** 2 + k**2) / ((n + 1) ** 2 + k**2), rel=1e-5)
    assert np.allclose(refl(np.array(0.0)), 1.0, atol=1e-6)
    from simulators.scenes import conductor_fresnel

    c = np.linspace(0, 1, 101)
    np.testing.assert_allclose(refl(c), conductor_fresnel(c), atol=1e-5)
    # calibration from a known patch recovers an unknown overall scale
    rng = np.random.default_rng(0)
    known = rng.uniform(1, 100, (200, 3))
    cos_i = rng.uniform(0.2, 1.0, 200)
    measured = 0.83 * refl(cos_i) * known
    fitted = calibrate_scale(measured, known, cos_i, refl)
    assert fitted.scale == pytest.approx(0.83, rel=1e-4)
    assert Reflectance.scalar(0.6)(cos_i).shape == (200, 1)
    with pytest.raises(ValueError):
        Reflectance.scalar(0.0)
