"""Scenes render by their own physics and agree with closed forms where those apply."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulators.optics import PinholeCamera
from simulators.scenes import (
    Environment,
    EnvironmentMap,
    LightFieldScene,
    Moving,
    Plane,
    ProbeStudio,
    SceneError,
    SceneFileError,
    Shake,
    SkyEnvironment,
    Wedge,
    conductor_fresnel,
    latlong_directions,
)
from simulators.world import RigPose


class DirectionEnv(Environment):
    """Radiance encodes the direction itself: L(w) = w + 2 (all channels positive)."""

    def radiance(self, dirs):
        return (np.asarray(dirs) + 2.0).astype(np.float32)


def _mirror_ball_pixel(d, cx, cy, radius_px):
    """Closed form (docs/design.md): theta from +Z, r = sin(theta / 2), image y down."""
    theta = np.arccos(np.clip(d[..., 2], -1, 1))
    phi = np.arctan2(d[..., 1], d[..., 0])
    r = np.sin(theta / 2) * radius_px
    return cx + r * np.cos(phi), cy - r * np.sin(phi)


def test_distant_camera_matches_closed_form_mirror_ball():
    a, dist = 50.0, 1e6
    w = h = 96
    radius_px = 40.0
    f_px = radius_px * math.sqrt(dist * dist - a * a) / a
    cam = PinholeCamera(w, h, focal_length_mm=f_px * 36 / w, distance_mm=dist)
    studio = ProbeStudio(DirectionEnv(), a, fresnel=False, rig_visible=False)
    r = studio.render(cam)
    assert r.truth["sphere_radius_px"] == pytest.approx(radius_px, rel=1e-9)
    cx, cy = r.truth["sphere_centre_px"]
    assert (cx, cy) == (48.0, 48.0)
    mask = r.layers["sphere_mask"]
    # the silhouette is the circle of the truth radius
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    rr = np.hypot(xx - cx, yy - cy)
    assert np.all(mask[rr < radius_px - 0.01])
    assert not np.any(mask[rr > radius_px + 0.01])
    d = r.radiance[mask].astype(np.float64) - 2.0  # the reflected direction each pixel saw
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    px, py = _mirror_ball_pixel(d, cx, cy, radius_px)
    err = np.hypot(px - xx[mask], py - yy[mask])
    assert err.max() < 1.0  # within a pixel everywhere
    assert np.median(err) < 0.01
    # outside the ball the camera sees the environment straight ahead (-Z)
    assert r.radiance[0, 0, 2] == pytest.approx(2.0 - 1.0, abs=1e-3)


def test_close_camera_shows_blind_cone_behind_ball():
    a, dist = 50.0, 150.0  # d = 3a: blind cone asin(1/3) = 19.5 deg (arctan: 18.4)
    # an irrational-ish principal offset so some pixel centres land very near the rim
    cam = PinholeCamera(
        256, 256, focal_length_mm=36.0, distance_mm=dist, principal_offset_px=(0.318, 0.271)
    )
    studio = ProbeStudio(DirectionEnv(), a, fresnel=False, rig_visible=False)
    r = studio.render(cam)
    mask = r.layers["sphere_mask"]
    d = r.radiance[mask].astype(np.float64) - 2.0
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    from_minus_z = np.degrees(np.arccos(np.clip(-d[:, 2], -1, 1)))
    cone = r.truth["blind_cone_half_angle_deg"]
    assert cone == pytest.approx(math.degrees(math.asin(a / dist)))
    assert abs(cone - math.degrees(math.atan(a / dist))) < 1.2  # "about arctan(a/d)"
    assert from_minus_z.min() >= cone - 1e-3  # nothing inside the cone is ever seen
    assert from_minus_z.min() < cone + 1.0  # and the rim reaches its edge
    # a distant camera sees almost all the way round
    far = PinholeCamera(128, 128, focal_length_mm=36.0 * 100, distance_mm=100 * dist)
    rf = studio.render(far)
    df = rf.radiance[rf.layers["sphere_mask"]].astype(np.float64) - 2.0
    df /= np.linalg.norm(df, axis=-1, keepdims=True)
    assert np.degrees(np.arccos(-df[:, 2])).min() < 5.0


def test_fresnel_rises_toward_grazing_and_rig_shows_in_reflection():
    f = conductor_fresnel(np.array([1.0, 0.5, 0.1, 0.0]))
    # a metal dips slightly near its principal angle (the p wave), then rises to 1
    assert f[2, 1] > f[0, 1] and f[2, 1] > f[1, 1]
    assert 0.5 < f[0, 1] < 0.62 and f[-1, 1] == pytest.approx(1.0)
    env = SkyEnvironment(seed=2)
    studio = ProbeStudio(env, 50.0)
    cam = studio.default_camera(120, 80)
    r = studio.render(cam)
    refl = r.layers["reflectance"][..., 1]
    mask = r.layers["sphere_mask"]
    cx, cy = r.truth["sphere_centre_px"]
    yy, xx = np.mgrid[0:80, 0:120] + 0.5
    rr = np.hypot(xx - cx, yy - cy) / r.truth["sphere_radius_px"]
    centre = refl[mask & (rr < 0.3)].mean()
    rim = refl[mask & (rr > 0.98)].mean()
    assert rim > centre and refl[mask].max() > centre + 0.05
    # the camera's own lens and body sit at the centre of the reflection
    rig = r.layers["rig_mask"]
    assert rig[int(cy), int(cx)]
    assert rig.sum() >= 4 and not np.any(rig & ~mask)
    bare = ProbeStudio(env, 50.0, rig_visible=False).render(cam)
    assert not bare.layers["rig_mask"].any()
    assert r.radiance[int(cy), int(cx), 1] < 0.2 * bare.radiance[int(cy), int(cx), 1]
    # scratches darken some of the ball and are deterministic
    s1 = ProbeStudio(env, 50.0, scratches=1.0, seed=4).render(cam)
    s2 = ProbeStudio(env, 50.0, scratches=1.0, seed=4).render(cam)
    assert np.array_equal(s1.radiance, s2.radiance)
    assert (s1.layers["reflectance"] < r.layers["reflectance"] - 1e-6).any()


def test_probe_truth_follows_azimuth_and_depth():
    studio = ProbeStudio(SkyEnvironment(seed=0), 50.0, rig_visible=False)
    cam = studio.default_camera(64, 48)
    a0 = studio.render(cam, RigPose(azimuth_deg=0))
    a90 = studio.render(cam, RigPose(azimuth_deg=90))
    assert a0.truth["sphere_centre_px"] == pytest.approx(a90.truth["sphere_centre_px"])
    assert not np.allclose(a0.radiance, a90.radiance)
    m = a0.layers["sphere_mask"]
    assert a0.depth[m].min() == pytest.approx(1000.0 - 50.0, abs=1.0)
    assert np.all(a0.depth[~m] == 0)


def test_sky_dynamic_range_and_latlong_convention():
    env = SkyEnvironment(sun_elevation_deg=30, sun_azimuth_deg=90, dynamic_range=1e6, seed=1)
    img = env.latlong(1024)
    assert img.shape == (512, 1024, 3) and img.dtype == np.float32
    assert np.all(np.isfinite(img)) and img.min() > 0
    lum = img[..., 1]
    assert lum.max() / lum.min() >= 1e6 * 0.9
    # sun at azimuth 90 (toward +X) and elevation 30: u = 0.75, v = 60/180
    iy, ix = np.unravel_index(np.argmax(lum), lum.shape)
    assert (ix + 0.5) / 1024 == pytest.approx(0.75, abs=2 / 1024)
    assert (iy + 0.5) / 512 == pytest.approx(1 / 3, abs=2 / 512)
    d = latlong_directions(4, 2)
    assert d[0, 1] == pytest.approx(
        [-math.sin(math.pi / 4) * math.sin(math.pi / 4) * 0, 0, 0], abs=1
    )
    centre = latlong_directions(2, 1)[0]  # u = 0.25, 0.75 at the horizon
    np.testing.assert_allclose(centre, [[-1, 0, 0], [1, 0, 0]], atol=1e-12)
    with pytest.raises(SceneError):
        SkyEnvironment(dynamic_range=0)


def test_environment_map_round_trip_through_file(tmp_path):
    import OpenImageIO as oiio  # noqa: N813

    rng = np.random.default_rng(0)
    img = (rng.random((16, 32, 3)) * 1e4).astype(np.float32)
    path = tmp_path / "env.exr"
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(32, 16, 3, "float"))
    out.write_image(img)
    out.close()
    env = EnvironmentMap.from_file(path)
    np.testing.assert_allclose(env.latlong(32, 16), img, rtol=1e-4)
    with pytest.raises(SceneFileError):
        EnvironmentMap.from_file(tmp_path / "missing.hdr")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an image")
    with pytest.raises(SceneFileError):
        EnvironmentMap.from_file(bad)
    with pytest.raises(SceneFileError):
        EnvironmentMap(np.full((4, 8, 3), np.nan))


def test_lightfield_disparity_matches_depth():
    scene = LightFieldScene([(500.0, 1), (1500.0, 2)], lamps=0)
    cam = PinholeCamera(160, 100, focal_length_mm=36.0, distance_mm=1000.0)
    f_px = cam.focal_px
    base = scene.render(cam)
    assert set(np.unique(base.layers["plane_id"])) == {0, 1}
    np.testing.assert_array_equal(
        base.depth, np.where(base.layers["plane_id"] == 0, 500.0, 1500.0).astype(np.float32)
    )
    shift = 6  # pixels for the front plane
    dx = shift * 500.0 / f_px
    moved = scene.render(cam, RigPose(x_mm=dx))
    assert moved.truth["disparity_px_per_mm"][0] * dx == pytest.approx(shift)
    front = (base.layers["plane_id"][:, shift:] == 0) & (moved.layers["plane_id"][:, :-shift] == 0)
    np.testing.assert_allclose(
        moved.radiance[:, :-shift][front], base.radiance[:, shift:][front], rtol=1e-4
    )
    # gantry z moves the camera toward the planes
    closer = scene.render(cam, RigPose(z_mm=100.0))
    assert closer.depth[closer.layers["plane_id"] == 1].max() == pytest.approx(1400.0)
    with pytest.raises(SceneError):
        LightFieldScene([])
    custom = LightFieldScene([Plane(800.0, 5, centre_mm=(0, 0), half_size_mm=(1e4, 1e4))])
    assert custom.render(cam).layers["plane_id"].min() == 0


def test_wedge_spans_at_least_20_stops_with_known_patches():
    wedge = Wedge(stops=24)
    cam = wedge.default_camera(140, 100)
    r = wedge.render(cam)
    levels = np.array(r.truth["patch_radiance"])
    assert len(levels) == 25 and levels[0] / levels[-1] == 2.0**24
    pid = r.layers["patch_id"]
    for k, (x0, y0, x1, y1) in enumerate(r.truth["patch_box_px"]):
        inner = pid[math.ceil(y0) : math.floor(y1), math.ceil(x0) : math.floor(x1)]
        assert inner.size > 0 and np.all(inner == k)
        vals = r.radiance[pid == k]
        np.testing.assert_allclose(vals, levels[k], rtol=1e-6)
    assert np.log2(r.radiance.max() / r.radiance.min()) >= 20
    with pytest.raises(SceneError):
        Wedge(stops=0)


def test_moving_object_and_shake_follow_their_truth():
    sky = SkyEnvironment(sun_azimuth_deg=0, seed=5)
    mv = Moving(Wedge(8), velocity=(0.1, 0.0), radius=0.2)
    cam = mv.default_camera(120, 80)
    r0, r2 = mv.render(cam, frame_index=0), mv.render(cam, frame_index=2)
    m0, m2 = r0.layers["object_mask"], r2.layers["object_mask"]
    yy, xx = np.mgrid[0:80, 0:120] + 0.5
    for r, m in ((r0, m0), (r2, m2)):
        cx, cy = r.truth["moving"]["centre_px"]
        assert xx[m].mean() == pytest.approx(cx, abs=0.3)
        assert yy[m].mean() == pytest.approx(cy, abs=0.3)
    step = r2.truth["moving"]["centre_px"][0] - r0.truth["moving"]["centre_px"][0]
    assert step == pytest.approx(2 * 0.1 * 60, rel=1e-6)  # 0.1 half-widths per frame
    shake = Shake(ProbeStudio(sky, rig_visible=False), sigma_px=0.6, seed=9)
    cam = shake.default_camera(128, 96)
    ref = shake.render(cam, frame_index=0)
    assert ref.truth["shake"]["shift_px"] == [0.0, 0.0]
    yy, xx = np.mgrid[0:96, 0:128] + 0.5

    def centroid(r):
        m = r.layers["sphere_mask"]
        return xx[m].mean(), yy[m].mean()

    c0 = centroid(ref)
    for k in (1, 2, 3):
        rk = shake.render(cam, frame_index=k)
        dx, dy = rk.truth["shake"]["shift_px"]
        assert (dx, dy) != (0.0, 0.0)
        ck = centroid(rk)
        assert (ck[0] - c0[0], ck[1] - c0[1]) == pytest.approx((dx, dy), abs=0.05)
        truth_c = np.array(rk.truth["sphere_centre_px"]) - ref.truth["sphere_centre_px"]
        assert truth_c == pytest.approx([dx, dy], abs=1e-9)
    assert shake.shift_px(4) == Shake(sky, sigma_px=0.6, seed=9).shift_px(4)


def test_threaded_render_is_identical_to_serial(monkeypatch):
    import simulators.scenes.base as base

    monkeypatch.setattr(base, "BLOCK_RAYS", 512)  # many blocks even for a small frame
    studio = ProbeStudio(SkyEnvironment(seed=3), 50.0, scratches=0.5)
    cam = studio.default_camera(64, 48)
    monkeypatch.setenv("HDRIG_SIM_THREADS", "1")
    serial = studio.render(cam)
    monkeypatch.setenv("HDRIG_SIM_THREADS", "2")
    threaded = studio.render(cam)
    assert np.array_equal(serial.radiance, threaded.radiance)
    assert np.array_equal(serial.depth, threaded.depth)
    for name, layer in serial.layers.items():
        assert np.array_equal(layer, threaded.layers[name]), name
