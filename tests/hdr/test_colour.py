"""Camera RGB -> Rec. 709 from the DNG colour matrix, against the simulator's own model."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.io.images import REC709_CHROMATICITIES
from pipeline.merge.colour import (
    XYZ_FROM_REC709,
    ColourMatrixError,
    camera_chromaticities,
    rec709_from_camera,
)
from simulators.sensor import SensorModel


def test_rec709_matrix_undoes_the_simulated_camera():
    model = SensorModel()
    cam_from_scene = model.camera_from_scene  # scene linear Rec. 709 -> camera RGB
    wb = 1.0 / (cam_from_scene @ np.ones(3))  # as-shot neutral for a D65 scene
    m = rec709_from_camera(np.asarray(model.color_matrix))
    rng = np.random.default_rng(0)
    scene = rng.uniform(0.01, 2.0, (100, 3))
    cam = scene @ cam_from_scene.T * wb
    np.testing.assert_allclose(cam @ m.T, scene, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(m.sum(axis=1), 1.0, rtol=1e-12)


def test_an_srgb_camera_is_the_identity_and_keeps_rec709_primaries():
    xyz_to_rec709 = np.linalg.inv(XYZ_FROM_REC709)
    np.testing.assert_allclose(rec709_from_camera(xyz_to_rec709), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(
        camera_chromaticities(xyz_to_rec709), REC709_CHROMATICITIES, atol=2e-4
    )


def test_camera_primaries_of_a_real_matrix_are_wider_than_rec709():
    chroma = camera_chromaticities(np.asarray(SensorModel().color_matrix))
    assert chroma[-2:] == (0.3127, 0.3290)
    assert all(np.isfinite(chroma))

    # a real sensor's "primaries" lie outside the sRGB gamut triangle
    def area(c):
        (xr, yr, xg, yg, xb, yb) = c[:6]
        return abs((xg - xr) * (yb - yr) - (xb - xr) * (yg - yr)) / 2

    assert area(chroma) > area(REC709_CHROMATICITIES)


@pytest.mark.parametrize(
    "bad", [np.zeros((3, 3)), np.full((3, 3), np.nan), np.ones((2, 3)), np.ones((3, 3))]
)
def test_bad_matrices_are_clear_errors(bad):
    with pytest.raises(ColourMatrixError):
        rec709_from_camera(bad)


def test_merge_raw_outputs_rec709_by_default_and_writes_its_chromaticities(tmp_path):
    from pipeline.io import ImageMeta, read_image, read_raw, write_image
    from pipeline.merge import merge_raw
    from simulators.scenes import SkyEnvironment
    from simulators.shoot import shoot_bracket

    times = [1 / 1000, 1 / 250, 1 / 60, 1 / 15]
    b = shoot_bracket(SkyEnvironment(seed=0), times, width=96, height=64, seed=1)
    raws = [read_raw(f.dng) for f in b.frames]
    res = merge_raw(raws, times, align="off", deghost="off")
    cam = merge_raw(raws, times, align="off", deghost="off", colour="camera")
    assert res.info["colour_space"] == "rec709"
    assert res.info["chromaticities"] == REC709_CHROMATICITIES
    assert cam.info["colour_space"] == "camera"
    assert cam.info["chromaticities"] != REC709_CHROMATICITIES
    # against the simulator's scene radiance (linear Rec. 709), after one gain per
    # channel (white balance is a diagonal matrix; the colour matrix is not)
    ref = 2
    truth_cam = b.truth.per_frame[ref].radiance.astype(np.float64)
    scene = truth_cam @ np.linalg.inv(np.asarray(b.truth.camera_from_scene)).T
    ok = (scene > 0).all(2) & (res.flags == 0) & (cam.flags == 0)

    def stops(img, truth):
        d = np.log2(np.maximum(img[ok], 1e-12)) - np.log2(truth[ok])
        return float(np.abs(d - np.median(d, axis=0)).mean())

    floor = stops(cam.radiance, truth_cam)  # the merge's own error, in camera space
    converted, unconverted = stops(res.radiance, scene), stops(cam.radiance, scene)
    # (the matrix's negative lobes amplify noise a little: 1.2x on this small bracket)
    assert converted < 1.25 * floor and converted < 0.8 * unconverted, (
        floor, converted, unconverted)  # fmt: skip
    out = tmp_path / "m.exr"
    write_image(out, res.radiance, meta=ImageMeta(chromaticities=res.info["chromaticities"]))
    assert read_image(out)[1].chromaticities == pytest.approx(REC709_CHROMATICITIES, abs=1e-6)
    with pytest.raises(Exception, match="white_balance"):
        merge_raw(raws, times, white_balance=False, colour="rec709")
