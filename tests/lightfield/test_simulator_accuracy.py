"""Accuracy against the simulated world: textured planes at known depths (H4's scene).

The camera (85 mm, 128 x 96 px, 4 x 4 rays per pixel) moves on a 7 x 7 gantry grid of
1.1 mm steps, so the three planes (600, 1000, 2000 mm) have fractional disparities of
0.55, 0.33 and 0.17 px per step. The centre view is the pinhole (in-focus) truth.

Two choices keep the test about refocusing, not about the renderer's sampling:
the planes' checker is made larger than the view (``checker_mm=1e7``), because a
4 x 4 box-sampled step edge is not band-limited (with the default checker every
method measures about 35 dB, limited by that aliasing); and an 85 mm lens resolves
the planes' finest texture waves (4 mm; at 50 mm and 2000 mm they are 0.36 px, far
above Nyquist). The checker still has its two lines at plane x = 0 and y = 0 on the
background; pixels near them are left out with the occlusion edges.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi

from pipeline.lightfield import (
    CameraGeometry,
    LightField,
    depth_from_focus,
    focal_stack,
    refocus,
)
from tests.lightfield.synthetic import psnr

# 49 renders at 16 rays per pixel, then refocus and a 24-depth stack: ~20 s on one core
pytestmark = pytest.mark.slow

N, W, H, FOCAL, STEP = 7, 128, 96, 85.0, 1.1


@pytest.fixture(scope="module")
def world():
    from simulators.optics import PinholeCamera
    from simulators.scenes.lightfield import LightFieldScene, Plane
    from simulators.world import RigPose

    cam = PinholeCamera(W, H, focal_length_mm=FOCAL, distance_mm=1000.0, supersample=4)
    hw0, hh0 = cam.fov_half_width_mm(600.0)
    hw1, hh1 = cam.fov_half_width_mm(1000.0)
    flat = 1e7
    scene = LightFieldScene(
        [
            Plane(
                600.0,
                1,
                centre_mm=(0.4 * hw0, 0.3 * hh0),
                half_size_mm=(0.3 * hw0, 0.3 * hh0),
                checker_mm=flat,
            ),
            Plane(
                1000.0,
                2,
                centre_mm=(-0.4 * hw1, -0.3 * hh1),
                half_size_mm=(0.35 * hw1, 0.35 * hh1),
                checker_mm=flat,
            ),
            Plane(2000.0, 3, checker_mm=flat),
        ],
        lamps=0,
    )
    half = (N - 1) / 2
    views = np.empty((N, N, H, W, 3), np.float32)
    pos = np.zeros((N, N, 2))
    centre = None
    for r in range(N):
        for c in range(N):
            x, y = (c - half) * STEP, -(r - half) * STEP  # gantry y is up; row index goes down
            rendered = scene.render(cam, RigPose(x_mm=x, y_mm=y))
            views[r, c] = rendered.radiance
            pos[r, c] = (x, -y)
            if (r, c) == (int(half), int(half)):
                centre = rendered
    geometry = CameraGeometry.from_sensor(
        focal_length_mm=FOCAL, sensor_width_mm=cam.sensor_width_mm, width_px=W
    )
    lf = LightField(views, pos, units="mm", geometry=geometry)
    disp = centre.truth["disparity_px_per_mm"]
    # erode each plane by the largest relative shift of any other plane + the kernel
    erode = int(np.ceil((max(disp) - min(disp)) * np.abs(lf.offsets).max() * np.sqrt(2))) + 4
    return lf, centre, erode


def _plane_mask(centre, k, erode, extra=0):
    pid = centre.layers["plane_id"]
    mask = ndi.binary_erosion(pid == k, iterations=erode + extra, border_value=0)
    if k == len(centre.truth["planes"]) - 1:  # background: the checker's x = 0, y = 0 lines
        yy, xx = np.mgrid[:H, :W]
        mask &= (np.abs(xx + 0.5 - W / 2) > erode) & (np.abs(yy + 0.5 - H / 2) > erode)
    return mask


def test_truth_disparity_matches_our_geometry(world):
    lf, centre, _ = world
    for plane, disp in zip(
        centre.truth["planes"], centre.truth["disparity_px_per_mm"], strict=True
    ):
        assert float(lf.alpha_for_depth(plane["depth_mm"])) == pytest.approx(disp, rel=1e-9)


@pytest.mark.parametrize("method", ["shift-add", "fourier-slice"])
@pytest.mark.parametrize("plane", [0, 1, 2])
def test_refocus_at_plane_depth_matches_in_focus_truth(world, method, plane):
    lf, centre, erode = world
    depth = centre.truth["planes"][plane]["depth_mm"]
    result = refocus(lf, depth_mm=depth, method=method)
    assert result.method == method
    assert result.depth_mm == pytest.approx(depth)
    mask = _plane_mask(centre, plane, erode) & (result.confidence >= 0.999)
    assert mask.sum() > 300
    value = psnr(result.image, centre.radiance, mask)
    assert value >= 40.0, f"plane {plane} at {depth} mm: {value:.2f} dB"
    # focused on the next plane instead, this plane is clearly worse (the test can fail)
    wrong = centre.truth["planes"][(plane + 1) % 3]["depth_mm"]
    other = refocus(lf, depth_mm=wrong, method=method)
    assert psnr(other.image, centre.radiance, mask) < value - 3


def test_depth_map_against_true_depths(world):
    lf, centre, erode = world
    stack = focal_stack(lf, n=24, depth_range_mm=(2500.0, 500.0))
    assert stack.method in ("shift-add", "fourier-slice") and stack.method_reason
    result = depth_from_focus(stack, radius=4)
    assert result.depth_mm is not None
    assert np.isfinite(result.depth_mm).all() and np.isfinite(result.confidence).all()
    truth = centre.depth
    for k in range(3):
        mask = _plane_mask(centre, k, erode, extra=4)
        rel = np.abs(result.depth_mm[mask] - truth[mask]) / truth[mask]
        # the 2000 mm plane is the hard one: 5 % of its depth is 0.025 px of parallax
        # at the outermost views of this 6.6 mm aperture
        assert np.median(rel) < 0.03, f"plane {k}: median relative depth error {np.median(rel):.4f}"
        assert np.percentile(rel, 90) < 0.08
        assert np.median(result.confidence[mask]) > 0.05
    # the all-in-focus image is sharp on every plane at once
    for k in range(3):
        mask = _plane_mask(centre, k, erode, extra=4)
        assert psnr(result.all_in_focus, centre.radiance, mask) > 30
