"""Input policy, statistics, blurs and encodings shared by the operators."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from pipeline.tonemap.common import (
    RADIANCE_CEILING,
    TonemapInputError,
    gaussian_blur,
    invalid_pixels,
    log_average,
    recolor,
    robust_percentile,
    sanitize,
    srgb_decode,
    srgb_encode,
    to_srgb8,
)
from rig.errors import DataError


def test_sanitize_shapes():
    grey = np.arange(6, dtype=np.float32).reshape(2, 3)
    out = sanitize(grey)
    assert out.shape == (2, 3, 3) and out.dtype == np.float32
    np.testing.assert_array_equal(out[..., 0], grey)
    np.testing.assert_array_equal(out[..., 2], grey)
    assert sanitize(grey[..., None]).shape == (2, 3, 3)
    rgba = np.ones((2, 3, 4), dtype=np.float64)
    rgba[..., 3] = 7
    np.testing.assert_array_equal(sanitize(rgba), np.ones((2, 3, 3)))
    assert sanitize(np.full((1, 1), 3, dtype=np.uint16))[0, 0, 0] == 3


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((0, 3)),
        np.zeros((2, 2, 2)),
        np.zeros((2, 2, 5)),
        np.zeros(5),
        np.zeros((1, 1, 1, 3)),
        np.array([["a"]]),
        np.zeros((2, 2), dtype=complex),
    ],
)
def test_sanitize_rejects_non_images(bad):
    with pytest.raises(TonemapInputError) as info:
        sanitize(bad)
    assert isinstance(info.value, DataError) and isinstance(info.value, ValueError)


def test_sanitize_nan_inf_negative_policy():
    img = np.array([[np.nan, np.inf, -np.inf, -3.0, 2.0, 1e300]], dtype=np.float64)
    out = sanitize(img)[..., 0]
    np.testing.assert_array_equal(out[0, :5], np.float32([0, RADIANCE_CEILING, 0, 0, 2]))
    assert out[0, 5] == np.float32(RADIANCE_CEILING)
    assert np.isfinite(out).all()
    mask = invalid_pixels(img)
    np.testing.assert_array_equal(mask[0], [True, True, True, False, False, False])
    assert not invalid_pixels(np.zeros((2, 2), dtype=np.uint8)).any()


def test_percentile_ignores_a_hot_pixel():
    lum = np.ones((100, 100), dtype=np.float32)
    lum[3, 3] = 1e30
    assert robust_percentile(lum, 99.0) == pytest.approx(1.0)
    # the geometric mean moves by log(1e30)/1e4 only
    assert log_average(lum) == pytest.approx(1.0, rel=0.01)
    assert log_average(np.zeros((4, 4))) == 1.0


def test_percentile_subsample_is_deterministic_on_large_input():
    rng = np.random.default_rng(1)
    big = rng.random(3_000_000).astype(np.float32)
    assert robust_percentile(big, 50.0) == robust_percentile(big, 50.0)
    assert robust_percentile(big, 50.0) == pytest.approx(0.5, abs=0.01)


def test_srgb_golden_and_round_trip():
    x = np.array([0.0, 0.0031308, 0.18, 0.5, 1.0], dtype=np.float32)
    np.testing.assert_allclose(
        srgb_encode(x), [0.0, 0.04045, 0.46135613, 0.7353569, 1.0], atol=2e-6
    )
    ramp = np.linspace(0, 1, 1001, dtype=np.float32)
    np.testing.assert_allclose(srgb_decode(srgb_encode(ramp)), ramp, atol=2e-6)
    np.testing.assert_array_equal(
        to_srgb8(np.array([0.0, 0.5, 1.0, 2.0, np.nan, -1.0])), [0, 128, 255, 255, 0, 0]
    )
    assert to_srgb8(np.array([0.18]), encoded=False)[0] == 118


def test_gaussian_blur_matches_exact_filter_for_large_sigma():
    rng = np.random.default_rng(2)
    img = gaussian_filter(rng.random((200, 260)), 6).astype(np.float32)
    for sigma in (3.0, 12.0, 30.0):
        fast = gaussian_blur(img, sigma)
        exact = gaussian_filter(img.astype(np.float64), sigma, mode="reflect", truncate=4.0)
        err = np.abs(fast - exact)[40:-40, 40:-40].max() / np.ptp(exact)
        assert err < 0.02, (sigma, err)
    const = np.full((37, 53), 5.0, dtype=np.float32)
    np.testing.assert_allclose(gaussian_blur(const, 50.0), 5.0, rtol=1e-5)
    assert gaussian_blur(np.ones((1, 1), np.float32), 40.0).shape == (1, 1)


def test_recolor_keeps_ratios_and_greys_black():
    rgb = np.array([[[2.0, 1.0, 0.5], [0.0, 0.0, 0.0]]], dtype=np.float32)
    lum = np.array([[1.0, 0.0]], dtype=np.float32)
    out = recolor(rgb, lum, np.array([[0.5, 0.25]], dtype=np.float32))
    np.testing.assert_allclose(out[0, 0], [1.0, 0.5, 0.25])
    np.testing.assert_allclose(out[0, 1], [0.25, 0.25, 0.25])
    grey = recolor(rgb, lum, np.array([[0.5, 0.25]], dtype=np.float32), saturation=0.0)
    np.testing.assert_allclose(grey[0, 0], [0.5, 0.5, 0.5])
