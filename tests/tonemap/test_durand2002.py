"""Durand & Dorsey 2002, step by step on small images."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.tonemap import durand2002 as d
from pipeline.tonemap import tonemap
from pipeline.tonemap.common import encode, sanitize


def brute_bilateral(x: np.ndarray, sigma_s: float, sigma_r: float) -> np.ndarray:
    """The bilateral filter by its definition (Tomasi & Manduchi 1998), all pairs."""
    h, w = x.shape
    yy, xx = np.mgrid[0:h, 0:w]
    p = np.stack([yy.ravel(), xx.ravel()], 1).astype(np.float64)
    v = x.ravel().astype(np.float64)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    wgt = np.exp(-d2 / (2 * sigma_s**2) - (v[:, None] - v[None, :]) ** 2 / (2 * sigma_r**2))
    return (wgt @ v / wgt.sum(1)).reshape(h, w)


@pytest.fixture
def small():
    """8 x 8: a dim textured left half, a bright right half 10 stops up, one black pixel."""
    rng = np.random.default_rng(0)
    lum = np.where(np.arange(8) < 4, 0.01, 10.0)[None, :] * (1 + 0.2 * rng.random((8, 8)))
    rgb = lum[..., None] * np.array([1.2, 1.0, 0.5])
    rgb[2, 1] = 0.0
    return rgb.astype(np.float32)


def test_step1_intensity_is_the_channel_mean(small):
    np.testing.assert_allclose(d.intensity(small), small.mean(axis=2), rtol=1e-6)


def test_step2_chrominance_is_the_ratio(small):
    i = d.intensity(small)
    c = d.chrominance(small, i)
    np.testing.assert_allclose(c * i[..., None], small, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(c.mean(axis=2)[i > 0], 1.0, rtol=1e-6)
    np.testing.assert_array_equal(c[2, 1], [1, 1, 1])  # black: neutral


def test_step3_log2(small):
    np.testing.assert_allclose(d.log_intensity(np.float32([[1, 8, 0.25]])), [[0, 3, -2]])
    x = d.log_intensity(d.intensity(small))
    assert np.isfinite(x).all()
    i = d.intensity(small)
    dark = np.log2(np.percentile(i[i > 0], 0.1))
    assert x[2, 1] == pytest.approx(dark - 2, abs=1e-3)  # black: 2 stops under the darkest
    assert x[2, 1] < x[i > 0].min()


def test_step4_base_matches_the_exact_bilateral_filter():
    rng = np.random.default_rng(1)
    import cv2

    x = cv2.GaussianBlur(rng.normal(0, 1, (24, 24)).astype(np.float32), (0, 0), 3) * 8
    x += 0.3 * rng.standard_normal((24, 24)).astype(np.float32)
    x[:, 12:] += 6.0
    for sigma_s, sigma_r in ((2.0, d.SIGMA_RANGE_LOG2), (4.0, d.SIGMA_RANGE_LOG2), (3.0, 0.5)):
        exact = brute_bilateral(x, sigma_s, sigma_r)
        grid = d.base_layer(x, sigma_space=sigma_s, sigma_range=sigma_r)
        err = np.abs(grid - exact)
        assert err.max() < 0.08 and err.mean() < 0.02, (sigma_s, sigma_r, err.max(), err.mean())
        cvb = d.base_layer(x, sigma_space=sigma_s, sigma_range=sigma_r, bilateral="opencv")
        assert np.abs(cvb - exact).mean() < 0.06


def test_step4_base_keeps_edges_and_flattens_texture(small):
    x = d.log_intensity(d.intensity(small))
    base = d.base_layer(x, sigma_space=2.0)
    # the 10-stop edge survives: each side stays near its own mean level
    left, right = base[:, :4], base[:, 4:]
    mask = np.ones((8, 4), bool)
    mask[2, 1] = False
    assert abs(np.median(left[mask]) - np.log2(0.011)) < 0.3
    assert abs(np.median(right) - np.log2(11.0)) < 0.3
    # texture is smoothed: less spread than the input on each side
    assert np.std(right) < np.std(x[:, 4:])
    const = np.full((9, 7), 3.25, np.float32)
    np.testing.assert_allclose(d.base_layer(const, sigma_space=2.0), 3.25, atol=1e-5)


def test_step5_detail_is_the_residual(small):
    x = d.log_intensity(d.intensity(small))
    base = d.base_layer(x, sigma_space=2.0)
    np.testing.assert_allclose(d.detail_layer(x, base) + base, x, atol=1e-5)


def test_step6_base_compression():
    base = np.linspace(-10.0, 4.0, 64, dtype=np.float32).reshape(8, 8)
    out = d.compress_base(base, target_contrast=8.0, percentiles=(0.0, 100.0))
    assert out.max() == pytest.approx(0.0, abs=1e-6)
    assert out.min() == pytest.approx(-3.0, abs=1e-5)  # log2(8)
    np.testing.assert_allclose(np.diff(out.ravel()), 3.0 / 14.0 * (14 / 63), rtol=1e-4)
    # a base already flatter than the target is only offset, never stretched
    flat = np.linspace(0.0, 1.0, 16, dtype=np.float32)
    np.testing.assert_allclose(
        d.compress_base(flat, target_contrast=8.0, percentiles=(0, 100)), flat - 1
    )
    # percentiles, not extremes: one outlier does not change the scale
    big = np.linspace(-10.0, 4.0, 10000, dtype=np.float32).reshape(100, 100)
    big2 = big.copy()
    big2[0, 0] = -1000.0
    a = d.compress_base(big, target_contrast=8.0)
    b = d.compress_base(big2, target_contrast=8.0)
    assert np.abs(a - b).ravel()[1:].max() < 0.01


def test_step7_recombine():
    base = np.float32([[0.0, -2.0]])
    detail = np.float32([[0.5, -1.0]])
    chroma = np.float32([[[1.2, 1.0, 0.8], [1.0, 1.0, 1.0]]])
    out = d.recombine(base, detail, chroma)
    np.testing.assert_allclose(out[0, 0], np.array([1.2, 1.0, 0.8]) * 2**0.5, rtol=1e-6)
    np.testing.assert_allclose(out[0, 1], [0.125, 0.125, 0.125], rtol=1e-6)


def test_steps_compose_to_the_operator(small):
    rgb = sanitize(small)
    i = d.intensity(rgb)
    c = d.chrominance(rgb, i)
    x = d.log_intensity(i)
    base = d.base_layer(x, sigma_space=2.0)
    out = d.recombine(d.compress_base(base, target_contrast=5.0), d.detail_layer(x, base), c)
    expected = encode(out, 2.2)  # step 8: gamma
    got = tonemap(small, "durand", sigma_space=2.0, target_contrast=5.0, gamma=2.2)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    # the compressed base spans the target: bright side at display ~1, dark side ~5x lower
    lin = got**2.2
    ratio = np.median(lin[:, 5:, 1]) / np.median(lin[:, :3, 1])
    assert 3.0 < ratio < 8.0


def test_default_sigmas():
    assert pytest.approx(0.4 * math.log2(10)) == d.SIGMA_RANGE_LOG2
    img = np.ones((10, 200, 3), np.float32)
    img[:, 100:] = 1000
    out = tonemap(img, "durand")
    assert np.isfinite(out).all()
