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
