"""Golden tests of every panorama convention: known directions into every map and back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.panorama import conventions as cv

S2 = math.sqrt(0.5)

# direction -> (u, v) on the lat-long (docs/design.md: centre = -Z, +X at u = 0.75, top = +Y)
LATLONG_GOLDEN = [
    ((0, 0, -1), (0.5, 0.5)),
    ((1, 0, 0), (0.75, 0.5)),
    ((-1, 0, 0), (0.25, 0.5)),
    ((0, 0, 1), (0.0, 0.5)),
    ((0, 1, 0), (None, 0.0)),  # the poles have no azimuth
    ((0, -1, 0), (None, 1.0)),
    ((S2, S2, 0), (0.75, 0.25)),
    ((0, -S2, -S2), (0.5, 0.75)),
]

# direction -> (face, s, t), OpenGL table (OpenGL 4.6 core specification, table 8.19)
CUBE_GOLDEN = [
    ((1, 0, 0), (0, 0.5, 0.5)),
    ((-1, 0, 0), (1, 0.5, 0.5)),
    ((0, 1, 0), (2, 0.5, 0.5)),
    ((0, -1, 0), (3, 0.5, 0.5)),
    ((0, 0, 1), (4, 0.5, 0.5)),
    ((0, 0, -1), (5, 0.5, 0.5)),
    # +X: sc = -z, tc = -y
    ((1, 0.5, -0.25), (0, 0.625, 0.25)),
    # -X: sc = +z, tc = -y
    ((-1, 0.5, -0.25), (1, 0.375, 0.25)),
    # +Y: sc = +x, tc = +z
    ((0.5, 1, -0.25), (2, 0.75, 0.375)),
    # -Y: sc = +x, tc = -z
    ((0.5, -1, -0.25), (3, 0.75, 0.625)),
    # +Z: sc = +x, tc = -y
    ((0.5, 0.25, 1), (4, 0.75, 0.375)),
    # -Z: sc = -x, tc = -y
    ((0.5, 0.25, -1), (5, 0.25, 0.375)),
]

# direction -> (a, b) on the mirror ball (r = sin(theta/2)) and angular map (r = theta/pi)
BALL_GOLDEN = [
    ((0, 0, 1), (0.0, 0.0), (0.0, 0.0)),
    ((1, 0, 0), (S2, 0.0), (0.5, 0.0)),
    ((0, 1, 0), (0.0, S2), (0.0, 0.5)),
    ((-1, 0, 0), (-S2, 0.0), (-0.5, 0.0)),
    ((0, -1, 0), (0.0, -S2), (0.0, -0.5)),
    ((0, 0, -1), (1.0, 0.0), (1.0, 0.0)),
    ((S2, 0, S2), (math.sin(math.pi / 8), 0.0), (0.25, 0.0)),
]


def _unit(d):
    d = np.asarray(d, np.float64)
    return d / np.linalg.norm(d)


@pytest.mark.parametrize(("d", "uv"), LATLONG_GOLDEN)
def test_latlong_golden(d, uv):
    u, v = cv.dir_to_latlong_uv(_unit(d))
    assert 0.0 <= float(u) < 1.0
    if uv[0] is not None:
        assert float(u) == pytest.approx(uv[0], abs=1e-12)
    assert float(v) == pytest.approx(uv[1], abs=1e-12)
    back = cv.latlong_uv_to_dir(u, np.array(uv[1]))
    np.testing.assert_allclose(back, _unit(d), atol=1e-12)


@pytest.mark.parametrize(("d", "fst"), CUBE_GOLDEN)
def test_cube_golden(d, fst):
    face, s, t = cv.dir_to_cube(_unit(d)[None])
    assert int(face[0]) == fst[0]
    assert float(s[0]) == pytest.approx(fst[1], abs=1e-12)
    assert float(t[0]) == pytest.approx(fst[2], abs=1e-12)
    back = cv.cube_to_dir(np.array([fst[0]]), np.array([fst[1]]), np.array([fst[2]]))
    np.testing.assert_allclose(back[0], _unit(d), atol=1e-12)


@pytest.mark.parametrize(("d", "ball", "angular"), BALL_GOLDEN)
def test_ball_and_angular_golden(d, ball, angular):
    for kind, ab in (("ball", ball), ("angular", angular)):
        a, b = cv.dir_to_disc_ab(_unit(d), kind)
        assert (float(a), float(b)) == pytest.approx(ab, abs=1e-12)
        back, valid = cv.disc_ab_to_dir(np.array(ab[0]), np.array(ab[1]), kind)
        assert bool(valid)
        np.testing.assert_allclose(back, _unit(d), atol=1e-7)


def test_pixel_centres():
    # pixel (col, row) centre is at ((col + 0.5) / W, (row + 0.5) / H)
    d = cv.latlong_directions(8, 4, dtype=np.float64)
    col, row = cv.dir_to_latlong_px(d, 8, 4)
    np.testing.assert_allclose(col, np.arange(8)[None].repeat(4, 0), atol=1e-9)
    np.testing.assert_allclose(row, np.arange(4)[:, None].repeat(8, 1), atol=1e-9)
    # the image centre (between the four middle pixels) looks along -Z
    mid = cv.latlong_uv_to_dir(np.array(0.5), np.array(0.5))
    np.testing.assert_allclose(mid, [0, 0, -1], atol=1e-12)
    # cube texel centres and disc pixel centres round-trip to their indices
    n = 5
    faces = cv.cube_directions(n, dtype=np.float64)
    f, c, r = cv.dir_to_cube_px(faces, n)
    np.testing.assert_array_equal(f, np.arange(6)[:, None, None].repeat(n, 1).repeat(n, 2))
    np.testing.assert_allclose(c, np.arange(n)[None, None, :].repeat(6, 0).repeat(n, 1), atol=1e-9)
    np.testing.assert_allclose(r, np.arange(n)[None, :, None].repeat(6, 0).repeat(n, 2), atol=1e-9)
    for kind in ("ball", "angular"):
        d, valid = cv.disc_directions(16, kind, dtype=np.float64)
        col, row = cv.dir_to_disc_px(d[valid], 16, kind)
        rr, cc = np.nonzero(valid)
        np.testing.assert_allclose(col, cc, atol=1e-6)
        np.testing.assert_allclose(row, rr, atol=1e-6)


def test_round_trips_random_directions():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u, v = cv.dir_to_latlong_uv(d)
    np.testing.assert_allclose(cv.latlong_uv_to_dir(u, v), d, atol=1e-12)
    f, s, t = cv.dir_to_cube(d)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))
    np.testing.assert_allclose(cv.cube_to_dir(f, s, t), d, atol=1e-12)
    for kind in ("ball", "angular"):
        a, b = cv.dir_to_disc_ab(d, kind)
        back, valid = cv.disc_ab_to_dir(a, b, kind)
        assert valid.all()
        np.testing.assert_allclose(back, d, atol=1e-7)


def test_solid_angles_sum_to_four_pi():
    assert cv.latlong_solid_angles(64, 32).sum() * 64 == pytest.approx(4 * np.pi, rel=1e-12)
    assert cv.cube_solid_angles(17).sum() * 6 == pytest.approx(4 * np.pi, rel=1e-12)
    assert cv.disc_solid_angles(128, "ball").sum() == pytest.approx(4 * np.pi, rel=2e-3)
    assert cv.disc_solid_angles(128, "angular").sum() == pytest.approx(4 * np.pi, rel=2e-3)
    # the mirror ball is equal-area: each inner pixel 16 / S^2 sr
    om = cv.disc_solid_angles(64, "ball")
    assert om[32, 32] == pytest.approx(16 / 64**2, rel=1e-12)


def test_cube_layouts_round_trip_and_seams():
    n = 4
    faces = np.arange(6 * n * n * 1, dtype=np.float32).reshape(6, n, n, 1)
    for layout, shape in (("cross-h", (3 * n, 4 * n)), ("cross-v", (4 * n, 3 * n)),
                          ("strip", (n, 6 * n))):  # fmt: skip
        img = cv.faces_to_layout(faces, layout)
        assert img.shape[:2] == shape
        assert cv.guess_cube_layout(*img.shape[:2]) == layout
        np.testing.assert_array_equal(cv.layout_to_faces(img, layout), faces)
    # in both crosses, pixels that touch across a seam look in nearly the same direction
    n = 32
    dirs = cv.cube_directions(n, dtype=np.float64)
    for layout in ("cross-h", "cross-v"):
        img = cv.faces_to_layout(dirs, layout)
        filled = cv.faces_to_layout(np.ones((6, n, n, 1)), layout)[..., 0] > 0
        for axis in (0, 1):
            a = np.take(img, range(img.shape[axis] - 1), axis=axis)
            b = np.take(img, range(1, img.shape[axis]), axis=axis)
            ma = np.take(filled, range(filled.shape[axis] - 1), axis=axis)
            mb = np.take(filled, range(1, filled.shape[axis]), axis=axis)
            both = ma & mb
            ang = np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))[both]
            assert ang.max() < 2.0 * 90 / n  # neighbours, never across the cube


def test_rotation_and_simulator_agree():
    """Our conventions against the simulator's (an independent implementation)."""
    from simulators.optics import PinholeCamera
    from simulators.scenes import latlong_directions
    from simulators.world import RigPose

    np.testing.assert_allclose(
        cv.latlong_directions(32, 16, dtype=np.float64), latlong_directions(32, 16), atol=1e-12
    )
    cam = PinholeCamera(64, 48, distance_mm=1000.0)
    for az in (0.0, 37.0, 90.0, 200.0):
        pos = cam.position(RigPose(azimuth_deg=az))
        np.testing.assert_allclose(cv.rotation_y(az) @ [0, 0, 1000.0], pos, atol=1e-9)
        right, _up, forward = cam.basis(RigPose(azimuth_deg=az))
        np.testing.assert_allclose(cv.rotation_y(az) @ [1.0, 0, 0], right, atol=1e-12)
        np.testing.assert_allclose(cv.rotation_y(az) @ [0, 0, -1.0], forward, atol=1e-12)


def test_bad_names_are_clear_errors():
    with pytest.raises(cv.ConventionError, match="cube layout"):
        cv.cube_layout_shape("cross-x", 4)
    with pytest.raises(cv.ConventionError, match="disc map"):
        cv.dir_to_disc_ab(np.array([0, 0, 1.0]), "fisheye")
    with pytest.raises(cv.ConventionError, match="map kind"):
        cv.map_directions("cylinder", 8)
    with pytest.raises(cv.ConventionError, match="not a cube layout"):
        cv.guess_cube_layout(10, 17)
    with pytest.raises(ValueError):  # a ConfigError is also a ValueError
        cv.layout_to_faces(np.zeros((30, 41, 3)), "cross-h")
