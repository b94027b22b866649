"""Exposure fusion (Mertens et al. 2007): weights, pyramid, and OpenCV as a peer."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.tonemap import TonemapInputError, exposure_fusion, virtual_bracket
from pipeline.tonemap.mertens2007 import collapse, frame_weight, laplacian_pyramid


def _scene(h: int = 96, w: int = 128) -> np.ndarray:
    rng = np.random.default_rng(3)
    import cv2

    tex = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.5)
    lum = np.where(np.arange(w) < w // 2, 0.02, 50.0)[None, :] * (0.5 + tex)
    return (lum[..., None] * np.array([1.0, 0.9, 0.7])).astype(np.float32)


def test_weight_golden_values():
    frame = np.float32([[[0.5, 0.5, 0.5], [0.7, 0.5, 0.3]]])
    w = frame_weight(frame, contrast_weight=0.0)
    # saturation: population std of the channels; exposure: prod exp(-(c-0.5)^2 / 0.08)
    np.testing.assert_allclose(w[0], [0.0, np.std([0.7, 0.5, 0.3]) * np.exp(-1.0)], rtol=1e-5)
    w = frame_weight(frame, contrast_weight=0.0, saturation_weight=0.0)
    np.testing.assert_allclose(w[0], [1.0, np.exp(-1.0)], rtol=1e-5)


def test_laplacian_pyramid_is_exactly_invertible():
    rng = np.random.default_rng(0)
    img = rng.random((37, 53, 3)).astype(np.float32)
    np.testing.assert_allclose(collapse(laplacian_pyramid(img, 6)), img, atol=1e-5)


@pytest.mark.parametrize("shape", [(1, 1, 3), (2, 3, 3), (5, 1, 3), (17, 9, 3)])
def test_single_frame_comes_back_unchanged(shape):
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, shape, dtype=np.uint8)
    np.testing.assert_allclose(exposure_fusion([frame]), frame / 255.0, atol=1e-5)
    np.testing.assert_allclose(exposure_fusion([frame, frame]), frame / 255.0, atol=1e-5)


def test_uint8_and_float_frames_agree():
    frames = virtual_bracket(_scene())
    a = exposure_fusion(frames)
    b = exposure_fusion([f.astype(np.float32) / 255 for f in frames])
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_each_half_comes_from_its_well_exposed_frame():
    frames = virtual_bracket(_scene(), step_ev=2.0)
    assert len(frames) >= 4
    fused = exposure_fusion(frames)
    mean = fused.mean(axis=2)
    # the dark half (at 1/2500 of the bright) is lifted to a visible level, the bright
    # half is not clipped, and both keep texture
    assert 0.15 < mean[:, 10:50].mean() < 0.85
    assert 0.15 < mean[:, 78:118].mean() < 0.95
    assert mean[:, 10:50].std() > 0.01 and mean[:, 78:118].std() > 0.01


def test_agrees_with_opencv_merge_mertens():
    import cv2

    frames = virtual_bracket(_scene())
    ours = exposure_fusion(frames)
    theirs = cv2.createMergeMertens().process([f[..., ::-1].copy() for f in frames])
    theirs = np.clip(theirs[..., ::-1], 0, 1)
    # OpenCV's internals differ in detail (measured: 0.06 mean difference, ours a little
    # brighter in the shadows): the same picture, not bit-equal
    assert np.abs(ours - theirs).mean() < 0.08
    assert np.corrcoef(ours.ravel(), theirs.ravel())[0, 1] > 0.97


def test_bad_brackets_are_input_errors():
    with pytest.raises(TonemapInputError, match="at least one frame"):
        exposure_fusion([])
    with pytest.raises(TonemapInputError, match="aligned frames"):
        exposure_fusion([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)])


def test_virtual_bracket_spans_the_scene():
    img = _scene()
    frames = virtual_bracket(img, step_ev=2.0, max_frames=8)
    assert all(f.dtype == np.uint8 and f.shape == img.shape for f in frames)
    lum = img.mean(axis=2)
    # darkest frame: the brightest pixels one stop below white (headroom_ev=1)
    assert np.percentile(frames[0].max(axis=2), 99.9) == pytest.approx(186, abs=2)
    assert frames[0].max() < 255
    # brightest frame: the darkest percentile is at least mid-grey
    dark = lum <= np.percentile(lum, 1)
    assert frames[-1][dark].mean() > 100
    assert len(virtual_bracket(img, step_ev=2.0, max_frames=3)) == 3
    assert len(virtual_bracket(np.ones((4, 4, 3), np.float32))) == 1
